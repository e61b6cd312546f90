"""The baseline controllers behind the one interface (docs/baselines.md): ``controller.kind``
in the config, the SE(3) error terms and the cascade's pieces against hand-computed values,
and every law flying the paper's case i and cargo scenario offline (both outputs) and the
demo through the MAVLink SITL in lockstep (``slow``)."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.config import ConfigError, Mission, load_mission
from offboard.control.backstepping import BacksteppingController
from offboard.control.cascade import (
    CascadeController,
    CascadeParams,
    acceleration_control,
    attitude_control,
    bodyz_to_attitude,
    constrain_xy,
    limit_tilt,
    quat_between,
    saturate_thrust,
)
from offboard.control.factory import make_controller
from offboard.control.se3 import (
    Se3Controller,
    Se3Params,
    attitude_errors,
    desired_frame,
    unit_derivs,
)
from offboard.geometry import euler_to_rot, rot_to_quat
from offboard.trajectory import Lissajous
from offboard.types import Mat3, RateCommand, Reference, TorqueCommand, Vec3, VehicleState
from sitl.offline import FlightRecord, simulate
from sitl.plantconfig import load_plant

ROOT = Path(__file__).resolve().parent.parent
MISSIONS, PLANTS = ROOT / "configs" / "missions", ROOT / "configs" / "plants"
G = 9.8
I3: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _mission(tmp_path: Path, name: str, **edits: Any) -> Path:
    d = yaml.safe_load((MISSIONS / name).read_text())
    for k, v in edits.items():
        node = d
        *path, last = k.split(".")
        for p in path:
            node = node.setdefault(p, {})
        if v is None:
            node.pop(last, None)
        else:
            node[last] = v
    f = tmp_path / f"{name.removesuffix('.yaml')}_edited.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


def _close(a: tuple[float, ...], b: tuple[float, ...], tol: float = 1e-9) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(a, b)) and len(a) == len(b)


# ---------------------------------------------------------------------------- config
def test_kind_nonsense_is_one_line_naming_key_value_and_choices(tmp_path: Path) -> None:
    f = _mission(tmp_path, "paper_case_i.yaml", **{"controller.kind": "nonsense"})
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    msg = str(ei.value)
    assert "\n" not in msg and str(f) in msg and "controller.kind = 'nonsense'" in msg, msg
    for k in ("backstepping", "nonadaptive", "se3", "cascade"):
        assert repr(k) in msg, msg


def test_adaptive_false_still_means_nonadaptive(tmp_path: Path) -> None:
    f = _mission(tmp_path, "paper_cargo_baseline.yaml",
                 **{"controller.kind": None, "controller.adaptive": False})
    m = load_mission(f)
    assert m.controller_kind == "nonadaptive" and m.controller.adaptive is False
    ctrl = make_controller(m)
    assert isinstance(ctrl, BacksteppingController) and not ctrl.params.adaptive
    # the shipped config says it with kind, to the same params
    shipped = load_mission(MISSIONS / "paper_cargo_baseline.yaml")
    assert shipped.controller_kind == "nonadaptive" and shipped.controller == m.controller
    assert "adaptive:" not in (MISSIONS / "paper_cargo_baseline.yaml").read_text()


def test_kind_defaults_and_alias_conflict(tmp_path: Path) -> None:
    m = load_mission(_mission(tmp_path, "paper_case_i.yaml", **{"controller.kind": None}))
    assert m.controller_kind == "backstepping" and m.controller.adaptive and m.baseline is None
    m = load_mission(_mission(tmp_path, "paper_case_i.yaml", **{"controller.kind": None,
                                                                "controller.adaptive": True}))
    assert m.controller_kind == "backstepping"
    f = _mission(tmp_path, "paper_case_i.yaml", **{"controller.kind": "se3",
                                                   "controller.adaptive": False})
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    msg = str(ei.value)
    assert "\n" not in msg and "controller.adaptive = False" in msg and "'se3'" in msg, msg


def test_baseline_gains_and_nominal_mass(tmp_path: Path) -> None:
    m = load_mission(_mission(tmp_path, "paper_case_i.yaml", **{"controller.kind": "se3"}))
    assert m.vehicle.m_nominal_kg == pytest.approx(0.2)  # middle of [0.1, 0.3]
    assert isinstance(m.baseline, Se3Params)
    assert m.baseline.m_nominal_kg == pytest.approx(0.2)
    assert m.baseline.j_nominal_kg_m2 == m.vehicle.j_nominal_kg_m2
    assert isinstance(make_controller(m), Se3Controller)
    m = load_mission(_mission(tmp_path, "demo.yaml", **{"controller.kind": "cascade",
                                                        "vehicle.m_nominal_kg": 0.25}))
    cp = m.baseline
    assert isinstance(cp, CascadeParams) and isinstance(make_controller(m), CascadeController)
    assert (cp.xy_p, cp.z_p, cp.xy_vel_p, cp.xy_vel_i, cp.xy_vel_d, cp.z_vel_p, cp.z_vel_i) == \
        (0.95, 1.0, 1.8, 0.4, 0.2, 4.0, 2.0)  # PX4's defaults
    assert cp.att_p == (6.5, 6.5, 2.8) and cp.tilt_max_rad == pytest.approx(math.pi / 4)
    assert cp.m_nominal_kg == 0.25 and cp.thrust_max_n == 8.0
    t_max, hover = cp.thrust_scale_n(G)
    assert t_max == 8.0 and hover == pytest.approx(0.25 * G / 8.0)


@pytest.mark.parametrize(("edits", "key", "why"), [
    ({"vehicle.m_nominal_kg": 0.5}, "vehicle.m_nominal_kg", "[0.1, 0.3] kg"),
    ({"controller.se3.kx": -1.0}, "controller.se3.kx", "(0, 10000] 1/s^2"),
    ({"controller.se3.k_x": 1.0}, "controller.se3.k_x", "unknown key"),
    ({"controller.cascade.tilt_max_deg": 95.0}, "controller.cascade.tilt_max_deg", "deg"),
    ({"controller.cascade.att_p": [6.5, 6.5]}, "controller.cascade.att_p", "3 numbers"),
])
def test_bad_baseline_keys(tmp_path: Path, edits: dict, key: str, why: str) -> None:
    f = _mission(tmp_path, "paper_case_i.yaml", **edits)
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    msg = str(ei.value)
    assert "\n" not in msg and str(f) in msg and f"{key} = " in msg and why in msg, msg


# ------------------------------------------------------------------------- SE(3) terms
def test_se3_attitude_error_hand_computed() -> None:
    th = 0.3
    # roll error: R = Rx(th), Rd = I -> eR = (sin th, 0, 0)
    e_r, e_w, _ = attitude_errors(euler_to_rot(th, 0.0, 0.0), I3, (0.0, 0.0, 0.0),
                                  (0.0, 0.0, 0.0))
    assert _close(e_r, (math.sin(th), 0.0, 0.0)) and _close(e_w, (0.0, 0.0, 0.0))
    # heading behind the desired one: R = I, Rd = Rz(psi) -> eR = (0, 0, -sin psi)
    e_r, _, _ = attitude_errors(I3, euler_to_rot(0.0, 0.0, 0.7), (0.0, 0.0, 0.0),
                                (0.0, 0.0, 0.0))
    assert _close(e_r, (0.0, 0.0, -math.sin(0.7)))
    # eW = W - R^T Rd Wd: R = I, Rd = Rz(90 deg), Wd = e1 -> R^T Rd Wd = e2
    e_r, e_w, wdb = attitude_errors(I3, euler_to_rot(0.0, 0.0, math.pi / 2), (0.5, 2.0, -1.0),
                                    (1.0, 0.0, 0.0))
    assert _close(wdb, (0.0, 1.0, 0.0)) and _close(e_w, (0.5, 1.0, -1.0))
    # no error at all when R = Rd and W = Wd
    r = euler_to_rot(0.2, -0.1, 1.0)
    e_r, e_w, _ = attitude_errors(r, r, (0.1, 0.2, 0.3), (0.1, 0.2, 0.3))
    assert _close(e_r, (0.0, 0.0, 0.0)) and _close(e_w, (0.0, 0.0, 0.0))


def test_unit_vector_derivatives_against_finite_differences() -> None:
    def x(t: float) -> Vec3:
        return (math.sin(t), 2.0 + math.cos(2 * t), 3.0 + t * t)

    def dx(t: float) -> Vec3:
        return (math.cos(t), -2.0 * math.sin(2 * t), 2.0 * t)

    def ddx(t: float) -> Vec3:
        return (-math.sin(t), -4.0 * math.cos(2 * t), 2.0)

    t, h = 0.7, 1e-5
    u, u1, u2 = unit_derivs(x(t), dx(t), ddx(t))
    up, _, _ = unit_derivs(x(t + h), dx(t + h), ddx(t + h))
    um, _, _ = unit_derivs(x(t - h), dx(t - h), ddx(t - h))
    assert _close(u1, tuple((a - b) / (2 * h) for a, b in zip(up, um)), 1e-8)
    assert _close(u2, tuple((a - 2 * c + b) / (h * h) for a, c, b in zip(up, u, um)), 1e-4)


def test_se3_desired_frame_rates_from_the_flat_outputs() -> None:
    """Wd and Wd' from the jerk and snap match finite differences of Rd along the path."""
    traj, m, yaw_rate = Lissajous(wx_rad_s=0.9, wy_rad_s=0.6), 0.2, 0.3

    def frame(t: float) -> tuple[Mat3, Vec3, Vec3]:
        r = traj.update(t)
        f = tuple(m * ((G if i == 2 else 0.0) - r.acc_ned_m_s2[i]) for i in range(3))
        f1 = tuple(-m * x for x in r.jerk_ned_m_s3)
        f2 = tuple(-m * x for x in r.snap_ned_m_s4)
        return desired_frame(f, f1, f2, 0.2 + yaw_rate * t, yaw_rate)  # type: ignore[arg-type]

    t, h = 3.0, 1e-5
    rd, wd, wd_dot = frame(t)
    rp, wp, _ = frame(t + h)
    rm, wm, _ = frame(t - h)
    d = [(a - b) / (2 * h) for a, b in zip(rp, rm)]
    # hat(Wd) = Rd^T Rd'
    m_ = [[sum(rd[3 * k + i] * d[3 * k + j] for k in range(3)) for j in range(3)]
          for i in range(3)]
    assert _close(wd, (m_[2][1], m_[0][2], m_[1][0]), 1e-6)
    assert _close(wd_dot, tuple((a - b) / (2 * h) for a, b in zip(wp, wm)), 1e-5)
    # Rd is a rotation whose third column is the thrust direction
    cols = [(rd[i], rd[3 + i], rd[6 + i]) for i in range(3)]
    for i in range(3):
        for j in range(3):
            dot = sum(a * b for a, b in zip(cols[i], cols[j]))
            assert dot == pytest.approx(1.0 if i == j else 0.0, abs=1e-12)


@pytest.mark.parametrize("output", ["torque", "rate"])
def test_se3_hover_at_the_reference_is_an_equilibrium(output: str) -> None:
    p = load_mission(MISSIONS / "paper_case_i.yaml").controller
    from dataclasses import replace
    ctrl = make_controller(replace(p, output=output), kind="se3")
    st = VehicleState(0.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), I3, (0.0, 0.0, 0.0))
    cmd, status = ctrl.step(st, Reference(0.0, (1.0, 2.0, -3.0)), 0.001)
    assert cmd.thrust_n == pytest.approx(0.2 * G)
    other = cmd.torque_frd_nm if isinstance(cmd, TorqueCommand) else cmd.omega_frd_rad_s
    assert _close(other, (0.0, 0.0, 0.0), 1e-12)
    assert status.m_hat_kg == pytest.approx(0.2) and status.z1 == (0.0, 0.0, 0.0)


# ---------------------------------------------------------------------- cascade pieces
def test_cascade_constrain_xy_gives_the_p_part_priority() -> None:
    assert constrain_xy((1.0, 0.0), (0.0, 1.0), 5.0) == (1.0, 1.0)
    assert _close(constrain_xy((6.0, 8.0), (1.0, 0.0), 5.0), (3.0, 4.0))
    vx, vy = constrain_xy((3.0, 0.0), (0.0, 10.0), 5.0)  # all of v0, the rest along v1
    assert vx == pytest.approx(3.0) and vy == pytest.approx(4.0)


def test_cascade_limit_tilt_and_acceleration_to_thrust() -> None:
    t = math.radians(60.0)
    z = limit_tilt((math.sin(t), 0.0, math.cos(t)), math.radians(45.0))
    assert _close(z, (math.sqrt(0.5), 0.0, math.sqrt(0.5)))
    assert _close(limit_tilt((0.0, 0.6, 0.8), math.radians(45.0)), (0.0, 0.6, 0.8))
    # hover: the hover thrust straight up; 1 g climb: twice; hover scaling of xy
    assert _close(acceleration_control((0.0, 0.0, 0.0), 0.5, G, 0.78, 0.12), (0.0, 0.0, -0.5))
    assert _close(acceleration_control((0.0, 0.0, -G), 0.5, G, 0.78, 0.12), (0.0, 0.0, -1.0))
    thr = acceleration_control((1.0, 0.0, 0.0), 0.5, G, 0.78, 0.12)
    assert thr[0] == pytest.approx(0.5 / G) and thr[2] == pytest.approx(-0.5)
    # free fall asked: the minimum thrust, never less
    assert _close(acceleration_control((0.0, 0.0, 2 * G), 0.5, G, 0.78, 0.12), (0, 0, -0.12))


def test_cascade_thrust_saturation_keeps_vertical_priority_with_margin() -> None:
    assert saturate_thrust((0.1, 0.0, -0.5), 1.0, 0.3) == (0.1, 0.0, -0.5)
    x, _, z = saturate_thrust((0.5, 0.0, -1.2), 1.0, 0.3)  # z capped, 0.3 kept for xy
    assert z == pytest.approx(-math.sqrt(1.0 - 0.09)) and x == pytest.approx(0.3)
    assert math.hypot(x, z) == pytest.approx(1.0)


def test_cascade_thrust_to_attitude_and_quaternion_error() -> None:
    for yaw in (0.0, 0.5, -2.0):
        assert _close(bodyz_to_attitude((0.0, 0.0, 1.0), yaw), euler_to_rot(0.0, 0.0, yaw))
    r = bodyz_to_attitude((0.1, -0.2, 0.9), 0.4)
    assert r[2:9:3] == pytest.approx(tuple(c / math.sqrt(0.86) for c in (0.1, -0.2, 0.9)))
    q = quat_between((0.0, 0.0, 1.0), (0.0, math.sin(0.2), math.cos(0.2)))
    assert _close(q, (math.cos(0.1), -math.sin(0.1), 0.0, 0.0))  # about -x
    gain, lim = (6.5, 6.5, 2.8), (10.0, 10.0, 10.0)
    level = rot_to_quat(I3)
    # a small roll error: w_x = 2 sin(th/2) MC_ROLL_P
    w = attitude_control(level, rot_to_quat(euler_to_rot(0.05, 0.0, 0.0)), gain, 0.4, 0.0, lim)
    assert _close(w, (2 * math.sin(0.025) * 6.5, 0.0, 0.0))
    # a pure yaw error: weighted then rescaled, so about MC_YAW_P psi for small psi
    w = attitude_control(level, rot_to_quat(euler_to_rot(0.0, 0.0, 0.02)), gain, 0.4, 0.0, lim)
    assert _close(w, (0.0, 0.0, 2 * math.sin(0.4 * 0.01) * 2.8 / 0.4))
    # yaw-rate feed-forward is about NED z, then the rate limit
    w = attitude_control(level, level, gain, 0.4, 0.3, lim)
    assert _close(w, (0.0, 0.0, 0.3))
    w = attitude_control(level, rot_to_quat(euler_to_rot(1.0, 0.0, 0.0)), gain, 0.4, 0.0,
                         (5.0, 5.0, 5.0))
    assert w == (5.0, 0.0, 0.0)  # 2 sin(0.5) 6.5 = 6.2 rad/s asked


def test_cascade_integrator_learns_a_mass_error_and_freezes_on_the_ground() -> None:
    p = load_mission(MISSIONS / "paper_case_i.yaml").controller
    ctrl = make_controller(p, kind="cascade")
    assert isinstance(ctrl, CascadeController)
    falling = VehicleState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.2), I3, (0.0, 0.0, 0.0))
    ref = Reference(0.0, (0.0, 0.0, 0.0))
    for _ in range(100):
        ctrl.step(falling, ref, 0.01, adapt=False)
    assert ctrl.vel_int == [0.0, 0.0, 0.0] and ctrl.m_hat_kg == pytest.approx(0.2)
    for _ in range(100):  # sinking: the vertical integrator asks for more thrust
        cmd, status = ctrl.step(falling, ref, 0.01)
    assert ctrl.vel_int[2] < 0.0 and status.m_hat_kg > 0.2
    assert status.m_hat_kg == pytest.approx(1.0 / ctrl.est[0])
    assert isinstance(cmd, TorqueCommand) and cmd.thrust_n > 0.2 * G


def test_cascade_rate_pid_torque_is_gyroscopic_only_at_the_setpoint() -> None:
    p = load_mission(MISSIONS / "paper_case_i.yaml").controller
    ctrl = make_controller(p, kind="cascade")
    assert isinstance(ctrl, CascadeController)
    w = (0.0, 0.0, 0.0)
    assert ctrl._rate_control(w, w, 0.001, True) == (0.0, 0.0, 0.0)
    tau = ctrl._rate_control((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.001, True)
    assert tau[0] == pytest.approx(6.5e-4 * 23.1) and tau[1:] == (0.0, 0.0)


# -------------------------------------------------------------------- offline flights
_SCENARIOS = {"i": ("paper_case_i.yaml", "paper.yaml"),
              "cargo": ("paper_cargo.yaml", "paper_cargo.yaml")}


@functools.cache
def _fly(kind: str, output: str, scenario: str, tmp: str) -> FlightRecord:
    mission, plant = _SCENARIOS[scenario]
    if kind == "nonadaptive":  # the paper's comparison: estimates fixed at the nominal truth
        mission = "paper_cargo_baseline.yaml"
    pc = load_plant(PLANTS / plant)
    # the nominal values the baselines fly with: the plant's true mass and inertia (case i)
    edits = {"controller.kind": kind, "controller.output": output,
             "vehicle.m_nominal_kg": pc.params.mass_kg,
             "vehicle.j_nominal_kg_m2": list(pc.params.j_kg_m2)}
    m = load_mission(_mission(Path(tmp), mission, **edits))
    return simulate(m, pc, duration_s=30.0 if scenario == "i" else None)


def _window(rec: FlightRecord, a: float, b: float, key: str = "err_m") -> list[float]:
    return [x for t, x in zip(rec.columns["t_s"], rec.columns[key]) if a <= t < b]


@pytest.fixture(scope="module")
def tmp_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    return str(tmp_path_factory.mktemp("baselines"))


# steady error (max over the last 10 s of tracking) allowed on case i
CASE_I_SS_MAX = {"backstepping": 0.06, "nonadaptive": 0.06, "se3": 0.02, "cascade": 0.05}


@pytest.mark.slow
@pytest.mark.parametrize("output", ["torque", "rate"])
@pytest.mark.parametrize("kind", ["backstepping", "nonadaptive", "se3", "cascade"])
def test_case_i(kind: str, output: str, tmp_dir: str) -> None:
    s = _fly(kind, output, "i", tmp_dir).summary
    assert s["exit_reason"] == "completed", s["exit_reason"]
    assert s["ss_max_err_m"] < CASE_I_SS_MAX[kind], s["ss_max_err_m"]
    assert s["t_conv_s"] is not None and s["t_conv_s"] < 10.0


@pytest.mark.slow
@pytest.mark.parametrize("output", ["torque", "rate"])
@pytest.mark.parametrize("kind", ["backstepping", "nonadaptive", "se3", "cascade"])
def test_cargo(kind: str, output: str, tmp_dir: str) -> None:
    rec = _fly(kind, output, "cargo", tmp_dir)
    s = rec.summary
    assert max(_window(rec, 35.0, 40.0)) < 0.3  # every law holds 0.25 kg
    late = _window(rec, 50.0, 61.0)
    if kind == "nonadaptive":  # Fig. 4: the non-adaptive law diverges at 0.30 kg
        assert s["exit_reason"] != "completed" and late[-1] > 3.0 and late[-1] > late[0]
        return
    assert s["exit_reason"] != "diverged" and max(late) < 0.25, max(late)
    m_end = _window(rec, 59.0, 61.0, "m_hat_kg")[-1]
    if kind == "backstepping":
        assert s["ss_max_err_m"] < 0.1 and m_end == pytest.approx(0.30, rel=0.05)
    elif kind == "se3":  # no integral action: a steady error of about dm g / kx
        assert m_end == pytest.approx(0.2) and 0.1 < s["ss_mean_err_m"] < 0.2
    else:  # the velocity integrator absorbs the mass: m (g + b_z) / g
        assert m_end == pytest.approx(0.30 * (G + 0.3) / G, rel=0.02)
        assert s["end_mean_err_m"] < 0.15


@pytest.mark.slow
def test_the_factory_flies_todays_backstepping_numbers(tmp_dir: str) -> None:
    """Through the factory, backstepping and nonadaptive fly bit for bit what
    BacksteppingController(mission.controller) flies."""
    for name, kind in (("paper_case_i.yaml", "backstepping"),
                       ("paper_cargo_baseline.yaml", "nonadaptive")):
        m: Mission = load_mission(MISSIONS / name)
        assert m.controller_kind == kind
        pc = load_plant(PLANTS / "paper.yaml")
        a = simulate(m, pc, duration_s=5.0)
        b = simulate(m, pc, duration_s=5.0, controller=BacksteppingController(m.controller))
        for col in ("x_m", "y_m", "z_m", "thrust_n", "tau_x_nm", "m_hat_kg"):
            assert a.columns[col] == b.columns[col], col


def test_baselines_take_only_the_missions_nominal_values(tmp_path: Path) -> None:
    """The plant's truth never reaches a baseline: its mass and inertia are the mission's."""
    m = load_mission(_mission(tmp_path, "paper_case_i.yaml", **{
        "controller.kind": "cascade", "vehicle.m_nominal_kg": 0.15,
        "vehicle.j_nominal_kg_m2": [1e-3, 1e-3, 2e-3]}))
    c = make_controller(m)
    assert isinstance(c, CascadeController)
    assert c.gains.m_nominal_kg == 0.15 and c.gains.j_nominal_kg_m2 == (1e-3, 1e-3, 2e-3)
    cmd, st = c.step(VehicleState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), I3, (0.0, 0.0, 0.0)),
                     Reference(0.0, (0.0, 0.0, 0.0)), 0.001)
    assert isinstance(cmd, TorqueCommand) and cmd.thrust_n == pytest.approx(0.15 * G)
    assert st.m_hat_kg == pytest.approx(0.15) and st.j_hat_kg_m2 == (1e-3, 1e-3)


# ------------------------------------------------------------ through the MAVLink SITL
def _fly_live(tmp_path: Path, kind: str) -> tuple[int, dict[str, Any]]:
    from offboard.runtime.runner import Runner, RunOptions
    from offboard_lab.demo import free_udp_port, start_sitl, stop_child

    edits: dict[str, Any] = {"duration_s": 12.0, "controller.kind": kind}
    if kind == "nonadaptive":  # fixed at the nominal truth, as the paper's comparison
        edits.update({"controller.initial.m_hat_kg": 0.2,
                      "controller.initial.b_hat_m_s2": [0.1, 0.2, 0.3]})
    m = load_mission(_mission(tmp_path, "demo.yaml", **edits))
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(PLANTS / "demo.yaml"), app, sitl, lockstep=True,
                       truth=tmp_path / "truth.csv", autopilot="px4", duration_s=200.0)
    try:
        r = Runner(m, RunOptions(url=f"udpin:127.0.0.1:{app}", out_dir=str(tmp_path / "out"),
                                 lockstep=True, status_line=False, max_wall_s=150))
        code = r.run()
    finally:
        stop_child(child)
    return code, json.loads((tmp_path / "out" / "summary.json").read_text())


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("kind", ["backstepping", "nonadaptive", "se3", "cascade"])
def test_flies_the_demo_through_the_sitl_in_lockstep(tmp_path: Path, kind: str) -> None:
    code, s = _fly_live(tmp_path, kind)
    assert code == 0 and s["exit_reason"].startswith("completed"), s["exit_reason"]
    assert s["track_duration_s"] > 11.0
    assert s["end_mean_err_m"] < 0.05, s["end_mean_err_m"]


def test_status_and_commands_of_every_kind_are_well_formed() -> None:
    """One tick of each law in each output: the command type, finite values, the status."""
    from dataclasses import replace
    base = load_mission(MISSIONS / "paper_case_i.yaml").controller
    st = VehicleState(0.0, (0.1, -0.2, -1.0), (0.3, 0.0, -0.1),
                      euler_to_rot(0.1, -0.05, 0.3), (0.2, -0.1, 0.05))
    ref = Lissajous().update(1.0)
    for kind in ("backstepping", "nonadaptive", "se3", "cascade"):
        for output, typ in (("torque", TorqueCommand), ("rate", RateCommand)):
            ctrl = make_controller(replace(base, output=output), kind=kind)
            cmd, status = ctrl.step(st, ref, 0.001)
            assert isinstance(cmd, typ), (kind, output)
            assert all(math.isfinite(x) for x in (cmd.thrust_n, *cmd[1], *ctrl.est))
            assert len(ctrl.est) == 10 and ctrl.params.output == output
            assert status.z1 == pytest.approx(tuple(a - b for a, b in
                                                    zip(st.pos_ned_m, ref.pos_ned_m)))
