"""The latency predictor against the rigid body it models (offboard.control.predictor)."""

from __future__ import annotations

import math

from offboard.control.predictor import LatencyPredictor, VelocityBias
from offboard.geometry import euler_to_rot
from offboard.types import VehicleState
from sitl.dynamics import rk4_step

G = 9.8


def _state(t: float = 1.0, rot: tuple = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0),
           omega: tuple = (0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(t, (1.0, -2.0, -3.0), (0.5, 0.2, -0.1), rot, omega)  # type: ignore


def test_no_horizon_or_no_history_returns_the_state() -> None:
    p = LatencyPredictor(G)
    st = _state()
    assert p.predict(st, 0.05, 0.2, (0.0, 0.0, 0.0)) is st  # nothing sent yet
    p.record(0.99, 2.0, (0.1, 0.0, 0.0))
    assert p.predict(st, 0.0, 0.2, (0.0, 0.0, 0.0)) is st
    assert p.predict(st, -1.0, 0.2, (0.0, 0.0, 0.0)) is st


def test_matches_the_plant_for_held_commands() -> None:
    """With an ideal rate loop (rate_tau_s = 0) and one command held over the horizon, the
    prediction is the rigid body of (1)-(2) with w = w_cmd (integrated here by RK4)."""
    rot = euler_to_rot(0.1, -0.05, 0.3)
    w_cmd = (0.4, -0.3, 0.1)
    thrust, m, b = 2.3, 0.22, (0.1, -0.2, 0.3)
    p = LatencyPredictor(G, rate_tau_s=0.0)
    t = 5.0
    for k in range(20):  # the same command sent for the last 20 ticks of 4 ms
        p.record(t - 0.08 + 0.004 * k, thrust, w_cmd)
    st = _state(t, rot, w_cmd)
    h = 0.04
    got = p.predict(st, h, m, b)
    s = (*st.pos_ned_m, *st.vel_ned_m_s, *rot, *w_cmd)
    for _ in range(40):  # reference: RK4 at 1 ms with the torque that holds w (w x Jw = 0
        s = rk4_step(s, 0.001, thrust, (0.0, 0.0, 0.0), m, (1e-3, 1e-3, 1e-3), b, G)
    assert abs(got.t_s - (t + h)) < 1e-12
    assert max(abs(a - c) for a, c in zip(got.pos_ned_m, s[0:3])) < 2e-5
    assert max(abs(a - c) for a, c in zip(got.vel_ned_m_s, s[3:6])) < 2e-4
    assert max(abs(a - c) for a, c in zip(got.rot_body_to_ned, s[6:15])) < 1e-6
    assert got.omega_frd_rad_s == w_cmd


def test_rate_loop_model_is_first_order() -> None:
    tau = 0.03
    p = LatencyPredictor(G, rate_tau_s=tau)
    t, h = 2.0, 0.05
    for k in range(25):
        p.record(t - 0.1 + 0.004 * k, 0.2 * G, (1.0, 0.0, 0.0))
    got = p.predict(_state(t), h, 0.2, (0.0, 0.0, 0.0))
    want = 1.0 - math.exp(-h / tau)
    assert abs(got.omega_frd_rad_s[0] - want) < 1e-9


def test_uses_the_commands_that_act_in_the_window() -> None:
    """The setpoints for states in [t - h, t) act in [t, t + h): a roll-rate command sent
    before that window, then a stop, must not roll the prediction."""
    p = LatencyPredictor(G, rate_tau_s=0.0)
    t, h = 3.0, 0.04
    for k in range(10):  # long ago: 1 rad/s of roll
        p.record(t - 0.2 + 0.004 * k, 0.2 * G, (1.0, 0.0, 0.0))
    for k in range(10):  # in the window: no rotation
        p.record(t - h + 0.004 * k, 0.2 * G, (0.0, 0.0, 0.0))
    got = p.predict(_state(t), h, 0.2, (0.0, 0.0, 0.0))
    assert got.rot_body_to_ned == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    # and the other way round: the window's command rolls it by w h
    p2 = LatencyPredictor(G, rate_tau_s=0.0)
    for k in range(10):
        p2.record(t - h + 0.004 * k, 0.2 * G, (1.0, 0.0, 0.0))
    got2 = p2.predict(_state(t), h, 0.2, (0.0, 0.0, 0.0))
    roll = math.atan2(got2.rot_body_to_ned[7], got2.rot_body_to_ned[8])
    assert abs(roll - 1.0 * h) < 1e-9


def test_hover_stays_put() -> None:
    """Hover thrust, level, no rates, b = 0: the prediction only coasts with the velocity."""
    p = LatencyPredictor(G)
    for k in range(20):
        p.record(1.0 - 0.08 + 0.004 * k, 0.25 * G, (0.0, 0.0, 0.0))
    st = _state(1.0)
    got = p.predict(st, 0.05, 0.25, (0.0, 0.0, 0.0))
    for a, c, v in zip(got.pos_ned_m, st.pos_ned_m, st.vel_ned_m_s):
        assert abs(a - (c + v * 0.05)) < 1e-12
    assert got.vel_ned_m_s == st.vel_ned_m_s


# ------------------------------------------------------------------ VelocityBias


def _moving(t: float, bias: tuple = (0.0, 0.0, 0.0),
            offset: tuple = (0.0, 0.0, 0.0)) -> VehicleState:
    """A 1 m circle at 0.5 rad/s with a slow vertical wave; its velocity is the exact rate of
    its position plus ``bias``."""
    w = 0.5
    pos = (offset[0] + math.cos(w * t), offset[1] + math.sin(w * t),
           offset[2] - 1.5 + 0.1 * math.sin(0.3 * t))
    vel = (-w * math.sin(w * t) + bias[0], w * math.cos(w * t) + bias[1],
           0.03 * math.cos(0.3 * t) + bias[2])
    return VehicleState(t, pos, vel, (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0),  # type: ignore
                        (0.0, 0.0, 0.0))


def _fly_bias(f: VelocityBias, t0: float, t1: float, dt: float = 0.01,
              **kw: tuple) -> VehicleState:
    out = None
    for k in range(round((t1 - t0) / dt) + 1):
        out = f.update(_moving(t0 + k * dt, **kw))
    assert out is not None
    return out


def test_velocity_bias_converges_to_minus_the_bias() -> None:
    c = (0.25, -0.2, 0.1)
    f = VelocityBias(1.0)
    _fly_bias(f, 0.0, 1.0, bias=c)
    assert max(abs(b + x) for b, x in zip(f.bias_ned_m_s, c)) > 0.05  # not there after 1 tau
    out = _fly_bias(f, 1.01, 8.0, bias=c)  # 8 tau
    assert all(abs(b + x) < 0.01 for b, x in zip(f.bias_ned_m_s, c)), f.bias_ned_m_s
    truth = _moving(out.t_s)
    assert all(abs(v - u) < 0.01 for v, u in zip(out.vel_ned_m_s, truth.vel_ned_m_s))


def test_velocity_bias_stays_zero_for_a_consistent_state() -> None:
    f = VelocityBias(1.0)
    for k in range(1001):
        out = f.update(_moving(0.01 * k))
        assert all(abs(b) < 0.005 for b in f.bias_ned_m_s), (k, f.bias_ned_m_s)
    truth = _moving(10.0)
    assert all(abs(v - u) < 0.005 for v, u in zip(out.vel_ned_m_s, truth.vel_ned_m_s))


def test_velocity_bias_restarts_after_a_gap_longer_than_tau() -> None:
    """No state for 3 tau, then the position has jumped by 2 m (an estimator reset): the
    jump is not read as a velocity; the filter picks up from the new position."""
    c = (0.25, -0.2, 0.1)
    f = VelocityBias(1.0)
    _fly_bias(f, 0.0, 8.0, bias=c)
    before = f.bias_ned_m_s
    jump = (2.0, -2.0, 1.0)
    f.update(_moving(11.0, bias=c, offset=jump))  # 3 s after the last state
    assert f.bias_ned_m_s == before
    _fly_bias(f, 11.01, 12.0, bias=c, offset=jump)
    assert all(abs(b + x) < 0.01 for b, x in zip(f.bias_ned_m_s, c)), f.bias_ned_m_s
    # a gap shorter than tau is integrated across: the same jump then moves the bias
    g = VelocityBias(1.0)
    _fly_bias(g, 0.0, 8.0, bias=c)
    g.update(_moving(8.5, bias=c, offset=jump))
    assert max(abs(b - a) for b, a in zip(g.bias_ned_m_s, before)) > 0.5


def test_velocity_bias_rejects_a_bad_tau() -> None:
    import pytest

    assert VelocityBias.make(None) is None
    for tau in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError):
            VelocityBias(tau)
