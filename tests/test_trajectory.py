"""Tests for offboard.trajectory: analytic derivatives, C4 splines, blends, checks."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.trajectory import (
    Circle,
    FigureEight,
    Hover,
    Lissajous,
    PolynomialC4,
    Sequence,
    Shifted,
    Transition,
    derivative_maxima,
    from_config,
    max_gravity_minus_acc,
)
from offboard.types import Reference

H = 1e-4  # finite-difference step
FAST = settings(max_examples=40, deadline=None)


def derivs(r: Reference) -> tuple[tuple[float, float, float], ...]:
    return (r.pos_ned_m, r.vel_ned_m_s, r.acc_ned_m_s2, r.jerk_ned_m_s3, r.snap_ned_m_s4)


def norm(v) -> float:
    return math.sqrt(sum(x * x for x in v))


def assert_fd_consistent(traj, times, rtol: float = 1e-5, scale_times=()) -> None:
    """Each derivative k = 1..4 matches a central difference of derivative k - 1.

    The tolerance is ``rtol`` of the largest magnitude of derivative k sampled at
    ``times`` and ``scale_times``, plus a round-off term (eps * |derivative k-1| / h).
    """
    refs = [traj.update(t) for t in times]
    sampled = refs + [traj.update(t) for t in scale_times]
    scale = [max(norm(derivs(r)[k]) for r in sampled) for k in range(5)]
    for t, r in zip(times, refs, strict=True):
        plus, minus = derivs(traj.update(t + H)), derivs(traj.update(t - H))
        for k in range(1, 5):
            tol = rtol * scale[k] + 1e-11 * scale[k - 1] + 1e-12
            for ax in range(3):
                fd = (plus[k - 1][ax] - minus[k - 1][ax]) / (2 * H)
                got = derivs(r)[k][ax]
                assert abs(fd - got) <= tol, (traj.name, t, k, ax, fd, got, tol)


def times_in(t0: float, t1: float, n: int = 25) -> list[float]:
    return [t0 + (t1 - t0) * (i + 0.5) / n for i in range(n)]


def rx(a: float, v) -> tuple[float, float, float]:
    c, s = math.cos(a), math.sin(a)
    return (v[0], c * v[1] - s * v[2], s * v[1] + c * v[2])


# --------------------------------------------------------------------------- strategies

amp = st.floats(-5.0, 5.0)
freq = st.floats(0.05, 2.0)
angle = st.floats(-math.pi, math.pi)
coord = st.floats(-10.0, 10.0)
point = st.tuples(coord, coord, coord)


@st.composite
def lissajous_params(draw):
    return dict(
        ax_m=draw(amp),
        ay_m=draw(amp),
        az_m=draw(amp),
        wx_rad_s=draw(freq),
        wy_rad_s=draw(freq),
        phase_x_rad=draw(angle),
        phase_y_rad=draw(angle),
        tilt_rad=draw(st.floats(-math.pi / 2, math.pi / 2)),
        center_ned_m=draw(point),
    )


@st.composite
def polynomial_params(draw):
    n = draw(st.integers(2, 6))
    wps = [draw(st.tuples(amp, amp, amp)) for _ in range(n)]
    t = draw(st.floats(-5.0, 5.0))
    times = [t]
    for _ in range(n - 1):
        t += draw(st.floats(1.0, 5.0))
        times.append(t)
    return wps, times


# --------------------------------------------------------------------------- finite differences


@FAST
@given(lissajous_params(), st.lists(st.floats(0.0, 200.0), min_size=5, max_size=20))
def test_lissajous_derivatives_match_finite_differences(params, times):
    assert_fd_consistent(Lissajous(**params), times, scale_times=times_in(0.0, 200.0, 400))


@FAST
@given(polynomial_params(), st.lists(st.floats(0.0, 1.0), min_size=5, max_size=20))
def test_polynomial_derivatives_match_finite_differences(params, fractions):
    wps, ts = params
    traj = PolynomialC4(wps, ts)
    # Stay 2h inside the ends: the 5th derivative jumps there (the hold is only C4).
    a, b = ts[0] + 2 * H, ts[-1] - 2 * H
    # Knots included: the spline is smooth across them.
    times = [a + f * (b - a) for f in fractions] + list(ts[1:-1])
    assert_fd_consistent(traj, times, scale_times=times_in(ts[0], ts[-1], 200))


@FAST
@given(point, st.floats(0.1, 5.0), st.floats(-2.0, 2.0), angle)
def test_circle_derivatives_match_finite_differences(c, r, w, ph):
    assert_fd_consistent(Circle(c, r, w, ph), times_in(-10.0, 50.0))


@FAST
@given(point, amp, amp, st.floats(-2.0, 2.0))
def test_figure_eight_derivatives_match_finite_differences(c, ax, ay, w):
    assert_fd_consistent(FigureEight(c, ax, ay, w), times_in(-10.0, 50.0))


def test_hover_derivatives_are_zero_and_consistent():
    traj = Hover((1.0, 2.0, -1.5), yaw_rad=0.3)
    assert_fd_consistent(traj, times_in(0.0, 10.0))
    r = traj.update(3.0)
    assert r.pos_ned_m == (1.0, 2.0, -1.5)
    assert r.yaw_rad == 0.3 and r.yaw_rate_rad_s == 0.0
    assert all(v == (0.0, 0.0, 0.0) for v in derivs(r)[1:])


def test_transition_shifted_sequence_derivatives_match_finite_differences():
    liss = Lissajous()
    start = Hover((0.0, 0.0, 0.0)).update(0.0)
    tr = Transition(start, liss.update(0.0), 1.0, 6.0)
    assert_fd_consistent(tr, times_in(1.0 + 2 * H, 7.0 - 2 * H))
    assert_fd_consistent(Shifted(liss, (1.0, -2.0, 0.5)), times_in(0.0, 60.0))
    seq = Sequence([(0.0, tr), (7.0, liss)])
    assert_fd_consistent(seq, times_in(1.0 + 2 * H, 7.0 - 2 * H) + times_in(7.0 + 2 * H, 60.0))


# --------------------------------------------------------------------------- PolynomialC4


@FAST
@given(polynomial_params())
def test_polynomial_passes_through_waypoints(params):
    wps, ts = params
    traj = PolynomialC4(wps, ts)
    for w, t in zip(wps, ts, strict=True):
        # Exact: each segment is expanded about its knots.
        assert traj.update(t).pos_ned_m == tuple(float(x) for x in w)


@FAST
@given(polynomial_params())
def test_polynomial_is_c4_across_knots(params):
    wps, ts = params
    traj = PolynomialC4(wps, ts)
    eps = 1e-9
    refs = [traj.update(t) for t in times_in(ts[0], ts[-1], 200)]
    scale = [max(norm(derivs(r)[k]) for r in refs) + 1.0 for k in range(5)]
    for t in ts[1:-1]:
        lo, hi = derivs(traj.update(t - eps)), derivs(traj.update(t + eps))
        for k in range(5):
            for ax in range(3):
                # A jump would be O(scale); the slope contributes O(eps * scale).
                assert abs(hi[k][ax] - lo[k][ax]) <= 1e-7 * scale[k], (t, k, ax, lo, hi)


@FAST
@given(polynomial_params())
def test_polynomial_at_rest_at_ends_and_holds_outside(params):
    wps, ts = params
    traj = PolynomialC4(wps, ts)
    refs = [traj.update(t) for t in times_in(ts[0], ts[-1], 200)]
    scale = [max(norm(derivs(r)[k]) for r in refs) + 1.0 for k in range(5)]
    eps = 1e-9
    # Just inside each end the derivatives 1..4 must be ~0 (a jump would be O(scale)).
    for t, w in ((ts[0] + eps, wps[0]), (ts[-1] - eps, wps[-1])):
        d = derivs(traj.update(t))
        assert d[0] == pytest.approx(w, abs=1e-8)
        for k in range(1, 5):
            assert norm(d[k]) <= 1e-7 * scale[k], (t, k, d[k], scale[k])
    before, after = traj.update(ts[0] - 7.0), traj.update(ts[-1] + 7.0)
    assert before.pos_ned_m == tuple(float(x) for x in wps[0])
    assert after.pos_ned_m == tuple(float(x) for x in wps[-1])
    for r in (before, after):
        assert all(v == (0.0, 0.0, 0.0) for v in derivs(r)[1:])
    assert traj.duration_s == ts[-1]


def test_polynomial_does_not_stop_at_interior_waypoints():
    traj = PolynomialC4([(0, 0, 0), (1, 0, -1), (2, 0, -2)], [0.0, 2.0, 4.0])
    r = traj.update(2.0)
    assert r.pos_ned_m == (1.0, 0.0, -1.0)
    assert r.vel_ned_m_s[0] > 0.3 and r.vel_ned_m_s[2] < -0.3
    assert 0.0 < traj.update(1.0).pos_ned_m[0] < 1.0


@FAST
@given(polynomial_params(), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=10))
def test_polynomial_is_the_degree9_clamped_spline(params, fractions):
    """Interior knot derivatives come from the min-crackle (degree-9) interpolating spline."""
    import numpy as np
    from scipy.interpolate import make_interp_spline

    wps, ts = params
    traj = PolynomialC4(wps, ts)
    bc = [(k, np.zeros(3)) for k in (1, 2, 3, 4)]
    spl = make_interp_spline(np.array(ts), np.array(wps), k=9, bc_type=(bc, bc))
    grid = times_in(ts[0], ts[-1], 100)
    scale = [max(norm(derivs(traj.update(t))[k]) for t in grid) + 1.0 for k in range(5)]
    for f in fractions:
        t = ts[0] + f * (ts[-1] - ts[0])
        got = derivs(traj.update(t))
        for k in range(5):
            want = spl(t, nu=k)
            assert got[k] == pytest.approx(want.tolist(), abs=1e-8 * scale[k]), (t, k)


@pytest.mark.parametrize(
    "wps, ts",
    [
        ([(0, 0, 0)], [0.0]),
        ([(0, 0, 0), (1, 1, 1)], [0.0]),
        ([(0, 0, 0), (1, 1, 1), (2, 2, 2)], [0.0, 1.0, 1.0]),
        ([(0, 0, 0), (1, 1, 1)], [1.0, 0.0]),
        ([(0, 0), (1, 1, 1)], [0.0, 1.0]),
        ([(0, 0, float("nan")), (1, 1, 1)], [0.0, 1.0]),
    ],
)
def test_polynomial_rejects_bad_input(wps, ts):
    with pytest.raises(ValueError):
        PolynomialC4(wps, ts)


# --------------------------------------------------------------------------- Transition


vec = st.tuples(amp, amp, amp)


@st.composite
def references(draw):
    return Reference(
        0.0, draw(vec), draw(vec), draw(vec), draw(vec), draw(vec), draw(angle), draw(amp)
    )


def assert_state_matches(got: Reference, want: Reference, tol: float = 1e-12) -> None:
    for k, (g, w) in enumerate(zip(derivs(got), derivs(want), strict=True)):
        assert g == pytest.approx(w, rel=tol, abs=tol), k
    assert _wrap(got.yaw_rad - want.yaw_rad) == pytest.approx(0.0, abs=tol)
    assert got.yaw_rate_rad_s == pytest.approx(want.yaw_rate_rad_s, abs=tol)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@FAST
@given(references(), references(), st.floats(-10.0, 10.0), st.floats(0.5, 20.0))
def test_transition_matches_both_end_states(start, end, t0, dur):
    tr = Transition(start, end, t0, dur)
    assert_state_matches(tr.update(t0), start)
    assert_state_matches(tr.update(t0 + dur), end)
    # Clamped outside the blend interval.
    assert_state_matches(tr.update(t0 - 3.0), start)
    assert_state_matches(tr.update(t0 + dur + 3.0), end)
    assert tr.update(t0 - 3.0).t_s == t0 - 3.0
    assert tr.duration_s == pytest.approx(t0 + dur)


def test_transition_takes_the_short_way_in_yaw():
    a = Reference(0.0, (0.0, 0.0, 0.0), yaw_rad=3.0)
    b = Reference(0.0, (0.0, 0.0, 0.0), yaw_rad=-3.0)
    tr = Transition(a, b, 0.0, 2.0)
    mid = tr.update(1.0).yaw_rad
    assert abs(_wrap(mid - math.pi)) < 0.2  # goes through pi, not through 0


def test_transition_rejects_nonpositive_duration():
    r = Reference(0.0, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        Transition(r, r, 0.0, 0.0)


# --------------------------------------------------------------------------- paper checks


def test_paper_lissajous_initial_point():
    r = Lissajous().update(0.0)
    assert r.pos_ned_m == pytest.approx(rx(math.pi / 20, (2.0, 0.0, -1.5)), abs=1e-12)
    assert r.yaw_rad == 0.0


@FAST
@given(lissajous_params(), st.floats(-50.0, 50.0))
def test_lissajous_matches_definition(params, t):
    r = Lissajous(**params).update(t)
    local = (
        params["ax_m"] * math.sin(params["wx_rad_s"] * t + params["phase_x_rad"]),
        params["ay_m"] * math.sin(params["wy_rad_s"] * t + params["phase_y_rad"]),
        params["az_m"],
    )
    want = [
        c + p for c, p in zip(params["center_ned_m"], rx(params["tilt_rad"], local), strict=True)
    ]
    assert r.pos_ned_m == pytest.approx(want, abs=1e-9)


def test_paper_case_i_gravity_bound():
    out = max_gravity_minus_acc(Lissajous(wx_rad_s=0.3, wy_rad_s=0.2), 0.0, 60.0, 9.8, 2000)
    assert out["inf_norm"] == pytest.approx(9.8 + 0.08 * math.sin(math.pi / 20), abs=1e-4)
    assert round(out["inf_norm"], 4) == 9.8125
    assert round(0.3 * (out["inf_norm"] + 1 + 3 * 1.5 + 1.5), 2) == 5.04
    assert out["inf_norm"] <= out["two_norm"] <= math.sqrt(3) * out["inf_norm"]


class _ConstantAcc:
    name = "constant_acc"
    duration_s = None

    def __init__(self, acc):
        self.acc = acc

    def update(self, t_s: float) -> Reference:
        return Reference(t_s, (0.0, 0.0, 0.0), acc_ned_m_s2=self.acc)


def test_gravity_bound_sign_convention():
    # Accelerating upwards (acc_z < 0 in NED) needs more thrust: ||g u3 - a|| = g + 2.
    out = max_gravity_minus_acc(_ConstantAcc((0.0, 0.0, -2.0)), 0.0, 1.0, 9.8, 10)
    assert out["inf_norm"] == pytest.approx(11.8)
    out = max_gravity_minus_acc(_ConstantAcc((3.0, -4.0, 1.8)), 0.0, 1.0, 9.8, 10)
    assert out["inf_norm"] == pytest.approx(8.0)
    assert out["two_norm"] == pytest.approx(math.sqrt(9 + 16 + 64))


def test_gravity_bound_for_hover_is_g():
    out = max_gravity_minus_acc(Hover((0.0, 0.0, -1.0)), 0.0, 5.0, 9.81, 50)
    assert out == {"inf_norm": 9.81, "two_norm": 9.81}


def test_derivative_maxima_circle_is_analytic():
    r, w = 1.5, 0.8
    m = derivative_maxima(Circle((0.0, 0.0, -2.0), r, w), 0.0, 20.0, n=500)
    assert m["max_vel_m_s"] == pytest.approx(r * w, rel=1e-12)
    assert m["max_acc_m_s2"] == pytest.approx(r * w**2, rel=1e-12)
    assert m["max_jerk_m_s3"] == pytest.approx(r * w**3, rel=1e-12)
    assert m["max_snap_m_s4"] == pytest.approx(r * w**4, rel=1e-12)
    zero = derivative_maxima(Hover((0.0, 0.0, -1.0)), 0.0, 1.0)
    assert set(zero.values()) == {0.0}


def test_analysis_rejects_bad_ranges():
    with pytest.raises(ValueError):
        derivative_maxima(Hover((0.0, 0.0, 0.0)), 1.0, 0.0)
    with pytest.raises(ValueError):
        max_gravity_minus_acc(Hover((0.0, 0.0, 0.0)), 0.0, 1.0, 9.8, n=1)


# --------------------------------------------------------------------------- shapes


def test_circle_and_figure_eight_shapes():
    c = (1.0, -1.0, -2.0)
    circ = Circle(c, 2.0, 0.5, phase_rad=0.3)
    fig = FigureEight(c, 3.0, 1.5, 0.4)
    xs, ys = [], []
    for t in times_in(0.0, 2 * math.pi / 0.4, 400):
        p = circ.update(t).pos_ned_m
        assert math.hypot(p[0] - c[0], p[1] - c[1]) == pytest.approx(2.0)
        assert p[2] == c[2]
        q = fig.update(t).pos_ned_m
        xs.append(q[0] - c[0])
        ys.append(q[1] - c[1])
        assert q[2] == c[2]
    assert max(map(abs, xs)) == pytest.approx(3.0, rel=1e-3)
    assert max(map(abs, ys)) == pytest.approx(1.5, rel=1e-3)
    assert circ.update(0.0).pos_ned_m == pytest.approx(
        (c[0] + 2.0 * math.cos(0.3), c[1] + 2.0 * math.sin(0.3), c[2])
    )


# --------------------------------------------------------------------------- wrappers


def test_shifted_offsets_position_only():
    liss = Lissajous()
    sh = Shifted(liss, [1.0, 2.0, -3.0])
    for t in (0.0, 1.7, 33.3):
        a, b = liss.update(t), sh.update(t)
        assert b.pos_ned_m == pytest.approx(
            (a.pos_ned_m[0] + 1.0, a.pos_ned_m[1] + 2.0, a.pos_ned_m[2] - 3.0)
        )
        assert derivs(a)[1:] == derivs(b)[1:]
        assert (a.yaw_rad, a.yaw_rate_rad_s, a.t_s) == (b.yaw_rad, b.yaw_rate_rad_s, b.t_s)
    assert sh.duration_s is None


def test_sequence_gives_each_segment_its_own_clock():
    poly = PolynomialC4([(0, 0, 0), (1, 1, -1)], [0.0, 4.0])
    liss = Lissajous()
    seq = Sequence([(2.0, poly), (10.0, liss)])
    r = seq.update(12.5)
    assert r.t_s == 12.5
    assert derivs(r) == derivs(liss.update(2.5))
    assert derivs(seq.update(4.0)) == derivs(poly.update(2.0))
    assert derivs(seq.update(10.0)) == derivs(liss.update(0.0))
    assert derivs(seq.update(0.0)) == derivs(poly.update(-2.0))  # before the first start
    assert seq.duration_s is None
    assert Sequence([(1.0, liss), (3.0, poly)]).duration_s == 7.0
    with pytest.raises(ValueError):
        Sequence([(1.0, liss), (1.0, poly)])
    with pytest.raises(ValueError):
        Sequence([])


# --------------------------------------------------------------------------- hot path / config


def _all_trajectories():
    liss = Lissajous()
    poly = PolynomialC4([(0, 0, 0), (1, 2, -1), (3, 0, -2), (0, 0, -1)], [0.0, 2.0, 5.0, 7.0])
    tr = Transition(Hover((0.0, 0.0, 0.0)).update(0.0), liss.update(0.0), 0.0, 5.0)
    return [
        liss,
        Hover((0, 0, -1)),
        Circle((0, 0, -1), 1, 1),
        FigureEight((0, 0, -1), 2, 1, 0.5),
        poly,
        tr,
        Shifted(poly, (1, 1, 1)),
        Sequence([(0.0, tr), (5.0, liss)]),
    ]


def test_update_returns_plain_python_floats():
    # numpy scalars leaking into the tick would make every update much slower.
    for traj in _all_trajectories():
        for t in (-1.0, 0.5, 3.3, 6.0, 100.0):
            r = traj.update(t)
            vals = [x for v in derivs(r) for x in v] + [r.yaw_rad, r.yaw_rate_rad_s]
            assert all(type(x) is float for x in vals), (traj.name, t, [type(x) for x in vals])
        assert isinstance(traj.name, str)


@pytest.mark.parametrize(
    "cfg, cls",
    [
        ({"type": "lissajous", "wx_rad_s": 0.3, "center_ned_m": [0, 0, -1]}, Lissajous),
        ({"type": "hover", "pos_ned_m": [0, 0, -1.5], "yaw_rad": 0.1}, Hover),
        ({"type": "circle", "center_ned_m": [0, 0, -1], "radius_m": 1, "omega_rad_s": 1}, Circle),
        (
            {
                "type": "figure_eight",
                "center_ned_m": [0, 0, -1],
                "ax_m": 2,
                "ay_m": 1,
                "omega_rad_s": 0.5,
            },
            FigureEight,
        ),
        (
            {
                "type": "polynomial",
                "waypoints_ned_m": [[0, 0, 0], [1, 0, -1], [0, 1, -1]],
                "times_s": [0, 3, 6],
            },
            PolynomialC4,
        ),
    ],
)
def test_from_config_builds_each_type(cfg, cls):
    copy = dict(cfg)
    traj = from_config(cfg)
    assert cfg == copy  # not mutated
    assert type(traj) is cls
    direct = cls(**{k: v for k, v in cfg.items() if k != "type"})
    assert traj.update(1.3) == direct.update(1.3)


def test_from_config_rejects_unknown_type_and_arguments():
    with pytest.raises(ValueError, match="unknown trajectory type 'spiral'"):
        from_config({"type": "spiral"})
    with pytest.raises(ValueError, match="unknown trajectory type"):
        from_config({"radius_m": 1.0})
    with pytest.raises(ValueError, match="circle"):
        from_config({"type": "circle", "center_ned_m": [0, 0, 0], "radius": 1.0})
