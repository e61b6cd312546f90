"""sitl/actuators.py and the plant zoo (docs/plants.md): rotor lag, thrust ~ speed^2, motor
saturation, the mixer, rotor drag, command delay, battery sag, the unchanged lag model, the
zoo's plants hovering open-loop, and the Crazyflie's P-only rate loop behind 72 ms rotors."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import pytest

from offboard.config import ConfigError
from offboard.geometry import euler_to_rot
from sitl.actuators import DelayLine, RotorParams, Rotors, drag_accel, sag_factor
from sitl.autopilot import make_autopilot, param_table
from sitl.dynamics import OMEGA, POS, VEL, Event, Plant, PlantParams, make_state
from sitl.plantconfig import PlantConfig, _build, autopilot_config, load_plant
from sitl.rate_loop import RateLoop

PLANTS = Path(__file__).resolve().parents[1] / "offboard" / "configs" / "plants"
ZOO = ("paper", "crazyflie", "racer250", "f450", "heavy_lift")
ROT = RotorParams(thrust_max_n=10.0, arm_m=0.2, rotor_tau_s=0.05, yaw_torque_per_thrust_m=0.02,
                  idle_frac=0.05)
Z3 = (0.0, 0.0, 0.0)


# ------------------------------------------------------------------ the lag model: unchanged
def _lag_scenario(tau: float, ground: bool) -> tuple[object, ...]:
    """A 1.5 s flight of the lag model through clips, events and a gust (the numbers below
    are what sitl/dynamics.py gave before the rotors model existed)."""
    p = Plant(PlantParams(mass_kg=0.2, motor_tau_s=tau, thrust_max_n=2.5, thrust_min_n=0.0,
                          torque_max_nm=(2e-3, 2e-3, 1e-3), ground=ground,
                          events=(Event(0.5, "mass", 0.21),
                                  Event(0.2, "gust", (0.5, -0.3, 0.1), 0.3),
                                  Event(0.1, "mass", 0.22, after_takeoff=True))))
    out = []
    for k in range(1500):
        t = k * 1e-3
        thrust = 2.2 + 0.5 * math.sin(7.0 * t)
        tau_c = (3e-3 * math.sin(11.0 * t), -1e-3 * math.cos(5.0 * t), 4e-4 * math.sin(3.0 * t))
        p.step(thrust, tau_c, 1e-3)
        if k % 500 == 499:
            out.append(p.s)
    return out[-1], p.thrust_act_n, p.torque_act_nm, p.thrust_clips, p.mass_kg, p.liftoff_t_s


LAG_REFERENCE = {  # (motor_tau_s, ground): the state at 1.5 s, actuator state, clips, ...
    (0.0, False): ((0.8586628857439177, 2.0170127790803534, -0.21822407324345006,
                    0.7983553145609973, 4.007162880045391, 0.12051947702258482,
                    0.9783069898928985, -0.2037886241714216, 0.037224053849832246,
                    0.19541878560933224, 0.8482022350325665, -0.49230525765700794,
                    0.06875268545787855, 0.4888999541256659, 0.8696263008317149,
                    0.5438124361617879, -0.22458198941432275, 0.12433448066772258),
                   1.7618272618988104,
                   (-0.002112048203915206, -0.00035132096524481086, -0.000390757332933262),
                   530, 0.21, 0.0),
    (0.02, False): ((0.8480651495115794, 1.9817622809951008, 0.10250633813778433,
                     0.8002321162229297, 4.002720662831699, 0.2991324602307304,
                     0.9785781073893173, -0.20181761377010807, 0.040676018862244916,
                     0.19552327372135653, 0.849185097629664, -0.49056632517630255,
                     0.06446345609433077, 0.4880105744098563, 0.8704539862006131,
                     0.6056287704383266, -0.21127487515847804, 0.13024841566152026),
                    1.8022929114610282,
                    (-0.0015809473964160626, -0.0004383282521314163, -0.00038440577459687323),
                    523, 0.21, 0.0),
    (0.02, True): ((0.6457159491420289, 1.8624258736494879, -0.22043889120088003,
                    0.4012153342591004, 3.7640038453676685, 0.023222333564962384,
                    0.9783136046397628, -0.18751543123412137, 0.0879798501126011,
                    0.20688597803834516, 0.8640572034051289, -0.4589153967070891,
                    0.010034095269211174, 0.4671649733154115, 0.8841132306663777,
                    0.5800119123237705, -0.1781413677738741, 0.1298971603107146),
                   1.8022929114610282,
                   (-0.0015809473964160626, -0.0004383282521314163, -0.00038440577459687323),
                   523, 0.21, 0.04200000000000003),
}


@pytest.mark.parametrize("case", sorted(LAG_REFERENCE))
def test_lag_model_is_bit_identical_to_before(case: tuple[float, bool]) -> None:
    """``model: lag`` (the default) gives exactly the numbers it gave before the rotors
    model, delay, drag and sag existed: the paper reproduction depends on it."""
    assert _lag_scenario(*case) == LAG_REFERENCE[case]


def test_new_keys_default_to_the_lag_model_exactly() -> None:
    cfg = load_plant(PLANTS / "demo.yaml")
    p = cfg.params
    assert p.actuator_model == "lag" and p.rotors is None and p.cmd_delay_s == 0.0
    assert p.drag_n_s_m == Z3 and p.thrust_sag_frac == 0.0
    assert Plant(p).rotor_speeds is None


# ------------------------------------------------------------------ rotors
def test_rotor_speed_follows_a_first_order_lag_of_rotor_tau() -> None:
    """A speed step: u(t) = u1 + (u0 - u1) exp(-t / tau), so 63.2 % of the step at t = tau,
    whatever the physics step."""
    for dt in (1e-3, 4e-4):
        r = Rotors(ROT)
        r.trim(0.25 * 10.0, Z3)  # every rotor at half speed
        u0 = r.u[0]
        assert u0 == pytest.approx(0.5, abs=1e-12)
        t = 0.0
        crossed = None
        while t < 0.3:
            r.step(0.64 * 10.0, Z3, dt)  # command: 0.8 of full speed
            t += dt
            frac = (r.u[0] - u0) / (0.8 - u0)
            if crossed is None and frac >= 1.0 - math.exp(-1.0):
                crossed = t
            assert frac == pytest.approx(1.0 - math.exp(-t / ROT.rotor_tau_s), abs=1e-9)
        assert crossed == pytest.approx(ROT.rotor_tau_s, abs=dt)


def test_rotor_step_returns_the_exact_mean_thrust_over_the_step() -> None:
    r = Rotors(ROT)
    r.trim(2.0, Z3)
    u0, dt = r.u[0], 0.01
    uc = math.sqrt(8.0 / 10.0)  # command 8 N: each rotor 2 N of its 2.5 N
    thrust, _ = r.step(8.0, Z3, dt)
    n = 20000  # the mean of 10 N u(s)^2 by the midpoint rule
    mean = sum(10.0 * (uc + (u0 - uc) * math.exp(-(i + 0.5) * dt / n / ROT.rotor_tau_s)) ** 2
               for i in range(n)) / n
    assert thrust == pytest.approx(mean, rel=1e-8)
    assert not math.isclose(thrust, 10.0 * r.u[0] ** 2, rel_tol=1e-3)  # not the end value


def test_thrust_is_quadratic_in_rotor_speed() -> None:
    r = Rotors(ROT)
    for u in (0.05, 0.3, 0.5, 0.9, 1.0):
        r.u = [u] * 4
        assert r.thrusts() == pytest.approx([2.5 * u * u] * 4, rel=1e-12)
    # at steady state half the speed gives a quarter of the thrust
    r.trim(10.0, Z3)
    full = sum(r.thrusts())
    r.trim(2.5, Z3)
    assert r.u == pytest.approx([0.5] * 4) and sum(r.thrusts()) == pytest.approx(full / 4)


def test_motor_saturation_clips_each_rotor_to_its_speed_range() -> None:
    u, sat = ROT.speed_command(25.0, Z3)  # 2.5 x the maximum thrust
    assert u == [1.0] * 4 and sat
    u, sat = ROT.speed_command(0.0, Z3)  # nothing: idle, not stopped
    assert u == [0.05] * 4 and sat
    u, sat = ROT.speed_command(5.0, (0.0, 0.0, 0.0))
    assert not sat
    # a roll torque far beyond the geometry: the left rotors (2 and 3) at full speed, the
    # right ones at idle, and the torque is the geometry's maximum
    u, sat = ROT.speed_command(5.0, (50.0, 0.0, 0.0))
    assert sat and u == [0.05, 1.0, 1.0, 0.05]
    r = Rotors(replace(ROT, rotor_tau_s=0.0))
    _, torque = r.step(5.0, (50.0, 0.0, 0.0), 1e-3)
    assert torque[0] == pytest.approx(ROT.torque_max_nm()[0], rel=1e-12)
    assert r.saturated_steps == 1
    # through the plant: the rotors clip; the lag model's torque limit does not apply
    p = Plant(PlantParams(actuator_model="rotors", rotors=replace(ROT, rotor_tau_s=0.0),
                          thrust_max_n=10.0, torque_max_nm=(0.01, 0.01, 0.01)))
    p.step(30.0, (0.0, 0.0, 0.0), 1e-3)
    assert p.thrust_act_n == pytest.approx(10.0) and p.thrust_clips == 1
    assert p.rotor_saturations == 1


def test_mixer_round_trips_thrust_and_torques() -> None:
    rng = random.Random(3)
    tm = ROT.torque_max_nm()
    for _ in range(200):
        thrust = rng.uniform(3.0, 7.0)
        torque = tuple(rng.uniform(-0.2, 0.2) * t for t in tm)
        t_out, tq_out = ROT.wrench(ROT.mix(thrust, torque))  # type: ignore[arg-type]
        assert t_out == pytest.approx(thrust, rel=1e-12)
        assert tq_out == pytest.approx(torque, rel=1e-12, abs=1e-15)
        # the rotors settle to it (steady state of the lag), unsaturated
        r = Rotors(ROT)
        for _ in range(100):
            t_ss, tq_ss = r.step(thrust, torque, 0.01)  # type: ignore[arg-type]
        assert r.saturated_steps == 0
        assert t_ss == pytest.approx(thrust, rel=1e-7)
        assert tq_ss == pytest.approx(torque, rel=1e-6, abs=1e-9)


def test_mixer_signs_follow_frd_and_px4_quad_x() -> None:
    # positive roll (right side down) from the left rotors; pitch up from the front ones;
    # positive yaw (nose right) from the CCW rotors 1 and 2
    t1, t2, t3, t4 = ROT.mix(4.0, (0.1, 0.0, 0.0))
    assert t2 > 1.0 and t3 > 1.0 and t1 < 1.0 and t4 < 1.0
    t1, t2, t3, t4 = ROT.mix(4.0, (0.0, 0.1, 0.0))
    assert t1 > 1.0 and t3 > 1.0 and t2 < 1.0 and t4 < 1.0
    t1, t2, t3, t4 = ROT.mix(4.0, (0.0, 0.0, 0.01))
    assert t1 > 1.0 and t2 > 1.0 and t3 < 1.0 and t4 < 1.0


# ------------------------------------------------------------------ drag, delay, sag
def test_drag_opposes_velocity_in_body_axes() -> None:
    d = (0.3, 0.4, 0.5)
    level = euler_to_rot(0.0, 0.0, 0.0)
    assert drag_accel(level, (2.0, 0.0, 0.0), d, 1.0) == pytest.approx((-0.6, 0.0, 0.0))
    assert drag_accel(level, (0.0, 0.0, -1.0), d, 2.0) == pytest.approx((0.0, 0.0, 0.25))
    yawed = euler_to_rot(0.0, 0.0, math.pi / 2)  # body x = NED east: NED north is body -y
    assert drag_accel(yawed, (2.0, 0.0, 0.0), d, 1.0) == pytest.approx((-0.8, 0.0, 0.0),
                                                                         abs=1e-12)
    # the plant: hovering (thrust m g), a north velocity decays as exp(-d t / m)
    m = 0.5
    p = Plant(PlantParams(mass_kg=m, b_v_m_s2=Z3, drag_n_s_m=d),
              s=make_state(vel_ned_m_s=(2.0, 0.0, 0.0)))
    for _ in range(1000):
        p.step(m * 9.8, Z3, 1e-3)
    assert p.s[VEL][0] == pytest.approx(2.0 * math.exp(-0.3 / m), rel=1e-3)
    assert abs(p.s[VEL][2]) < 1e-12


def test_cmd_delay_delays_the_command_by_cmd_delay_s() -> None:
    for params in (PlantParams(cmd_delay_s=0.05),
                   PlantParams(cmd_delay_s=0.05, actuator_model="rotors", thrust_max_n=10.0,
                               rotors=replace(ROT, rotor_tau_s=0.0))):
        p = Plant(params)
        p.set_actuators(1.0, Z3)
        seen = []
        for k in range(200):
            cmd = 1.0 if k < 100 else 3.0  # a step at t = 0.1 s
            p.step(cmd, Z3, 1e-3)
            seen.append(p.thrust_act_n)
        first = next(k for k, th in enumerate(seen) if th > 2.0)
        assert first == 150  # acts 50 steps (0.05 s) after it was given
        assert seen[149] == pytest.approx(1.0) and seen[150] == pytest.approx(3.0)
    line = DelayLine(0.0025)
    outs = [line.push(k * 1e-3, float(k), Z3)[0] for k in range(6)]
    assert outs == [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]  # not a whole number of steps: rounds up


def test_thrust_sag_scales_thrust_and_torques() -> None:
    assert sag_factor(0.0, 0.2, 10.0) == 1.0
    assert sag_factor(5.0, 0.2, 10.0) == pytest.approx(0.9)
    assert sag_factor(30.0, 0.2, 10.0) == pytest.approx(0.8)
    m, j = 0.2, (1e-3, 1e-3, 2e-3)
    for t0, f in ((5.0, 0.9), (30.0, 0.8)):
        p = Plant(PlantParams(mass_kg=m, j_kg_m2=j, b_v_m_s2=Z3, thrust_sag_frac=0.2,
                              thrust_sag_over_s=10.0))
        p.t_s = t0
        p.step(m * 9.8, (1e-3, 0.0, 0.0), 1e-4)
        assert p.s[VEL][2] / 1e-4 == pytest.approx(9.8 * (1.0 - f), rel=1e-6)  # downward
        assert p.s[OMEGA][0] / 1e-4 == pytest.approx(f * 1e-3 / j[0], rel=1e-6)


# ------------------------------------------------------------------ configuration
def _doc(**actuators: object) -> dict[str, object]:
    return {"mass_kg": 0.5, "j_kg_m2": [1e-3, 1e-3, 2e-3], "actuators": actuators}


def _load(doc: dict[str, object]) -> PlantConfig:
    from offboard.config import validate
    from sitl.plantconfig import PLANT_SCHEMA

    return _build(validate(doc, PLANT_SCHEMA, "t.yaml"), "t.yaml")


def test_config_keys() -> None:
    cfg = _load(_doc(model="rotors", thrust_max_n=20.0, drag_n_s_m=0.2, cmd_delay_s=0.02,
                     thrust_sag={"frac": 0.1}, rotors={"arm_m": 0.2, "rotor_tau_s": 0.03}))
    p = cfg.params
    assert p.actuator_model == "rotors" and p.rotors is not None
    assert p.rotors.rotor_tau_s == 0.03 and p.rotors.idle_frac == 0.05
    assert p.drag_n_s_m == (0.2, 0.2, 0.2) and p.cmd_delay_s == 0.02
    assert (p.thrust_sag_frac, p.thrust_sag_over_s) == (0.1, 60.0)
    assert p.thrust_min_n == pytest.approx(0.05 ** 2 * 20.0)
    assert p.torque_max_nm == pytest.approx(p.rotors.torque_max_nm())  # from the geometry
    assert autopilot_config(cfg).torque_max_nm == pytest.approx(p.rotors.torque_max_nm())
    with pytest.raises(ConfigError, match="arm_m"):
        _load(_doc(model="rotors", thrust_max_n=20.0))
    with pytest.raises(ConfigError, match="thrust_max_n"):
        _load(_doc(model="rotors", rotors={"arm_m": 0.2}))
    with pytest.raises(ConfigError, match=r"drag_n_s_m\[1\]"):
        _load(_doc(drag_n_s_m=[0.1, -0.1, 0.0]))
    with pytest.raises(ConfigError, match="drag_n_s_m"):
        _load(_doc(drag_n_s_m="lots"))
    with pytest.raises(ConfigError, match="model"):
        _load(_doc(model="propellers"))


# ------------------------------------------------------------------ the zoo
@pytest.mark.parametrize("name", ZOO)
def test_zoo_plant_loads_and_hovers_open_loop(name: str) -> None:
    cfg = load_plant(PLANTS / f"{name}.yaml")
    p = cfg.params
    m = p.mass_kg
    if name != "paper":  # paper.yaml stays the paper's ideal vehicle (offboard repro)
        assert p.ground and p.actuator_model == "rotors"
        assert math.isfinite(p.thrust_max_n) and all(map(math.isfinite, p.torque_max_nm))
        assert cfg.raw["autopilot"]["dialect"] == "px4"
        assert cfg.raw["autopilot"]["hover_mass_kg"] == pytest.approx(m)
        (ev,) = p.events
        assert ev.kind == "mass" and ev.after_takeoff and ev.value == pytest.approx(1.3 * m)
        assert 1.8 < p.thrust_max_n / (m * p.g_m_s2) < 7.0
        autopilot_config(cfg)  # the MAVLink SITL takes it
    # airborne, actuators trimmed to m g: one second of open-loop hover
    plant = Plant(replace(p, ground=False), s=cfg.initial_state)
    plant.set_actuators(m * p.g_m_s2, Z3)
    for _ in range(int(cfg.physics_rate_hz)):
        plant.step(m * p.g_m_s2, Z3, 1.0 / cfg.physics_rate_hz)
    drift = 0.5 * math.sqrt(sum(b * b for b in p.b_v_m_s2)) + 1e-9  # 1/2 |b| t^2
    assert math.dist(plant.s[POS], cfg.initial_state[POS]) <= drift
    assert max(map(abs, plant.s[OMEGA])) < 1e-9
    if p.ground:  # on the ground, m g holds it there; 1.3 m g lifts it
        g_plant = Plant(p, s=cfg.initial_state)
        for _ in range(500):
            g_plant.step(m * p.g_m_s2, Z3, 1e-3)
        assert g_plant.on_ground and g_plant.liftoff_t_s is None
        for _ in range(500):
            g_plant.step(1.3 * m * p.g_m_s2, Z3, 1e-3)
        assert not g_plant.on_ground and g_plant.s[POS][2] < 0.0


def test_zoo_px4_default_rate_gains_read_back_as_px4_defaults() -> None:
    """The PX4-default vehicles' rate loops are PX4's MC_*RATE_* defaults in plant units
    (gain x torque_max / J): the SITL serves them back as those defaults."""
    defaults = {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
                "MC_RR_INT_LIM": 0.3, "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2,
                "MC_PITCHRATE_D": 0.003, "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1,
                "MC_YR_INT_LIM": 0.3}
    for name in ("racer250", "f450", "heavy_lift"):
        cfg = load_plant(PLANTS / f"{name}.yaml")
        ap = autopilot_config(cfg)
        served = {q.name: q.default for q in param_table("px4", cfg.rate_loop, None,
                                                         ap.torque_max_nm)}
        for k, v in defaults.items():
            assert served[k] == pytest.approx(v, rel=2e-3), (name, k)


def test_autopilot_steps_the_rotor_plant() -> None:
    """The MAVLink SITL's autopilot steps the same Plant: disarmed, the rotors idle and the
    vehicle stays on the ground."""
    cfg = load_plant(PLANTS / "f450.yaml")
    plant = Plant(cfg.params, s=cfg.initial_state)
    ap = make_autopilot(plant, autopilot_config(cfg))
    for k in range(200):
        ap.step(k * 1e-3, 1e-3)
    assert plant.on_ground and plant.rotor_speeds == pytest.approx((0.05,) * 4)


# ------------------------------------------------------------------ the Crazyflie rate loop
def test_p_only_rate_loop_is_angular_acceleration_200_per_s_times_error() -> None:
    cfg = load_plant(PLANTS / "crazyflie.yaml")
    rl = cfg.rate_loop
    assert rl.j_ap_kg_m2 == cfg.params.j_kg_m2 == (1.43e-5, 1.43e-5, 2.89e-5)
    loop = RateLoop(rl)
    for _ in range(10):
        tau = loop.update((0.1, -0.2, 0.3), (0.5, 0.5, -0.5), 1e-3)
    assert tau == pytest.approx(tuple(j * 200.0 * e for j, e in
                                      zip(rl.j_ap_kg_m2, (0.4, 0.7, -0.8))), rel=1e-12)
    assert loop.integ == [0.0, 0.0, 0.0]


def test_crazyflie_rate_step_is_the_lightly_damped_second_order_loop() -> None:
    """P-only rate loop (200 1/s) behind 72 ms rotors: tau_r w'' + w' = 200 (w_sp - w), so
    w_n = sqrt(200 / 0.072) = 52.7 rad/s and zeta = 1 / (2 sqrt(200 x 0.072)) = 0.13."""
    cfg = load_plant(PLANTS / "crazyflie.yaml")
    p = cfg.params
    assert p.mass_kg == 0.030 and p.thrust_max_n == 0.575
    assert p.rotors is not None and p.rotors.rotor_tau_s == 0.072
    assert all(d > 0.0 for d in p.drag_n_s_m)
    plant = Plant(replace(p, ground=False), s=cfg.initial_state)
    mg = p.mass_kg * p.g_m_s2
    plant.set_actuators(mg, Z3)
    loop = RateLoop(cfg.rate_loop)
    assert cfg.rate_loop.kp == (200.0, 200.0, 200.0) and cfg.rate_loop.ki == Z3
    w_sp, dt = 0.5, 1e-3
    w = []
    for _ in range(1000):
        plant.step(mg, loop.update(plant.s[OMEGA], (w_sp, 0.0, 0.0), dt), dt)
        w.append(plant.s[OMEGA][0])
    assert plant.rotor_saturations == 0
    wn = math.sqrt(200.0 / 0.072)
    zeta = 1.0 / (2.0 * math.sqrt(200.0 * 0.072))
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    peaks = [k for k in range(1, 999) if w[k] > w[k - 1] and w[k] >= w[k + 1] and w[k] > w_sp]
    assert len(peaks) >= 2, "no oscillation: the rotor lag is missing"
    t1, t2 = (peaks[0] + 1) * dt, (peaks[1] + 1) * dt
    assert t1 == pytest.approx(math.pi / wd, rel=0.05)  # first peak at pi / w_d = 60 ms
    assert t2 - t1 == pytest.approx(2.0 * math.pi / wd, rel=0.05)  # period 120 ms
    overshoot = w[peaks[0]] / w_sp - 1.0
    expected = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))  # 0.66
    assert overshoot == pytest.approx(expected, abs=0.06)
    decay = (w[peaks[1]] - w_sp) / (w[peaks[0]] - w_sp)
    assert decay == pytest.approx(expected * expected, rel=0.15)
    assert w[-1] == pytest.approx(w_sp, rel=0.01)  # P-only on an integrator: no offset
