"""Sec. IV-A: the SDS controller gives dVb/dt = -W (eq. 8) and Theorem 1's input bound."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.saturation import Projection, Saturation
from offboard.control.sds import SdsController

LAM, B = 2.0, 0.4  # true plant x'' = lambda u + b
CTRL = SdsController(
    kappa_a=2.0, kappa_b=1.5, zeta=0.6, alpha=0.5, beta=0.8, sigma=Saturation(1.2),
    proj_lambda=Projection(0.5, 4.0, 0.05), proj_b=Projection(-1.0, 1.0, 0.05),
)


def xd(t: float) -> tuple[float, float, float]:
    return math.sin(0.7 * t), 0.7 * math.cos(0.7 * t), -0.49 * math.sin(0.7 * t)


def f(t: float, s: list[float]) -> tuple[list[float], float, float]:
    x, v, lh, bh = s
    d, dd, ddd = xd(t)
    u, ldot, bdot, st_ = CTRL.evaluate(x, v, d, dd, ddd, lh, bh)
    return [v, LAM * u + B, ldot, bdot], st_.W, u


def test_vb_dot_equals_minus_w_along_flight() -> None:
    s = [3.0, -1.0, 1.0, 0.0]
    dt = 2e-3
    t = 0.0
    vb, w, us = [], [], []
    for _ in range(15000):
        k1, wk, u = f(t, s)
        d, dd, _ = xd(t)
        vb.append(CTRL.lyapunov(s[0], s[1], d, dd, s[2], s[3], LAM, B))
        w.append(wk)
        us.append(u)
        k2, _, _ = f(t + dt / 2, [a + dt / 2 * b for a, b in zip(s, k1)])
        k3, _, _ = f(t + dt / 2, [a + dt / 2 * b for a, b in zip(s, k2)])
        k4, _, _ = f(t + dt, [a + dt * b for a, b in zip(s, k3)])
        s = [a + dt / 6 * (p + 2 * q + 2 * r + z) for a, p, q, r, z in zip(s, k1, k2, k3, k4)]
        t += dt
    res = max(abs((vb[i + 1] - vb[i - 1]) / (2 * dt) + w[i]) for i in range(1, len(vb) - 1))
    assert res <= 1e-4 * max(w)
    assert all(x >= 0 for x in w)
    # Theorem 1: Vb is non-increasing and W -> 0 (Barbalat), |u| within the bound
    assert all(b <= a + 1e-9 for a, b in zip(vb, vb[1:]))
    n = len(w)
    assert max(w[-n // 10:]) < 1e-2 * max(w)
    assert abs(s[0] - xd(t)[0]) < 0.1 * 3.0
    assert max(abs(u) for u in us) <= CTRL.input_bound(0.49)


@given(
    st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3),
    st.floats(-0.49, 0.49), st.floats(-100, 100), st.floats(-100, 100),
)
@settings(max_examples=300)
def test_input_bound_theorem1(x: float, v: float, d: float, dd: float, ddd: float,
                              lh: float, bh: float) -> None:
    u, _, _, _ = CTRL.evaluate(x, v, d, dd, ddd, lh, bh)
    assert abs(u) <= CTRL.input_bound(0.49) + 1e-12


@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.2, 5), st.floats(-2, 2))
@settings(max_examples=200)
def test_vb_dot_pointwise(x: float, v: float, lh: float, bh: float) -> None:
    """dVb/dt along the vector field equals -W at random states (central difference)."""
    t, h = 0.3, 1e-6
    s = [x, v, lh, bh]
    k, w, _ = f(t, s)

    def vb(tt: float, ss: list[float]) -> float:
        d, dd, _ = xd(tt)
        return CTRL.lyapunov(ss[0], ss[1], d, dd, ss[2], ss[3], LAM, B)

    fwd = vb(t + h, [a + h * b for a, b in zip(s, k)])
    bwd = vb(t - h, [a - h * b for a, b in zip(s, k)])
    assert (fwd - bwd) / (2 * h) == __import__("pytest").approx(-w, abs=1e-5 * (1 + w))
