"""sigma and the projection hbar against Sec. II and Remark 1."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.saturation import Projection, Saturation

finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(finite, st.floats(0.01, 10))
def test_sigma_bounded_and_sign(x: float, smax: float) -> None:
    s = Saturation(smax)
    assert abs(s.value(x)) <= smax
    assert x * s.value(x) >= 0.0


@given(st.floats(-5, 5), st.floats(0.1, 5))
def test_sigma_derivative_and_integral(x: float, smax: float) -> None:
    s = Saturation(smax)
    h = 1e-6
    assert s.deriv(x) == pytest.approx((s.value(x + h) - s.value(x - h)) / (2 * h), abs=1e-6)
    assert s.value(x) == pytest.approx((s.integral(x + h) - s.integral(x - h)) / (2 * h),
                                       abs=1e-5)
    assert s.integral(x) >= 0.0


@st.composite
def projections(draw: st.DrawFn) -> Projection:
    lo = draw(st.floats(-100, 100))
    width = draw(st.floats(0.01, 100))
    eps = draw(st.floats(1e-3, 10))
    return Projection(lo, lo + width, eps)


@given(projections(), st.floats(-1e4, 1e4))
def test_projection_range_remark1(p: Projection, mu: float) -> None:
    """hbar lies in (mu_b - eps, mu_a + eps) and is the identity on [mu_b, mu_a]."""
    h = p.value(mu)
    assert p.lower - p.eps <= h <= p.upper + p.eps
    if p.lower <= mu <= p.upper:
        assert h == mu
    # monotone, strictly inside near the bounds
    assert p.value(mu + 1.0) >= h


@given(projections(), st.floats(-1e3, 1e3))
@settings(max_examples=300)
def test_projection_derivative_matches_fd(p: Projection, mu: float) -> None:
    h = 1e-4 * min(1.0, p.eps)
    fd = (p.value(mu + h) - p.value(mu - h)) / (2 * h)
    assert p.deriv(mu) == pytest.approx(fd, abs=1e-4)
    fd2 = (p.antiderivative(mu + h) - p.antiderivative(mu - h)) / (2 * h)
    assert p.value(mu) == pytest.approx(fd2, rel=1e-5, abs=1e-4 * max(1.0, abs(mu)))


def test_projection_is_c1_at_the_bounds() -> None:
    p = Projection(-1.0, 2.0, 0.1)
    for b in (p.lower, p.upper):
        for side in (-1e-9, 1e-9):
            assert p.value(b + side) == pytest.approx(b, abs=1e-8)
            assert p.deriv(b + side) == pytest.approx(1.0, abs=1e-7)


@given(projections(), st.floats(0, 1), st.floats(-1e3, 1e3))
def test_lyapunov_term_positive_definite(p: Projection, frac: float, est: float) -> None:
    """Remark 1: the integral terms of (4) are >= 0, zero only at the truth."""
    truth = p.lower + frac * (p.upper - p.lower)
    v = p.lyapunov_term(est, truth)
    assert v >= -1e-9
    assert p.lyapunov_term(truth, truth) == 0.0
    ref = p.antiderivative(est) - p.antiderivative(truth) - truth * (est - truth)
    assert v == pytest.approx(ref, rel=1e-6, abs=1e-6 * max(1.0, ref, truth * truth))


def test_bad_projection_rejected() -> None:
    with pytest.raises(ValueError):
        Projection(1.0, 1.0, 0.1)
    with pytest.raises(ValueError):
        Projection(0.0, 1.0, 0.0)
    with pytest.raises(ValueError):
        Saturation(0.0)
    assert math.isfinite(Projection(0.0, 1.0, 1e-3).value(1e6))
