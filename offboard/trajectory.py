"""Smooth reference trajectories with analytic derivatives up to snap.

Every trajectory has ``name: str``, ``duration_s: float | None`` and
``update(t_s) -> Reference``. ``duration_s`` is the time on the trajectory's own
clock after which ``update`` returns a constant (rest) reference, or ``None``
if the trajectory never ends. Frames are NED (z down).

``update`` runs every control tick, so it uses ``math`` and plain floats only;
anything that can be is precomputed in ``__init__`` (scipy is imported lazily,
and only by ``PolynomialC4`` with interior waypoints, at construction).

One cohesive file of about 570 lines: every trajectory kind shares the Reference
contract, the C4 transition polynomials and the derivative scans the pre-flight
check uses; splitting them would scatter one small algebra over several modules.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Mapping
from collections.abc import Sequence as Seq
from fractions import Fraction
from itertools import pairwise
from typing import Any, Protocol

from offboard.types import ZERO3, Reference, Vec3

__all__ = [
    "Circle",
    "FigureEight",
    "Hover",
    "Lissajous",
    "PolynomialC4",
    "Sequence",
    "Shifted",
    "Trajectory",
    "Transition",
    "derivative_maxima",
    "from_config",
    "max_gravity_minus_acc",
]


class Trajectory(Protocol):
    """What the controller needs from a reference trajectory.

    ``name`` and ``duration_s`` are read-only here, so plain attributes, properties
    and frozen dataclass fields all satisfy the protocol.
    """

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float | None: ...

    def update(self, t_s: float) -> Reference:
        """Return the flat outputs at time ``t_s`` (own clock)."""
        ...


# --------------------------------------------------------------------------- helpers


def _finite(x: float, what: str) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, got {x!r}")
    return v


def _vec3(v: Seq[float], what: str) -> Vec3:
    if len(v) != 3:
        raise ValueError(f"{what} must have 3 components, got {len(v)}")
    return (_finite(v[0], what), _finite(v[1], what), _finite(v[2], what))


def _wrap_pi(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _build_hermite9_inverse() -> tuple[tuple[float, ...], ...]:
    """Exact inverse of M[k][j-5] = j!/(j-k)!, k = 0..4, j = 5..9 (p^(k)(1) of s^j)."""
    n = 5
    a = [
        [Fraction(math.perm(j, k)) for j in range(5, 10)]
        + [Fraction(int(i == k)) for i in range(n)]
        for k in range(n)
    ]
    for col in range(n):
        piv = next(r for r in range(col, n) if a[r][col] != 0)
        a[col], a[piv] = a[piv], a[col]
        p = a[col][col]
        a[col] = [x / p for x in a[col]]
        for r in range(n):
            if r != col and a[r][col] != 0:
                f = a[r][col]
                a[r] = [x - f * y for x, y in zip(a[r], a[col], strict=True)]
    return tuple(tuple(float(x) for x in row[n:]) for row in a)


_HERMITE9_INV = _build_hermite9_inverse()


Tables = tuple[tuple[float, ...], ...]


def _hermite9(d0: Seq[float], d1: Seq[float], h: float) -> tuple[Tables, Tables]:
    """Degree-9 polynomial on [0, h] with derivatives 0..4 equal to d0 at 0 and d1 at h.

    Returns two sets of five coefficient tuples (highest power first): ``lo`` in
    the normalised time s = t/h and ``hi`` in s - 1, the same polynomial expanded
    about each end, so each end state is reproduced exactly (evaluate ``lo`` for
    s < 1/2, ``hi`` otherwise). Entry k gives the k-th time derivative (already
    scaled by 1/h^k) by Horner's rule.
    """
    y0 = [d0[k] * h**k for k in range(5)]
    y1 = [d1[k] * h**k for k in range(5)]
    c = [y0[k] / math.factorial(k) for k in range(5)]
    b = [y1[k] - sum(math.perm(j, k) * c[j] for j in range(k, 5)) for k in range(5)]
    c += [sum(row[i] * b[i] for i in range(5)) for row in _HERMITE9_INV]
    # Taylor coefficients about s = 1: exact end values for orders 0..4, shifted c above.
    e = [y1[m] / math.factorial(m) for m in range(5)]
    e += [sum(math.comb(j, m) * c[j] for j in range(m, 10)) for m in range(5, 10)]

    def tables(coef: list[float], ends: Seq[float]) -> Tables:
        out = []
        for k in range(5):
            scale = h**-k
            dk = [coef[i + k] * math.perm(i + k, k) * scale for i in range(10 - k)]
            dk[0] = ends[k]  # exact value at the expansion point
            out.append(tuple(float(x) for x in reversed(dk)))
        return tuple(out)

    return tables(c, d0), tables(e, d1)


def _horner(cs: tuple[float, ...], s: float) -> float:
    r = 0.0
    for c in cs:
        r = r * s + c
    return r


def _eval3(
    lo: tuple[Tables, Tables, Tables], hi: tuple[Tables, Tables, Tables], s: float
) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec3]:
    """Derivatives 0..4 of three axes' Hermite polynomials at normalised time s in [0, 1]."""
    if s < 0.5:
        tx, ty, tz = lo
    else:
        tx, ty, tz = hi
        s -= 1.0
    out = []
    for k in range(5):
        out.append((_horner(tx[k], s), _horner(ty[k], s), _horner(tz[k], s)))
    return out[0], out[1], out[2], out[3], out[4]


def _sin_derivs(amp: float, w: float) -> tuple[float, float, float, float, float]:
    """Factors f_k with d^k/dt^k amp sin(wt+p) = f_k * (sin, cos, sin, cos, sin)_k."""
    return (amp, amp * w, -amp * w * w, -amp * w**3, amp * w**4)


# --------------------------------------------------------------------------- trajectories


class Lissajous:
    """The paper's tilted Lissajous curve.

    p(t) = center + R_x(tilt) [ax sin(wx t + phase_x), ay sin(wy t + phase_y), az],
    R_x(a) = [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]; yaw fixed at 0.
    """

    def __init__(
        self,
        ax_m: float = 2.0,
        ay_m: float = 2.0,
        az_m: float = -1.5,
        wx_rad_s: float = 0.3,
        wy_rad_s: float = 0.2,
        phase_x_rad: float = math.pi / 2,
        phase_y_rad: float = 0.0,
        tilt_rad: float = math.pi / 20,
        center_ned_m: Seq[float] = ZERO3,
    ) -> None:
        self.name = "lissajous"
        self.duration_s: float | None = None
        self.ax_m = _finite(ax_m, "ax_m")
        self.ay_m = _finite(ay_m, "ay_m")
        self.az_m = _finite(az_m, "az_m")
        self.wx_rad_s = _finite(wx_rad_s, "wx_rad_s")
        self.wy_rad_s = _finite(wy_rad_s, "wy_rad_s")
        self.phase_x_rad = _finite(phase_x_rad, "phase_x_rad")
        self.phase_y_rad = _finite(phase_y_rad, "phase_y_rad")
        self.tilt_rad = _finite(tilt_rad, "tilt_rad")
        self.center_ned_m = _vec3(center_ned_m, "center_ned_m")
        ca, sa = math.cos(self.tilt_rad), math.sin(self.tilt_rad)
        self._ca, self._sa = ca, sa
        self._fx = _sin_derivs(self.ax_m, self.wx_rad_s)
        self._fy = _sin_derivs(self.ay_m, self.wy_rad_s)
        cx, cy, cz = self.center_ned_m
        # Constant part: center + R_x(tilt) [0, 0, az].
        self._p0 = (cx, cy - sa * self.az_m, cz + ca * self.az_m)

    def update(self, t_s: float) -> Reference:
        """Reference at time ``t_s``."""
        thx = self.wx_rad_s * t_s + self.phase_x_rad
        thy = self.wy_rad_s * t_s + self.phase_y_rad
        sx, cx = math.sin(thx), math.cos(thx)
        sy, cy = math.sin(thy), math.cos(thy)
        fx, fy = self._fx, self._fy
        ca, sa = self._ca, self._sa
        x0, y0, z0 = self._p0
        # Local-frame derivatives (x, y components; local z is constant).
        lx = (fx[0] * sx, fx[1] * cx, fx[2] * sx, fx[3] * cx, fx[4] * sx)
        ly = (fy[0] * sy, fy[1] * cy, fy[2] * sy, fy[3] * cy, fy[4] * sy)
        return Reference(
            t_s,
            (x0 + lx[0], y0 + ca * ly[0], z0 + sa * ly[0]),
            (lx[1], ca * ly[1], sa * ly[1]),
            (lx[2], ca * ly[2], sa * ly[2]),
            (lx[3], ca * ly[3], sa * ly[3]),
            (lx[4], ca * ly[4], sa * ly[4]),
        )


class Hover:
    """A fixed point with a fixed yaw; all derivatives zero."""

    def __init__(self, pos_ned_m: Seq[float], yaw_rad: float = 0.0) -> None:
        self.name = "hover"
        self.duration_s: float | None = None
        self.pos_ned_m = _vec3(pos_ned_m, "pos_ned_m")
        self.yaw_rad = _finite(yaw_rad, "yaw_rad")

    def update(self, t_s: float) -> Reference:
        """Reference at time ``t_s`` (the same point at every time)."""
        return Reference(t_s, self.pos_ned_m, yaw_rad=self.yaw_rad)


class Circle:
    """Horizontal circle at the center's altitude, yaw fixed at 0.

    p(t) = center + radius (cos(w t + phase), sin(w t + phase), 0); positive
    ``omega_rad_s`` is clockwise seen from above (north towards east).
    """

    def __init__(
        self,
        center_ned_m: Seq[float],
        radius_m: float,
        omega_rad_s: float,
        phase_rad: float = 0.0,
    ) -> None:
        self.name = "circle"
        self.duration_s: float | None = None
        self.center_ned_m = _vec3(center_ned_m, "center_ned_m")
        self.radius_m = _finite(radius_m, "radius_m")
        if self.radius_m < 0.0:
            raise ValueError(f"radius_m must be >= 0, got {radius_m!r}")
        self.omega_rad_s = _finite(omega_rad_s, "omega_rad_s")
        self.phase_rad = _finite(phase_rad, "phase_rad")
        self._f = _sin_derivs(self.radius_m, self.omega_rad_s)

    def update(self, t_s: float) -> Reference:
        """Reference at time ``t_s``."""
        th = self.omega_rad_s * t_s + self.phase_rad
        s, c = math.sin(th), math.cos(th)
        f = self._f
        cx, cy, cz = self.center_ned_m
        # d^k/dt^k of r cos(th) is f_k times (cos, -sin, cos, -sin, cos)_k.
        return Reference(
            t_s,
            (cx + f[0] * c, cy + f[0] * s, cz),
            (-f[1] * s, f[1] * c, 0.0),
            (f[2] * c, f[2] * s, 0.0),
            (-f[3] * s, f[3] * c, 0.0),
            (f[4] * c, f[4] * s, 0.0),
        )


class FigureEight:
    """Horizontal figure-eight at the center's altitude, yaw fixed at 0.

    p(t) = center + (ax sin(w t), ay sin(2 w t), 0): ``ax_m`` and ``ay_m`` are the
    half-extents along north and east; one loop takes 2 pi / w.
    """

    def __init__(
        self,
        center_ned_m: Seq[float],
        ax_m: float,
        ay_m: float,
        omega_rad_s: float,
    ) -> None:
        self.name = "figure_eight"
        self.duration_s: float | None = None
        self.center_ned_m = _vec3(center_ned_m, "center_ned_m")
        self.ax_m = _finite(ax_m, "ax_m")
        self.ay_m = _finite(ay_m, "ay_m")
        self.omega_rad_s = _finite(omega_rad_s, "omega_rad_s")
        self._fx = _sin_derivs(self.ax_m, self.omega_rad_s)
        self._fy = _sin_derivs(self.ay_m, 2.0 * self.omega_rad_s)

    def update(self, t_s: float) -> Reference:
        """Reference at time ``t_s``."""
        th = self.omega_rad_s * t_s
        sx, cx = math.sin(th), math.cos(th)
        sy, cy = math.sin(2.0 * th), math.cos(2.0 * th)
        fx, fy = self._fx, self._fy
        c0, c1, c2 = self.center_ned_m
        return Reference(
            t_s,
            (c0 + fx[0] * sx, c1 + fy[0] * sy, c2),
            (fx[1] * cx, fy[1] * cy, 0.0),
            (fx[2] * sx, fy[2] * sy, 0.0),
            (fx[3] * cx, fy[3] * cy, 0.0),
            (fx[4] * sx, fy[4] * sy, 0.0),
        )


class PolynomialC4:
    """Piecewise degree-9 polynomial through waypoints, C4 everywhere, at rest at both ends.

    Per axis this is the degree-9 interpolating spline with derivatives 1..4 zero
    at the first and last waypoint (it minimises the integral of the squared 5th
    derivative among all such interpolants). The spline supplies derivatives 1..4
    at interior knots; each segment is then the degree-9 Hermite polynomial of
    the knot values, so position and derivatives 1..4 are continuous at every
    knot by construction. Before ``times_s[0]`` it holds the first waypoint, after
    ``times_s[-1]`` the last one (derivatives zero). Yaw is 0.
    ``duration_s`` is ``times_s[-1]``.
    """

    def __init__(self, waypoints_ned_m: Seq[Seq[float]], times_s: Seq[float]) -> None:
        self.name = "polynomial"
        wps = [_vec3(w, f"waypoints_ned_m[{i}]") for i, w in enumerate(waypoints_ned_m)]
        ts = [_finite(t, f"times_s[{i}]") for i, t in enumerate(times_s)]
        if len(wps) < 2:
            raise ValueError(f"need at least 2 waypoints, got {len(wps)}")
        if len(ts) != len(wps):
            raise ValueError(f"got {len(wps)} waypoints but {len(ts)} times")
        if any(b <= a for a, b in pairwise(ts)):
            raise ValueError(f"times_s must be strictly increasing, got {ts}")
        self.waypoints_ned_m: tuple[Vec3, ...] = tuple(wps)
        self.times_s: tuple[float, ...] = tuple(ts)
        self.duration_s: float | None = ts[-1]

        n = len(ts)
        # knot_derivs[i][axis] = (p, v, a, j, s) at knot i.
        zeros4 = (0.0, 0.0, 0.0, 0.0)
        knot_derivs: list[list[tuple[float, ...]]] = [
            [(wps[i][ax], *zeros4) for ax in range(3)] for i in range(n)
        ]
        if n > 2:
            import numpy as np
            from scipy.interpolate import make_interp_spline  # type: ignore[import-untyped, unused-ignore]

            bc = [(k, np.zeros(3)) for k in (1, 2, 3, 4)]
            spl = make_interp_spline(np.array(ts), np.array(wps), k=9, bc_type=(bc, bc))
            d = [spl(np.array(ts[1:-1]), nu=k) for k in (1, 2, 3, 4)]
            for i in range(1, n - 1):
                for ax in range(3):
                    knot_derivs[i][ax] = (wps[i][ax], *(float(d[k][i - 1, ax]) for k in range(4)))

        # (t_start, 1/h, lo, hi) per segment, lo/hi as _eval3 takes them.
        self._segments: list[tuple[float, float, tuple[Tables, Tables, Tables],
                                   tuple[Tables, Tables, Tables]]] = []
        for i in range(n - 1):
            h = ts[i + 1] - ts[i]
            tabs = [_hermite9(knot_derivs[i][ax], knot_derivs[i + 1][ax], h) for ax in range(3)]
            lo = (tabs[0][0], tabs[1][0], tabs[2][0])
            hi = (tabs[0][1], tabs[1][1], tabs[2][1])
            self._segments.append((ts[i], 1.0 / h, lo, hi))
        self._starts = ts[:-1]

    def update(self, t_s: float) -> Reference:
        """Reference at time ``t_s``."""
        if t_s <= self.times_s[0]:
            return Reference(t_s, self.waypoints_ned_m[0])
        if t_s >= self.times_s[-1]:
            return Reference(t_s, self.waypoints_ned_m[-1])
        t_a, inv_h, lo, hi = self._segments[bisect_right(self._starts, t_s) - 1]
        p, v, a, j, s = _eval3(lo, hi, (t_s - t_a) * inv_h)
        return Reference(t_s, p, v, a, j, s)


class Transition:
    """Degree-9 polynomial blend from ``start`` (at ``t0_s``) to ``end`` (at ``t0_s + duration_s``).

    Position and derivatives 1..4 match both states exactly (per axis). Yaw is a
    degree-9 polynomial matching yaw and yaw rate at both ends (higher yaw
    derivatives zero) along the shortest arc, so the final yaw equals
    ``end.yaw_rad`` modulo 2 pi. Time is clamped to [t0, t0 + duration]: before
    t0 the start state is returned, after it the end state. The attribute
    ``duration_s`` is the end time ``t0_s + duration_s`` on the own clock; the
    blend length is ``length_s``.
    """

    def __init__(self, start: Reference, end: Reference, t0_s: float, duration_s: float) -> None:
        self.name = "transition"
        self.start = start
        self.end = end
        self.t0_s = _finite(t0_s, "t0_s")
        self.length_s = _finite(duration_s, "duration_s")
        if self.length_s <= 0.0:
            raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
        self.t1_s = self.t0_s + self.length_s
        self.duration_s: float | None = self.t1_s

        def derivs(r: Reference, ax: int) -> tuple[float, ...]:
            return (
                r.pos_ned_m[ax],
                r.vel_ned_m_s[ax],
                r.acc_ned_m_s2[ax],
                r.jerk_ned_m_s3[ax],
                r.snap_ned_m_s4[ax],
            )

        h = self.length_s
        tabs = [_hermite9(derivs(start, ax), derivs(end, ax), h) for ax in range(3)]
        self._lo = (tabs[0][0], tabs[1][0], tabs[2][0])
        self._hi = (tabs[0][1], tabs[1][1], tabs[2][1])
        yaw1 = start.yaw_rad + _wrap_pi(end.yaw_rad - start.yaw_rad)
        self._yaw_lo, self._yaw_hi = _hermite9(
            (start.yaw_rad, start.yaw_rate_rad_s, 0.0, 0.0, 0.0),
            (yaw1, end.yaw_rate_rad_s, 0.0, 0.0, 0.0),
            h,
        )
        self._inv_h = 1.0 / h

    def update(self, t_s: float) -> Reference:
        """Reference at time ``t_s`` (clamped to the blend interval)."""
        if t_s <= self.t0_s:
            s = 0.0
        elif t_s >= self.t1_s:
            s = 1.0
        else:
            s = (t_s - self.t0_s) * self._inv_h
        p, v, a, j, sn = _eval3(self._lo, self._hi, s)
        yaw_tabs, sy = (self._yaw_lo, s) if s < 0.5 else (self._yaw_hi, s - 1.0)
        return Reference(t_s, p, v, a, j, sn, _horner(yaw_tabs[0], sy), _horner(yaw_tabs[1], sy))


class Shifted:
    """``inner`` with its position shifted by a constant offset (derivatives unchanged)."""

    def __init__(self, inner: Trajectory, offset_ned_m: Seq[float]) -> None:
        self.inner = inner
        self.offset_ned_m = _vec3(offset_ned_m, "offset_ned_m")
        self.name = f"shifted({inner.name})"
        self.duration_s: float | None = inner.duration_s

    def update(self, t_s: float) -> Reference:
        """Inner reference at ``t_s`` with the offset added to the position."""
        r = self.inner.update(t_s)
        p, o = r.pos_ned_m, self.offset_ned_m
        return Reference(
            r.t_s,
            (p[0] + o[0], p[1] + o[1], p[2] + o[2]),
            r.vel_ned_m_s,
            r.acc_ned_m_s2,
            r.jerk_ned_m_s3,
            r.snap_ned_m_s4,
            r.yaw_rad,
            r.yaw_rate_rad_s,
        )


class Sequence:
    """Trajectories played one after another.

    ``segments`` is a list of ``(t_start_s, trajectory)`` with strictly increasing
    start times. At time t the last segment with ``t_start_s <= t`` is active
    (the first one before its start) and is called with ``t - t_start_s``: each
    segment runs on its own clock that starts at 0. The returned reference has
    ``t_s = t``. Continuity across a switch is the caller's job (e.g. with
    ``Transition``). ``duration_s`` is the last start plus the last segment's
    duration, or ``None`` if that is unbounded.
    """

    def __init__(self, segments: Seq[tuple[float, Trajectory]]) -> None:
        if len(segments) == 0:
            raise ValueError("Sequence needs at least one segment")
        starts = [_finite(t, "segment start time") for t, _ in segments]
        if any(b <= a for a, b in pairwise(starts)):
            raise ValueError(f"segment start times must be strictly increasing, got {starts}")
        self._starts = starts
        self._trajs = [tr for _, tr in segments]
        self.segments = list(zip(starts, self._trajs, strict=True))
        self.name = "sequence(" + ", ".join(tr.name for tr in self._trajs) + ")"
        last = self._trajs[-1].duration_s
        self.duration_s: float | None = None if last is None else starts[-1] + last

    def update(self, t_s: float) -> Reference:
        """Reference of the active segment, on the absolute clock ``t_s``."""
        i = max(bisect_right(self._starts, t_s) - 1, 0)
        r = self._trajs[i].update(t_s - self._starts[i])
        return Reference(
            t_s,
            r.pos_ned_m,
            r.vel_ned_m_s,
            r.acc_ned_m_s2,
            r.jerk_ned_m_s3,
            r.snap_ned_m_s4,
            r.yaw_rad,
            r.yaw_rate_rad_s,
        )


# --------------------------------------------------------------------------- analysis


def _sample_times(t0_s: float, t1_s: float, n: int) -> list[float]:
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    if not (math.isfinite(t0_s) and math.isfinite(t1_s)) or t1_s < t0_s:
        raise ValueError(f"need finite t0_s <= t1_s, got {t0_s}, {t1_s}")
    dt = (t1_s - t0_s) / (n - 1)
    return [t0_s + i * dt for i in range(n)]


def derivative_maxima(
    traj: Trajectory, t0_s: float, t1_s: float, n: int = 2000
) -> dict[str, float]:
    """Sampled maxima over n evenly spaced times in [t0_s, t1_s] of the Euclidean norms
    of velocity, acceleration, jerk and snap."""
    mv = ma = mj = ms = 0.0
    for t in _sample_times(t0_s, t1_s, n):
        r = traj.update(t)
        mv = max(mv, math.hypot(*r.vel_ned_m_s))
        ma = max(ma, math.hypot(*r.acc_ned_m_s2))
        mj = max(mj, math.hypot(*r.jerk_ned_m_s3))
        ms = max(ms, math.hypot(*r.snap_ned_m_s4))
    return {"max_vel_m_s": mv, "max_acc_m_s2": ma, "max_jerk_m_s3": mj, "max_snap_m_s4": ms}


def max_gravity_minus_acc(
    traj: Trajectory, t0_s: float, t1_s: float, g: float, n: int = 2000
) -> dict[str, float]:
    """Sampled maxima of ||g u3 - acc(t)|| (u3 = (0, 0, 1), NED down) over [t0_s, t1_s].

    Returns ``inf_norm`` (max-abs component) and ``two_norm`` (Euclidean).
    """
    inf_n = two_n = 0.0
    for t in _sample_times(t0_s, t1_s, n):
        a = traj.update(t).acc_ned_m_s2
        ex, ey, ez = -a[0], -a[1], g - a[2]
        inf_n = max(inf_n, abs(ex), abs(ey), abs(ez))
        two_n = max(two_n, math.hypot(ex, ey, ez))
    return {"inf_norm": inf_n, "two_norm": two_n}


# --------------------------------------------------------------------------- config

_TYPES: dict[str, Callable[..., Trajectory]] = {
    "lissajous": Lissajous,
    "hover": Hover,
    "circle": Circle,
    "figure_eight": FigureEight,
    "polynomial": PolynomialC4,
}


def from_config(d: Mapping[str, Any]) -> Trajectory:
    """Build a trajectory from ``{"type": ..., <constructor arguments>...}``.

    ``type`` is one of lissajous, hover, circle, figure_eight, polynomial; the
    other keys are the constructor's parameter names (lists for vectors).
    """
    kind = d.get("type")
    cls = _TYPES.get(kind)  # type: ignore[arg-type]
    if cls is None:
        raise ValueError(
            f"unknown trajectory type {kind!r}; expected one of {', '.join(sorted(_TYPES))}"
        )
    kwargs = {k: v for k, v in d.items() if k != "type"}
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ValueError(f"bad arguments for trajectory type {kind!r}: {e}") from e
