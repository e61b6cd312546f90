"""gains: auto and the pre-flight stability check (offboard.design): the linearisation
against finite differences of the simulator, the design rule's scaling, the check's
agreement with simulation on a small grid, and the issue's two cases the old check got
wrong."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_mission
from offboard.control.backstepping import ControllerParams
from offboard.design.gains import InnerLoop, design, gains_for_delta
from offboard.design.linear import LoopModel, equilibrium, jacobian, linearize, tick_map
from offboard.preflight import check
from sitl.dynamics import OMEGA, POS, ROT, VEL, Plant, PlantParams, make_state
from sitl.rate_loop import RateLoop, RateLoopParams

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
J_CF = (1.43e-5, 1.43e-5, 2.89e-5)


def _base(out: str, m: float, j: tuple[float, float, float]) -> ControllerParams:
    return ControllerParams(output=out, m_min_kg=0.5 * m, m_max_kg=1.5 * m, m_hat0_kg=m,
                            j_nominal_kg_m2=j, j_hat0_kg_m2=j, yaw_mode="hold",
                            eps_delta=0.03 / (1.5 * m))


def _params(out: str, m: float, j: tuple[float, float, float], delta: float,
            inner: InnerLoop) -> ControllerParams:
    return gains_for_delta(_base(out, m, j), delta, inner, m, 0.5, j, 10.0, None, None, 9.8)[0]


@pytest.mark.parametrize("out", ["torque", "rate"])
def test_tick_map_matches_the_simulator(out: str) -> None:
    """One controller tick of the model against the SITL's plant (RK4 at 1 kHz, its rate
    loop): the response to a perturbed attitude and body rate, column by column."""
    inner = InnerLoop(250.0, 0.0, (60.0, 0.0, 0.0))
    p = _params(out, 0.2, (6.5e-4, 6.5e-4, 1.3e-3), 0.3, inner)
    lm = LoopModel(mass_kg=0.2, j_kg_m2=(6.5e-4, 6.5e-4, 1.3e-3), rate_hz=250.0,
                   rate_kp=60.0, substeps=4)
    x0, jac = jacobian(p, lm)
    _, r0 = equilibrium(p, lm)
    f = tick_map(p, lm, r0)
    from offboard.control.backstepping import BacksteppingController
    from offboard.types import Reference, VehicleState
    from sitl.dynamics import orthonormalize

    def sitl_tick(x: np.ndarray) -> np.ndarray:
        """The same tick, through sitl.dynamics.Plant (and sitl.rate_loop)."""
        from offboard.design.linear import _exp, _log

        rr = r0 @ _exp(x[6:9])
        ctrl = BacksteppingController(p)
        ctrl.yaw_hold_rad = 0.0
        st = VehicleState(0.0, tuple(x[0:3]), tuple(x[3:6]), tuple(rr.ravel()),
                          tuple(x[9:12]))
        cmd, _, _ = ctrl.evaluate(st, Reference(0.0, (0.0, 0.0, 0.0)), tuple(x[12:22]))
        plant = Plant(PlantParams(mass_kg=0.2, j_kg_m2=lm.j_kg_m2, b_v_m_s2=(0.0, 0.0, 0.0)),
                      s=make_state(st.pos_ned_m, st.vel_ned_m_s, st.rot_body_to_ned,
                                   st.omega_frd_rad_s))
        loop = RateLoop(RateLoopParams(kp=(60.0,) * 3, ki=(0.0,) * 3,
                                       j_ap_kg_m2=lm.j_kg_m2))
        for _ in range(4):
            tau = (loop.update(plant.s[OMEGA], cmd.omega_frd_rad_s, 1e-3) if out == "rate"
                   else cmd.torque_frd_nm)  # type: ignore[union-attr]
            plant.step(cmd.thrust_n, tau, 1e-3)
        s = plant.s
        r1 = np.array(orthonormalize(s[ROT])).reshape(3, 3)
        return np.concatenate([s[POS], s[VEL], _log(r0.T @ r1), s[OMEGA]])

    base_sitl = sitl_tick(x0)
    base_model = f(x0)[0:12]
    assert np.allclose(base_sitl, base_model, atol=1e-9)
    for i, h in ((6, 1e-4), (7, 1e-4), (9, 1e-3), (10, 1e-3), (3, 1e-3)):
        d = np.zeros_like(x0)
        d[i] = h
        col = (sitl_tick(x0 + d) - sitl_tick(x0 - d)) / (2 * h)
        # the SITL's rate loop is discrete at 1 kHz, the model's continuous: a few %
        assert np.allclose(col, jac[0:12, i], rtol=0.05, atol=2e-3 * np.abs(col).max()), i


def test_the_linearisation_sees_what_the_old_check_missed() -> None:
    """Issue 10: paper case i at 250 Hz with 72 ms motors diverges in simulation; the old
    check passed it. The linearised loop is unstable; with 10 ms it is stable."""
    m = load_mission(CONFIGS / "missions" / "paper_case_i.yaml")
    p = m.controller
    for lag, stable in ((0.072, False), (0.010, True)):
        lm = LoopModel(mass_kg=0.2, j_kg_m2=(6.5e-4, 6.5e-4, 1.3e-3), rate_hz=250.0,
                       actuator_tau_s=lag)
        assert linearize(p, lm).stable is stable, lag


def test_preflight_refuses_the_lagged_torque_flight(tmp_path: Path) -> None:
    src = (CONFIGS / "missions" / "paper_case_i.yaml").read_text()
    doc = src.replace("vehicle:\n", "vehicle:\n  actuator_tau_s: 0.072\n  thrust_max_n: 10.0\n", 1)
    doc = doc.replace("rate_hz: 1000", "rate_hz: 250")
    f = tmp_path / "m.yaml"
    f.write_text(doc)
    r = check(load_mission(f), n_samples=500)
    assert not r.ok
    assert any("unstable (spectral radius" in x for x in r.reasons), r.reasons
    assert r.stability is not None and not r.stability["stable"]


def test_design_scales_adaptation_with_mass_squared() -> None:
    """The same inner loop on a 30 g and a 2 kg vehicle: the same delta and bandwidths,
    gamma1 in the ratio of the squared masses (mass_tau_s is what is kept)."""
    inner = InnerLoop(250.0, 0.02, (100.0, 0.0, 0.0))
    out = []
    for m in (0.03, 2.0):
        j = (6.5e-4 * (m / 0.2) ** (5 / 3),) * 2 + (1.3e-3 * (m / 0.2) ** (5 / 3),)
        d = design(_base("rate", m, j), inner, m_min_kg=0.5 * m, m_max_kg=1.5 * m,  # type: ignore[arg-type]
                   m_nominal_kg=m, bbar_m_s2=0.5, j_nominal_kg_m2=j,  # type: ignore[arg-type]
                   acc_peak_ned_m_s2=(0.16, 0.0, 0.0), max_rate_rad_s=10.0)
        assert d.params is not None
        out.append(d)
    a, b = out
    assert a.params.delta == pytest.approx(b.params.delta)  # type: ignore[union-attr]
    assert a.mass_tau_s == pytest.approx(b.mass_tau_s)
    ratio = a.params.gamma1 / b.params.gamma1  # type: ignore[union-attr]
    assert ratio == pytest.approx((2.0 / 0.03) ** 2, rel=1e-9)


def test_design_picks_the_smallest_passing_delta_and_more_lag_needs_more() -> None:
    deltas = []
    for lag in (0.005, 0.03, 0.072):
        inner = InnerLoop(250.0, lag, (200.0, 0.0, 0.0))
        d = design(_base("rate", 0.03, J_CF), inner, m_min_kg=0.015, m_max_kg=0.045,
                   m_nominal_kg=0.03, bbar_m_s2=0.5, j_nominal_kg_m2=J_CF,
                   acc_peak_ned_m_s2=(0.16, 0.0, 0.0), max_rate_rad_s=10.0)
        assert d.params is not None and d.delay_margin_s >= d.delay_margin_required_s
        assert d.tried[-1][1] == 1.0 and all(t[1] == 0.0 for t in d.tried[:-1])
        deltas.append(d.params.delta)
    assert deltas[0] < deltas[1] < deltas[2]


sys.path.insert(0, str(ROOT / "benchmarks"))


@pytest.mark.slow
def test_check_agrees_with_simulation_on_a_small_grid() -> None:
    """Cases on both sides of the boundary (the full grid is benchmarks/stability_grid.py):
    the prediction matches the simulated outcome, and nothing predicted stable diverges."""
    import stability_grid as grid

    cf = {"vehicle": "crazyflie 30 g", "mass_kg": 0.03, "j": J_CF, "rate_loop": "P 200",
          "pid": (200.0, 0.0, 0.0), "latency_s": 0.0, "output": "rate"}
    cases = [dict(cf, lag_s=0.072, delta=0.3), dict(cf, lag_s=0.072, delta=1.6),
             dict(cf, lag_s=0.005, delta=0.1), dict(cf, lag_s=0.02, delta=0.1),
             dict(cf, lag_s=0.072, delta=1.6, output="torque"),
             dict(cf, lag_s=0.072, delta=0.3, output="torque")]
    rows = [grid.run_case((c, 10.0)) for c in cases]
    for r in rows:
        assert r["predicted_stable"] == r["flew"], r
        if r["predicted_stable"]:
            assert r["exit"] == "completed"
    assert {r["predicted_stable"] for r in rows} == {True, False}


def test_auto_mission_loads_and_reports_its_gains() -> None:
    m = load_mission(CONFIGS / "missions" / "crazyflie.yaml")
    assert m.design is not None and m.design.params is m.controller
    p = m.controller
    assert p.bias_compensation and p.bias_axis == "thrust"
    assert p.pseudo_ff and p.b_hat0_m_s2 == (0.0, 0.0, 0.0)  # the feed-forward carries it
    assert p.m_hat0_kg == pytest.approx(m.vehicle.m_nominal_kg)
    r = check(m, n_samples=500)
    text = r.format()
    assert "gains: auto -> k1" in text and "stability (linearised" in text
    assert r.ok, r.reasons
    assert math.isfinite(r.plan_thrust_need_n) and r.plan_thrust_need_n < 0.575


def test_auto_without_the_inner_loop_is_a_config_error(tmp_path: Path) -> None:
    from offboard.config import ConfigError

    doc = (CONFIGS / "missions" / "crazyflie.yaml").read_text().replace(
        "  actuator_tau_s: 0.072\n", "")
    f = tmp_path / "m.yaml"
    f.write_text(doc)
    with pytest.raises(ConfigError, match=r"controller\.gains = 'auto': needs the vehicle's "
                                          r"inner loop: vehicle\.actuator_tau_s is not set"):
        load_mission(f)


def test_thrust_verdict_uses_what_the_plan_needs() -> None:
    """Issue 10: the 30 g configuration that flew (peak 0.30-0.50 N) was refused on the
    rigorous bound (1.02 N against 0.575 N): now it passes on the planned need with a
    warning naming the rigorous bound; a 0.5 N vehicle is refused on the need."""
    m = load_mission(CONFIGS / "missions" / "crazyflie.yaml")
    r = check(m, n_samples=500)
    assert r.ok and r.thrust_bound_rigorous_n > 0.575
    assert any("rigorous thrust bound" in w for w in r.warnings)
    low = check(replace(m, vehicle=replace(m.vehicle, thrust_max_n=0.5)), n_samples=500)
    assert not low.ok and any("the plan needs up to" in x for x in low.reasons)


@pytest.mark.parametrize("output", ["rate", "torque"])
def test_pseudo_ff_is_the_law_with_b1_at_its_rotating_equilibrium(output: str) -> None:
    """pseudo_ff feeds -(delta/zeta) b3_d into b1: the same command as the law without it
    whose b1_hat sits at -(delta/zeta) b3_d (b3_d the reference's thrust axis), wherever
    the reference accelerates; b1_hat is then free to carry the true disturbance only."""
    from dataclasses import replace as dc_replace

    from offboard.control.backstepping import BacksteppingController
    from offboard.types import Reference, VehicleState

    p = load_mission(CONFIGS / "missions" / "f450.yaml").controller
    p = dc_replace(p, output=output, drag_max_1_s=0.0)
    a = BacksteppingController(p)
    b = BacksteppingController(dc_replace(p, pseudo_ff=False))
    g = p.g_m_s2
    st = VehicleState(3.0, (0.1, -0.05, -1.0), (0.3, 0.2, 0.0),
                      (1.0, 0.0, 0.05, 0.0, 1.0, -0.03, -0.05, 0.03, 1.0), (0.1, -0.2, 0.0))
    for acc in ((0.0, 0.0, 0.0), (0.16, -0.3, 0.1), (-1.0, 0.5, 0.0)):
        ref = Reference(3.0, (0.0, 0.0, -1.0), (0.3, 0.0, 0.0), acc)
        q = (-acc[0], -acc[1], g - acc[2])
        n = math.sqrt(sum(x * x for x in q))
        d = 1.0 / 1.5
        ea = (d, 0.0, 0.0, 0.0, d, 0.0, 0.0, 0.0, *a.est[8:])
        eb = (d, *(-(p.delta / p.zeta) * x / n for x in q), d, 0.0, 0.0, 0.0, *a.est[8:])
        ca, _, _ = a.evaluate(st, ref, ea)
        cb, _, _ = b.evaluate(st, ref, eb)
        assert ca.thrust_n == pytest.approx(cb.thrust_n, rel=1e-12)
        assert ca[1] == pytest.approx(cb[1], rel=1e-9, abs=1e-12)
        ff_off = BacksteppingController(dc_replace(p, pseudo_ff=False)).evaluate(st, ref, ea)[0]
        assert abs(ff_off.thrust_n - ca.thrust_n) > 1e-3  # the feed-forward matters
