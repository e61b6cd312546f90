"""Sec. IV-B against Theorem 2: the identity dV/dt = (23), the thrust bounds, the outputs."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.backstepping import (
    BacksteppingController,
    ControllerParams,
    PlantTruth,
)
from offboard.geometry import quat_to_rot
from offboard.trajectory import Lissajous
from offboard.types import RateCommand, TorqueCommand, VehicleState
from sitl.dynamics import derivative

PAPER = ControllerParams()
TRAJ = Lissajous(wx_rad_s=0.9, wy_rad_s=0.6)


def _vstate(t: float, x: list[float] | tuple[float, ...]) -> VehicleState:
    return VehicleState(t, (x[0], x[1], x[2]), (x[3], x[4], x[5]), tuple(x[6:15]),
                        (x[15], x[16], x[17]))  # type: ignore[arg-type]


def _gyro_residual(ctrl: BacksteppingController, st: VehicleState, z3: tuple[float, float],
                   j: tuple[float, float, float]) -> float:
    """z3 . delta [-(J3-J1) w1 w3 / J2, (J2-J3) w2 w3 / J1] (docs/controller.md,
    correction 4), absent from (23)."""
    w1, w2, w3 = st.omega_frd_rad_s
    j1, j2, j3 = j
    dl = ctrl.params.delta
    return dl * (z3[0] * (-(j3 - j1) * w1 * w3 / j2) + z3[1] * ((j2 - j3) * w2 * w3 / j1))


vec = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
quat = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda q: sum(c * c for c in q) > 0.05
)


@st.composite
def scenario(draw: st.DrawFn, symmetric: bool) -> tuple:
    p = [3.0 * c for c in draw(vec)]
    v = [2.0 * c for c in draw(vec)]
    q = draw(quat)
    if q[0] < 0.3:  # keep clear of inverted attitudes where T < 0 is the (valid) law's answer
        q = (abs(q[0]) + 0.3, q[1], q[2], q[3])
    r = quat_to_rot(q)
    w = [1.5 * c for c in draw(vec)]
    if symmetric:
        w[2] = 0.0
    m = draw(st.floats(0.1, 0.3))
    b = tuple(draw(vec))
    j1 = draw(st.floats(0.5, 2.0)) * 6.5e-4
    j2 = j1 if symmetric else draw(st.floats(0.5, 2.0)) * 6.5e-4
    j = (j1, j2, draw(st.floats(1.0, 3.0)) * 6.5e-4)
    d = draw(st.floats(2.5, 11.0))  # Delta estimates, partly outside [1/m_max, 1/m_min]
    est = (d, *(1.2 * c for c in draw(vec)), draw(st.floats(2.5, 11.0)),
           *(1.2 * c for c in draw(vec)),
           -1.0 / (draw(st.floats(0.25, 3.2)) * j2), 1.0 / (draw(st.floats(0.25, 3.2)) * j1))
    t = draw(st.floats(0.0, 30.0))
    return t, [*p, *v, *r, *w], est, PlantTruth(m, j, b)


def _check_identity(t: float, x: list[float], est: tuple, truth: PlantTruth) -> None:
    ctrl = BacksteppingController(PAPER)
    g = PAPER.g_m_s2

    def flow(tt: float, xx: list[float], ee: tuple) -> tuple[list[float], tuple, object]:
        cmd, ed, status = ctrl.evaluate(_vstate(tt, xx), TRAJ.update(tt), ee)
        dx = derivative(tuple(xx), cmd.thrust_n, cmd.torque_frd_nm, truth.mass_kg, truth.j_kg_m2,
                        truth.b_v_m_s2, g)
        return list(dx), ed, status

    dx, ed, status = flow(t, x, est)
    h = 1e-6

    def v_state(sign: float) -> float:
        xx = [a + sign * h * b for a, b in zip(x, dx)]
        ee = tuple(a + sign * h * b for a, b in zip(est, ed))
        return ctrl.lyapunov_parts(_vstate(t + sign * h, xx), TRAJ.update(t + sign * h), ee,
                                   truth)[0]

    vdot = (v_state(1.0) - v_state(-1.0)) / (2 * h) + ctrl.lyapunov_est_rate(est, ed, truth)
    expected = status.vdot_rhs + _gyro_residual(ctrl, _vstate(t, x), status.z3, truth.j_kg_m2)
    scale = 1.0 + abs(expected) + abs(ctrl.lyapunov_est_rate(est, ed, truth))
    assert vdot == pytest.approx(expected, abs=2e-5 * scale)


@given(scenario(symmetric=True))
@settings(max_examples=150, deadline=None)
def test_vdot_equals_eq23_random_states(sc: tuple) -> None:
    """Theorem 2: with J1 = J2 and w3 = 0, V' is exactly (23) at any state and estimate."""
    _check_identity(*sc)


@given(scenario(symmetric=False))
@settings(max_examples=100, deadline=None)
def test_vdot_with_gyroscopic_term(sc: tuple) -> None:
    """Otherwise V' = (23) + z3 . (the gyroscopic term that (17) drops, docs/controller.md,
    correction 4)."""
    _check_identity(*sc)


def test_identity_detects_the_printed_sign_of_21() -> None:
    """The check can fail: the printed sign of (21) breaks the identity."""

    class Printed(BacksteppingController):
        def evaluate(self, state, ref, est):  # type: ignore[no-untyped-def]
            cmd, ed, status = super().evaluate(state, ref, est)
            ed = (*ed[:5], -ed[5], -ed[6], -ed[7], *ed[8:])
            return cmd, ed, status

    ctrl = Printed(PAPER)
    truth = PlantTruth(0.2, (6.5e-4, 6.5e-4, 1.3e-3), (0.1, 0.2, 0.3))
    x = [0.3, -0.2, -1.0, 0.5, 0.2, -0.1, *quat_to_rot((0.98, 0.1, -0.15, 0.05)), 0.4, -0.3, 0.0]
    est = (5.0, 0.0, 0.0, 0.0, 5.0, 0.5, -0.4, 0.3, -1538.0, 1538.0)
    _, ed, _ = ctrl.evaluate(_vstate(1.0, x), TRAJ.update(1.0), est)
    wrong = ctrl.lyapunov_est_rate(est, ed, truth)
    right = BacksteppingController(PAPER).lyapunov_est_rate(
        est, (*ed[:5], -ed[5], -ed[6], -ed[7], *ed[8:]), truth)
    assert abs(wrong - right) > 1e-3


@given(scenario(symmetric=False), st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
@settings(max_examples=300, deadline=None)
def test_thrust_within_rigorous_bound(sc: tuple, ax: float, ay: float, az: float) -> None:
    """|T| never exceeds the rigorous bound at any state, estimate or reference."""
    t, x, est, _ = sc
    ref = TRAJ.update(t)
    ref = type(ref)(t, ref.pos_ned_m, ref.vel_ned_m_s, (ax, ay, az), ref.jerk_ned_m_s3,
                    ref.snap_ned_m_s4)
    cmd, _, status = BacksteppingController(PAPER).evaluate(_vstate(t, x), ref, est)
    assert abs(cmd.thrust_n) <= status.thrust_bound_rigorous_n + 1e-12


def test_paper_bound_28_is_not_rigorous() -> None:
    """(28) as printed can be exceeded (all axes saturated, m_hat at m_max).

    See docs/controller.md, "Thrust bounds".
    """
    p = ControllerParams(m_hat0_kg=0.3)
    ctrl = BacksteppingController(p)
    x = [0.0, 0.0, 20.0, 0.0, 0.0, 20.0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0.0, 0.0]
    est = (1.0 / 0.3 - 0.099, 1.05, 1.05, 1.05, 1.0 / 0.3, 0, 0, 0, -1538.0, 1538.0)
    ref = TRAJ.update(0.0)
    cmd, _, status = ctrl.evaluate(_vstate(0.0, x), ref, est)
    assert cmd.thrust_n > status.thrust_bound_paper_n
    assert cmd.thrust_n <= status.thrust_bound_rigorous_n


def test_rate_output_zeroes_z3_condition() -> None:
    """Rate output: w_cmd = [-n2/delta, n1/delta, 0], so z3(w_cmd) = 0 (eq. 16)."""
    p = ControllerParams(output="rate")
    ctrl = BacksteppingController(p)
    x = [0.5, -0.3, -1.0, 0.1, 0.2, 0.0, *quat_to_rot((0.97, 0.1, -0.2, 0.1)), 0.0, 0.0, 0.0]
    cmd, _ = ctrl.step(_vstate(2.0, x), TRAJ.update(2.0), 0.004)
    assert isinstance(cmd, RateCommand)
    x2 = x[:15] + list(cmd.omega_frd_rad_s)
    _, status = BacksteppingController(p).step(_vstate(2.0, x2), TRAJ.update(2.0), 0.004)
    assert status.z3[0] == pytest.approx(0.0, abs=1e-9)
    assert status.z3[1] == pytest.approx(0.0, abs=1e-9)
    assert cmd.omega_frd_rad_s[2] == 0.0


def test_rate_clip_and_feedforward() -> None:
    base = ControllerParams(output="rate")
    x = [2.0, -1.0, 1.0, 0.0, 0.0, 0.0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0.0, 0.0]
    ref = TRAJ.update(0.0)
    raw, _ = BacksteppingController(base).step(_vstate(0.0, x), ref, 0.004)
    assert max(abs(w) for w in raw.omega_frd_rad_s) > 2.0
    clipped, _ = BacksteppingController(
        ControllerParams(output="rate", rate_clip_rad_s=2.0)).step(_vstate(0.0, x), ref, 0.004)
    assert max(abs(w) for w in clipped.omega_frd_rad_s) <= 2.0
    ff, _ = BacksteppingController(
        ControllerParams(output="rate", tau_ff_s=0.03)).step(_vstate(0.0, x), ref, 0.004)
    assert ff.omega_frd_rad_s[:2] != raw.omega_frd_rad_s[:2]


def test_torque_mapping_18_and_status() -> None:
    ctrl = BacksteppingController(PAPER)
    x = [0.2, 0.1, -1.2, 0.0, 0.3, 0.0, *quat_to_rot((0.99, 0.05, -0.1, 0.0)), 0.1, 0.2, 0.0]
    cmd, status = ctrl.step(_vstate(1.0, x), TRAJ.update(1.0), 0.001)
    assert isinstance(cmd, TorqueCommand)
    assert cmd.torque_frd_nm[2] == 0.0  # the paper leaves tau3 = 0 (yaw: none)
    assert status.m_hat_kg == pytest.approx(0.15)
    assert status.j_hat_kg_m2 == pytest.approx((6.5e-4, 6.5e-4))
    assert math.isfinite(status.vdot_rhs)
    # forward Euler: the estimate moved by dt * law (14)
    assert ctrl.est[0] != PAPER.initial_estimates()[0]


def test_non_adaptive_keeps_estimates() -> None:
    p = ControllerParams(adaptive=False, m_hat0_kg=0.2, b_hat0_m_s2=(0.1, 0.2, 0.3))
    ctrl = BacksteppingController(p)
    x = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0.0, 0.0]
    for k in range(10):
        ctrl.step(_vstate(k * 1e-3, x), TRAJ.update(k * 1e-3), 1e-3)
    assert ctrl.est == p.initial_estimates()


def test_yaw_hold_commands_back_to_start_heading() -> None:
    p = ControllerParams(output="rate", yaw_mode="hold")
    ctrl = BacksteppingController(p)
    x0 = [0.0, 0.0, -1.5, 0.0, 0.0, 0.0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0.0, 0.0]
    ctrl.step(_vstate(0.0, x0), TRAJ.update(0.0), 0.004)  # latches heading 0
    yawed = [*x0[:6], *quat_to_rot((math.cos(0.1), 0, 0, math.sin(0.1))), 0.0, 0.0, 0.0]
    cmd, _ = ctrl.step(_vstate(0.004, yawed), TRAJ.update(0.004), 0.004)
    assert cmd.omega_frd_rad_s[2] < 0.0  # yawed +0.2 rad: turn back


def test_bad_params_rejected() -> None:
    with pytest.raises(ValueError, match="equilibrium"):
        ControllerParams(delta=0.8)
    with pytest.raises(ValueError):
        ControllerParams(m_hat0_kg=0.5)
    with pytest.raises(ValueError):
        ControllerParams(output="attitude")
