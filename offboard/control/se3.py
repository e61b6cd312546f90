"""Geometric tracking control on SE(3): Lee, Leok and McClamroch, "Geometric tracking control
of a quadrotor UAV on SE(3)", CDC 2010 (``docs/baselines.md``), with nominal mass and inertia.

The paper's frames are ours: inertial ``e3`` points down (gravity ``+g e3``), the thrust acts
along ``-b3`` and ``R`` maps body to inertial, so with NED/FRD its equations hold unchanged::

    ex = p - pd,  ev = v - vd
    F  = kx ex + kv ev + m g e3 - m pd''           (= -A of the paper)
    f  = F . R e3,   b3d = F / |F|
    b2d = (b3d x b1d) / |b3d x b1d|,  Rd = [b2d x b3d, b2d, b3d],  b1d = (cos yd, sin yd, 0)
    eR = vee(Rd^T R - R^T Rd) / 2,  eW = W - R^T Rd Wd
    M  = -kR eR - kW eW + W x J W - J (hat(W) R^T Rd Wd - R^T Rd Wd')

``Wd = vee(Rd^T Rd')`` and ``Wd' = vee(Rd^T Rd'')`` come from differentiating ``F`` twice
(:func:`desired_frame`): ``F' = kx ev + kv ev' - m pd'''`` and ``F''`` with the snap, where
``ev' = a - pd''`` uses the acceleration the nominal model predicts, ``a = g e3 - (f/m) R e3``
(the disturbance is unknown to this law), as in the paper.

Gains are given per unit of the nominal mass and inertia: ``kx = m kx_n``, ``kv = m kv_n``,
and per axis ``kR = J_i kR_n``, ``kW = J_i kW_n``, so that the attitude error obeys
``eW' ~ -kR_n eR - kW_n eW`` on each axis whatever the vehicle.

Rate output: ``w_cmd = R^T Rd Wd - kR_rate eR`` (the desired angular velocity from the
flatness derivative above, plus a P term on the attitude error), sent as body rates to the
autopilot's rate loop; the torque terms are the autopilot's business then.

Heading: ``yaw.mode: track`` follows the reference's yaw and yaw rate; ``none`` and
``hold`` hold the heading of the first tick (this law needs a ``b1d``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.control.backstepping import ControllerParams, ControllerStatus, Estimates
from offboard.control.base import Command, clip_rates, nominal_estimates
from offboard.types import Mat3, RateCommand, Reference, TorqueCommand, Vec3, VehicleState

_INF = math.inf


@dataclass(frozen=True, slots=True)
class Se3Params:
    """Gains per unit nominal mass (kx 1/s^2, kv 1/s) and inertia (kR 1/s^2, kW 1/s), the
    rate output's attitude gain (1/s) and the nominal values the law flies with."""

    kx: float = 36.0
    kv: float = 12.0
    kR: float = 900.0
    kW: float = 60.0
    kR_rate: float = 15.0
    m_nominal_kg: float = 0.2
    j_nominal_kg_m2: Vec3 = (6.5e-4, 6.5e-4, 1.3e-3)


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _lin(*terms: tuple[float, Vec3]) -> Vec3:
    """``sum c_i v_i``."""
    x = y = z = 0.0
    for c, v in terms:
        x += c * v[0]
        y += c * v[1]
        z += c * v[2]
    return (x, y, z)


def unit_derivs(x: Vec3, x1: Vec3, x2: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """``u = x/|x|`` and its first two time derivatives from those of ``x`` (``e3`` and
    zeros for a vanishing ``x``: no direction to follow)."""
    n = math.sqrt(_dot(x, x))
    if n < 1e-12:
        return (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    d1 = _dot(x, x1)
    d2 = _dot(x1, x1) + _dot(x, x2)
    n3 = n * n * n
    u = _lin((1.0 / n, x))
    u1 = _lin((1.0 / n, x1), (-d1 / n3, x))
    u2 = _lin((1.0 / n, x2), (-2.0 * d1 / n3, x1), (-d2 / n3 + 3.0 * d1 * d1 / (n3 * n * n), x))
    return u, u1, u2


def _cols(m: Mat3) -> tuple[Vec3, Vec3, Vec3]:
    return (m[0], m[3], m[6]), (m[1], m[4], m[7]), (m[2], m[5], m[8])


def _vee_skew(a: tuple[Vec3, Vec3, Vec3], b: tuple[Vec3, Vec3, Vec3]) -> Vec3:
    """``vee`` of the skew part of ``A^T B`` for matrices given by their columns."""
    return ((_dot(a[2], b[1]) - _dot(a[1], b[2])) * 0.5,
            (_dot(a[0], b[2]) - _dot(a[2], b[0])) * 0.5,
            (_dot(a[1], b[0]) - _dot(a[0], b[1])) * 0.5)


def desired_frame(F: Vec3, F1: Vec3, F2: Vec3, yaw: float, yaw_rate: float
                  ) -> tuple[Mat3, Vec3, Vec3]:
    """``Rd`` (row-major), ``Wd`` and ``Wd'`` from the thrust direction ``F`` (down along
    ``b3d``) and its derivatives, with ``b1d`` from the heading (yaw acceleration 0)."""
    b3, b3_1, b3_2 = unit_derivs(F, F1, F2)
    cy, sy = math.cos(yaw), math.sin(yaw)
    b1d: Vec3 = (cy, sy, 0.0)
    b1d_1: Vec3 = (-sy * yaw_rate, cy * yaw_rate, 0.0)
    b1d_2: Vec3 = (-cy * yaw_rate * yaw_rate, -sy * yaw_rate * yaw_rate, 0.0)
    c = _cross(b3, b1d)
    c1 = _lin((1.0, _cross(b3_1, b1d)), (1.0, _cross(b3, b1d_1)))
    c2 = _lin((1.0, _cross(b3_2, b1d)), (2.0, _cross(b3_1, b1d_1)), (1.0, _cross(b3, b1d_2)))
    b2, b2_1, b2_2 = unit_derivs(c, c1, c2)
    b1 = _cross(b2, b3)
    b1_1 = _lin((1.0, _cross(b2_1, b3)), (1.0, _cross(b2, b3_1)))
    b1_2 = _lin((1.0, _cross(b2_2, b3)), (2.0, _cross(b2_1, b3_1)), (1.0, _cross(b2, b3_2)))
    cols = (b1, b2, b3)
    wd = _vee_skew(cols, (b1_1, b2_1, b3_1))
    wd_dot = _vee_skew(cols, (b1_2, b2_2, b3_2))  # hat(Wd)^2 is symmetric: no share here
    rd = (b1[0], b2[0], b3[0], b1[1], b2[1], b3[1], b1[2], b2[2], b3[2])
    return rd, wd, wd_dot


def attitude_errors(r: Mat3, rd: Mat3, w: Vec3, wd: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """``eR = vee(Rd^T R - R^T Rd)/2``, ``eW = W - R^T Rd Wd`` and ``R^T Rd Wd``."""
    rc, dc = _cols(r), _cols(rd)
    e_r = _vee_skew(dc, rc)
    wdi = _lin((wd[0], dc[0]), (wd[1], dc[1]), (wd[2], dc[2]))  # Rd Wd
    wdb = (_dot(rc[0], wdi), _dot(rc[1], wdi), _dot(rc[2], wdi))  # R^T Rd Wd
    return e_r, (w[0] - wdb[0], w[1] - wdb[1], w[2] - wdb[2]), wdb


def _to_body(r: Mat3, rd: Mat3, v: Vec3) -> Vec3:
    """``R^T Rd v``."""
    rc, dc = _cols(r), _cols(rd)
    vi = _lin((v[0], dc[0]), (v[1], dc[1]), (v[2], dc[2]))
    return (_dot(rc[0], vi), _dot(rc[1], vi), _dot(rc[2], vi))


@dataclass(slots=True)
class Se3Controller:
    """Lee et al.'s law (module docstring) behind :class:`~offboard.control.base.Controller`."""

    params: ControllerParams
    gains: Se3Params = field(default_factory=Se3Params)
    est: Estimates = field(init=False)
    yaw_hold_rad: float | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.est = nominal_estimates(self.gains.m_nominal_kg, self.gains.j_nominal_kg_m2)

    def reset(self) -> None:
        """Forget the held heading."""
        self.yaw_hold_rad = None

    def raise_mass(self, m_kg: float) -> None:
        """Ignored: the law flies the nominal mass (a vehicle too heavy for it stays on
        the ground, "never left the ground")."""

    def _heading(self, r: Mat3, ref: Reference) -> tuple[float, float]:
        if self.params.yaw_mode == "track":
            return ref.yaw_rad, ref.yaw_rate_rad_s
        if self.yaw_hold_rad is None:
            self.yaw_hold_rad = math.atan2(r[3], r[0])
        return self.yaw_hold_rad, 0.0

    def step(self, state: VehicleState, ref: Reference, dt_s: float, adapt: bool = True
             ) -> tuple[Command, ControllerStatus]:
        """One tick; nothing is integrated, so ``dt_s`` and ``adapt`` are unused."""
        p, k = self.params, self.gains
        m, j, g = k.m_nominal_kg, k.j_nominal_kg_m2, p.g_m_s2
        r = state.rot_body_to_ned
        w = state.omega_frd_rad_s
        ex = _lin((1.0, state.pos_ned_m), (-1.0, ref.pos_ned_m))
        ev = _lin((1.0, state.vel_ned_m_s), (-1.0, ref.vel_ned_m_s))
        kx, kv = m * k.kx, m * k.kv
        e3: Vec3 = (0.0, 0.0, 1.0)
        F = _lin((kx, ex), (kv, ev), (m * g, e3), (-m, ref.acc_ned_m_s2))
        re3: Vec3 = (r[2], r[5], r[8])
        thrust = _dot(F, re3)
        # derivatives with the nominal model's acceleration a = g e3 - (f/m) R e3
        rwe3 = (w[1] * r[0] - w[0] * r[1], w[1] * r[3] - w[0] * r[4],
                w[1] * r[6] - w[0] * r[7])  # d/dt R e3 = R (W x e3)
        acc = _lin((g, e3), (-thrust / m, re3))
        ev1 = _lin((1.0, acc), (-1.0, ref.acc_ned_m_s2))
        F1 = _lin((kx, ev), (kv, ev1), (-m, ref.jerk_ned_m_s3))
        thrust1 = _dot(F1, re3) + _dot(F, rwe3)
        acc1 = _lin((-thrust1 / m, re3), (-thrust / m, rwe3))
        ev2 = _lin((1.0, acc1), (-1.0, ref.jerk_ned_m_s3))
        F2 = _lin((kx, ev1), (kv, ev2), (-m, ref.snap_ned_m_s4))
        yaw, yaw_rate = self._heading(r, ref)
        rd, wd, wd_dot = desired_frame(F, F1, F2, yaw, yaw_rate)
        e_r, e_w, wdb = attitude_errors(r, rd, w, wd)
        cmd: Command
        if p.output == "torque":
            ad = _to_body(r, rd, wd_dot)
            wxw = _cross(w, wdb)
            jw: Vec3 = (j[0] * w[0], j[1] * w[1], j[2] * w[2])
            gyro = _cross(w, jw)
            kr, kw = k.kR, k.kW
            tau = tuple(j[i] * (-kr * e_r[i] - kw * e_w[i] - wxw[i] + ad[i]) + gyro[i]
                        for i in range(3))
            cmd = TorqueCommand(thrust, (tau[0], tau[1], tau[2]))
        else:
            kp = k.kR_rate
            wc: Vec3 = (wdb[0] - kp * e_r[0], wdb[1] - kp * e_r[1], wdb[2] - kp * e_r[2])
            clip = p.rate_clip_rad_s
            if clip is not None:
                wc = clip_rates(wc, (clip, clip, _INF))
            cmd = RateCommand(thrust, wc)
        zero: Vec3 = (0.0, 0.0, 0.0)
        status = ControllerStatus(
            z1=ex, z2=ev, z0=e_r, z3=(0.0, 0.0), z20=e_w, m_hat_kg=m, m_hat2_kg=m,
            b1_hat_m_s2=zero, b2_hat_m_s2=zero, j_hat_kg_m2=(j[0], j[1]), thrust_n=thrust,
            thrust_bound_paper_n=_INF, thrust_bound_rigorous_n=_INF, vdot_rhs=0.0)
        return cmd, status
