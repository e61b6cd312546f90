"""A PX4-style cascade (``docs/baselines.md``): the multicopter position controller
(``mc_pos_control``: ``PositionControl.cpp`` and ``ControlMath.cpp``), the quaternion attitude
controller (``mc_att_control``: ``AttitudeControl.cpp``) and, for torque output, the rate
controller (``RateControl.cpp``), written out in our frames (NED / FRD, as PX4's).

* position: ``v_sp = K_p (p_sp - p) + v_ff`` (xy constrained with priority on the P part,
  z clamped to the climb / sink limits);
* velocity: ``a_sp = a_ff + K_vp e_v + i_v - K_vd v'`` (``v'`` the filtered derivative of the
  measured velocity), ``i_v += K_vi e_v dt`` with PX4's anti-windup (vertical: stop at the
  thrust limits; horizontal: tracking anti-windup of gain ``2 / K_vp``; ``|i_vz| <= g``);
* acceleration to thrust (normalised, hover thrust ``h`` gives ``g``):
  ``body_z = (-a_x, -a_y, g)/|.|`` tilt-limited, ``T = (a_z h/g - h) / body_z . e3`` (capped
  at ``-thr_min``), thrust vector ``body_z T``, then the vertical-priority saturation with a
  horizontal margin; attitude from ``body_z = -thrust/|thrust|`` and the heading;
* attitude: PX4's quaternion error with the reduced (tilt-first) attitude and the yaw
  weight; ``w_sp = 2 K_att imag(q^-1 q_d)`` plus the yaw-rate feed-forward, limited;
* rates (torque output only): ``tau = J (K_rp e_w + i_w - K_rd w') + w x J w``.

Thrust is ``|thrust| T_max`` with ``T_max = vehicle.thrust_max_n`` (then ``h = m g / T_max``)
or, without it, ``m g / MPC_THR_HOVER``; ``m`` and ``J`` are the mission's nominal values.
The velocity integrator absorbs a mass error slowly: the mass it implies,
``m (g - i_vz) / g``, is the status' ``m_hat_kg``.

Heading: ``yaw.mode: track`` follows the reference's yaw (and its rate as feed-forward);
``none`` and ``hold`` hold the heading of the first tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.control.backstepping import ControllerParams, ControllerStatus, Estimates
from offboard.control.base import Command, clip_rates, nominal_estimates
from offboard.geometry import rot_to_quat
from offboard.types import Mat3, RateCommand, Reference, TorqueCommand, Vec3, VehicleState

Quat = tuple[float, float, float, float]
_EPS = 1.1920929e-07  # FLT_EPSILON, as PX4 tests against it


@dataclass(frozen=True, slots=True)
class CascadeParams:
    """PX4's defaults (``docs/baselines.md`` names each parameter and its source)."""

    xy_p: float = 0.95  # MPC_XY_P, 1/s
    z_p: float = 1.0  # MPC_Z_P, 1/s
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC, 1/s
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC, 1/s^2
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    vel_d_lp_hz: float = 5.0  # MPC_VELD_LP: low-pass of the velocity derivative
    xy_vel_max_m_s: float = 12.0  # MPC_XY_VEL_MAX
    z_vel_max_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    z_vel_max_dn_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    tilt_max_rad: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    thr_hover: float = 0.5  # MPC_THR_HOVER (only without vehicle.thrust_max_n)
    thr_min: float = 0.12  # MPC_THR_MIN
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    att_p: Vec3 = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P, 1/s
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_max_rad_s: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    # rate PID in angular-acceleration units (PX4's MC_*RATE_* are normalised torques; these
    # are PX4's defaults times torque_max / J of the demo vehicle, docs/baselines.md)
    rate_p: Vec3 = (23.1, 23.1, 7.7)
    rate_i: Vec3 = (30.8, 30.8, 3.85)
    rate_d: Vec3 = (0.46, 0.46, 0.0)
    rate_int_lim: Vec3 = (46.2, 46.2, 11.5)
    m_nominal_kg: float = 0.2
    j_nominal_kg_m2: Vec3 = (6.5e-4, 6.5e-4, 1.3e-3)
    thrust_max_n: float | None = None  # vehicle.thrust_max_n

    def thrust_scale_n(self, g: float) -> tuple[float, float]:
        """``(T_max, hover)``: the thrust of normalised 1.0 (N) and the hover share."""
        if self.thrust_max_n is not None:
            return self.thrust_max_n, self.m_nominal_kg * g / self.thrust_max_n
        return self.m_nominal_kg * g / self.thr_hover, self.thr_hover


# ---- the pieces (pure functions, PX4's names) ---------------------------------------
def constrain_xy(v0: tuple[float, float], v1: tuple[float, float], vmax: float
                 ) -> tuple[float, float]:
    """ControlMath::constrainXY: ``v0 + v1`` limited to ``vmax``, ``v0`` having priority."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(*v0)
    if n0 >= vmax:
        return v0[0] / n0 * vmax, v0[1] / n0 * vmax
    if math.hypot(v1[0] - v0[0], v1[1] - v0[1]) < 0.001:
        return v0[0] / n0 * vmax, v0[1] / n0 * vmax
    n1 = math.hypot(*v1)
    if n0 < 0.001:
        return v1[0] / n1 * vmax, v1[1] / n1 * vmax
    u = (v1[0] / n1, v1[1] / n1)
    mm = u[0] * v0[0] + u[1] * v0[1]
    c = v0[0] * v0[0] + v0[1] * v0[1] - vmax * vmax
    s = -mm + math.sqrt(mm * mm - c)
    return v0[0] + u[0] * s, v0[1] + u[1] * s


def limit_tilt(body_z: Vec3, max_angle: float) -> Vec3:
    """ControlMath::limitTilt against NED ``e3``: the angle to ``e3`` at most ``max_angle``."""
    d = body_z[2]
    angle = min(math.acos(max(-1.0, min(1.0, d))), max_angle)
    rx, ry = body_z[0], body_z[1]
    n = math.hypot(rx, ry)
    if n * n < _EPS:
        rx, n = 1.0, 1.0
    s = math.sin(angle)
    return (s * rx / n, s * ry / n, math.cos(angle))


def acceleration_control(acc_sp: Vec3, hover: float, g: float, tilt_max: float,
                         thr_min: float) -> Vec3:
    """PositionControl::_accelerationControl: the normalised thrust vector (NED)."""
    x, y = -acc_sp[0], -acc_sp[1]
    n = math.sqrt(x * x + y * y + g * g)
    body_z = limit_tilt((x / n, y / n, g / n), tilt_max)
    collective = (acc_sp[2] * (hover / g) - hover) / body_z[2]
    collective = min(collective, -thr_min)
    return (body_z[0] * collective, body_z[1] * collective, body_z[2] * collective)


def saturate_thrust(thr: Vec3, thr_max: float, xy_margin: float) -> Vec3:
    """PositionControl::_velocityControl's vertical-priority saturation with a margin."""
    nxy = math.hypot(thr[0], thr[1])
    tmax2 = thr_max * thr_max
    alloc = min(nxy, xy_margin)
    tz = max(thr[2], -math.sqrt(max(tmax2 - alloc * alloc, 0.0)))
    rem = tmax2 - tz * tz
    xy_max = math.sqrt(rem) if rem > 0.0 else 0.0
    if nxy > xy_max:
        return (thr[0] / nxy * xy_max, thr[1] / nxy * xy_max, tz)
    return (thr[0], thr[1], tz)


def bodyz_to_attitude(body_z: Vec3, yaw: float) -> Mat3:
    """ControlMath::bodyzToAttitude: ``R_sp`` (row-major) from body z (NED) and a heading."""
    bx, by, bz = body_z
    n = math.sqrt(bx * bx + by * by + bz * bz)
    if n * n < _EPS:
        bx, by, bz, n = 0.0, 0.0, 1.0, 1.0
    bx, by, bz = bx / n, by / n, bz / n
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    xx = yc[1] * bz - yc[2] * by
    xy = yc[2] * bx - yc[0] * bz
    xz = yc[0] * by - yc[1] * bx
    if bz < 0.0:
        xx, xy, xz = -xx, -xy, -xz
    if abs(bz) < 1e-6:
        xx, xy, xz = 0.0, 0.0, 1.0
    nx = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / nx, xy / nx, xz / nx
    yx, yy, yz = by * xz - bz * xy, bz * xx - bx * xz, bx * xy - by * xx
    return (xx, yx, bx, xy, yy, by, xz, yz, bz)


def _qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qinv(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def _canonical(q: Quat) -> Quat:
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quat_between(src: Vec3, dst: Vec3) -> Quat:
    """matrix::Quaternion(src, dst): the shortest rotation taking ``src`` to ``dst``."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    d = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and d < 0.0:
        a = (abs(src[0]), abs(src[1]), abs(src[2]))
        if a[0] < a[1]:
            ax: Vec3 = (1.0, 0.0, 0.0) if a[0] < a[2] else (0.0, 0.0, 1.0)
        else:
            ax = (0.0, 1.0, 0.0) if a[1] < a[2] else (0.0, 0.0, 1.0)
        cx = src[1] * ax[2] - src[2] * ax[1]
        cy = src[2] * ax[0] - src[0] * ax[2]
        cz = src[0] * ax[1] - src[1] * ax[0]
        w = 0.0
    else:
        w = d + math.sqrt((src[0] ** 2 + src[1] ** 2 + src[2] ** 2)
                          * (dst[0] ** 2 + dst[1] ** 2 + dst[2] ** 2))
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def _dcm_z(q: Quat) -> Vec3:
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


def attitude_control(q: Quat, qd: Quat, gain: Vec3, yaw_weight: float, yawspeed: float,
                     rate_max: Vec3) -> Vec3:
    """AttitudeControl::update: body-rate setpoint from the attitude ``q`` and setpoint
    ``qd`` (``gain[2]`` is MC_YAW_P: divided by the yaw weight here, as PX4 does)."""
    yaw_w = max(0.0, min(1.0, yaw_weight))
    kp = (gain[0], gain[1], gain[2] / yaw_w if yaw_w > 1e-4 else gain[2])
    e_z, e_zd = _dcm_z(q), _dcm_z(qd)
    qd_red = quat_between(e_z, e_zd)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = _qmul(qd_red, q)
    q_mix = _canonical(_qmul(_qinv(qd_red), qd))
    mw, mz = max(-1.0, min(1.0, q_mix[0])), max(-1.0, min(1.0, q_mix[3]))
    qd = _qmul(qd_red, (math.cos(yaw_w * math.acos(mw)), 0.0, 0.0,
                        math.sin(yaw_w * math.asin(mz))))
    qe = _canonical(_qmul(_qinv(q), qd))
    zb = _dcm_z(_qinv(q))  # NED z in the body frame
    rates = tuple(2.0 * qe[1 + i] * kp[i] + zb[i] * yawspeed for i in range(3))
    return clip_rates((rates[0], rates[1], rates[2]), rate_max)


# ---- the controller -----------------------------------------------------------------
@dataclass(slots=True)
class CascadeController:
    """The cascade (module docstring) behind :class:`~offboard.control.base.Controller`.

    State: the velocity integrator, the filtered velocity derivative, the rate integrator
    (torque output) and the held heading; ``adapt`` False freezes both integrators."""

    params: ControllerParams
    gains: CascadeParams = field(default_factory=CascadeParams)
    vel_int: list[float] = field(init=False)
    rate_int: list[float] = field(init=False)
    vel_dot: list[float] = field(init=False)
    yaw_hold_rad: float | None = field(init=False, default=None)
    _prev_vel: Vec3 | None = field(init=False, default=None)
    _prev_rate: Vec3 | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Integrators and filters back to zero, the heading forgotten."""
        self.vel_int = [0.0, 0.0, 0.0]
        self.rate_int = [0.0, 0.0, 0.0]
        self.vel_dot = [0.0, 0.0, 0.0]
        self.yaw_hold_rad = None
        self._prev_vel = None
        self._prev_rate = None

    @property
    def m_hat_kg(self) -> float:
        """The mass the vertical integrator implies: ``m (g - i_vz) / g`` (at least 1 % of
        ``m``: ``|i_vz| <= g``)."""
        g, m = self.params.g_m_s2, self.gains.m_nominal_kg
        return max(m * (g - self.vel_int[2]) / g, 0.01 * m)

    def raise_mass(self, m_kg: float) -> None:
        """The vertical integrator moved so that it implies at least ``m_kg``, inside the
        mission's mass bounds (the take-off's thrust ramp, ``docs/takeoff.md``):
        ``i_vz = g (1 - m_kg / m)``."""
        if math.isfinite(m_kg):
            g, m = self.params.g_m_s2, self.gains.m_nominal_kg
            m_kg = min(max(m_kg, self.params.m_min_kg), self.params.m_max_kg)
            self.vel_int[2] = min(self.vel_int[2], g * (1.0 - m_kg / m))

    @property
    def est(self) -> Estimates:
        """Implied mass and the horizontal disturbance the integrator cancels."""
        i = self.vel_int
        return nominal_estimates(self.m_hat_kg, self.gains.j_nominal_kg_m2,
                                 (-i[0], -i[1], 0.0))

    def _heading(self, r: Mat3, ref: Reference) -> tuple[float, float]:
        if self.params.yaw_mode == "track":
            return ref.yaw_rad, ref.yaw_rate_rad_s
        if self.yaw_hold_rad is None:
            self.yaw_hold_rad = math.atan2(r[3], r[0])
        return self.yaw_hold_rad, 0.0

    def _filter_vel_dot(self, v: Vec3, dt_s: float) -> None:
        prev = self._prev_vel
        self._prev_vel = v
        if prev is None or dt_s <= 0.0:
            return
        fc = self.gains.vel_d_lp_hz
        a = 1.0 if fc <= 0.0 else dt_s / (dt_s + 1.0 / (2.0 * math.pi * fc))
        vd = self.vel_dot
        for i in range(3):
            vd[i] += a * ((v[i] - prev[i]) / dt_s - vd[i])

    def step(self, state: VehicleState, ref: Reference, dt_s: float, adapt: bool = True
             ) -> tuple[Command, ControllerStatus]:
        """One tick of the cascade (module docstring)."""
        p, k = self.params, self.gains
        g = p.g_m_s2
        pos, vel = state.pos_ned_m, state.vel_ned_m_s
        r, w = state.rot_body_to_ned, state.omega_frd_rad_s
        self._filter_vel_dot(vel, dt_s)
        # position: P plus the velocity feed-forward, limited
        pe = (ref.pos_ned_m[0] - pos[0], ref.pos_ned_m[1] - pos[1], ref.pos_ned_m[2] - pos[2])
        vp = (k.xy_p * pe[0], k.xy_p * pe[1], k.z_p * pe[2])
        vff = ref.vel_ned_m_s
        vxy = constrain_xy((vp[0], vp[1]), (vff[0], vff[1]), k.xy_vel_max_m_s)
        vz = max(-k.z_vel_max_up_m_s, min(k.z_vel_max_dn_m_s, vp[2] + vff[2]))
        # velocity: PID plus the acceleration feed-forward
        ev = [vxy[0] - vel[0], vxy[1] - vel[1], vz - vel[2]]
        kvp = (k.xy_vel_p, k.xy_vel_p, k.z_vel_p)
        kvi = (k.xy_vel_i, k.xy_vel_i, k.z_vel_i)
        kvd = (k.xy_vel_d, k.xy_vel_d, k.z_vel_d)
        vi, vd, aff = self.vel_int, self.vel_dot, ref.acc_ned_m_s2
        acc = tuple(aff[i] + kvp[i] * ev[i] + vi[i] - kvd[i] * vd[i] for i in range(3))
        acc_sp: Vec3 = (acc[0], acc[1], acc[2])
        t_max, hover = k.thrust_scale_n(g)
        thr = acceleration_control(acc_sp, hover, g, k.tilt_max_rad, k.thr_min)
        if (thr[2] >= -k.thr_min and ev[2] >= 0.0) or (thr[2] <= -k.thr_max and ev[2] <= 0.0):
            ev[2] = 0.0
        thr = saturate_thrust(thr, k.thr_max, k.thr_xy_margin)
        arw = 2.0 / k.xy_vel_p
        ev[0] -= arw * (acc_sp[0] - thr[0] * g / hover)
        ev[1] -= arw * (acc_sp[1] - thr[1] * g / hover)
        if adapt:
            for i in range(3):
                vi[i] += ev[i] * kvi[i] * dt_s
            vi[2] = max(-g, min(g, vi[2]))
        # thrust and attitude
        tn = math.sqrt(thr[0] * thr[0] + thr[1] * thr[1] + thr[2] * thr[2])
        thrust = tn * t_max
        yaw, yaw_rate = self._heading(r, ref)
        r_sp = bodyz_to_attitude((-thr[0], -thr[1], -thr[2]), yaw)
        q, qd = rot_to_quat(r), rot_to_quat(r_sp)
        w_sp = attitude_control(q, qd, k.att_p, k.yaw_weight, yaw_rate, k.rate_max_rad_s)
        clip = p.rate_clip_rad_s
        if clip is not None:
            w_sp = clip_rates(w_sp, (clip, clip, math.inf))
        cmd: Command
        if p.output == "rate":
            cmd = RateCommand(thrust, w_sp)
        else:
            cmd = TorqueCommand(thrust, self._rate_control(w, w_sp, dt_s, adapt))
        qe = _canonical(_qmul(_qinv(q), qd))
        m_hat = self.m_hat_kg
        b_hat: Vec3 = (-vi[0], -vi[1], 0.0)
        j = k.j_nominal_kg_m2
        bound = k.thr_max * t_max
        status = ControllerStatus(
            z1=(-pe[0], -pe[1], -pe[2]), z2=(vel[0] - vff[0], vel[1] - vff[1], vel[2] - vff[2]),
            z0=(2.0 * qe[1], 2.0 * qe[2], 2.0 * qe[3]), z3=(0.0, 0.0),
            z20=(vi[0], vi[1], vi[2]), m_hat_kg=m_hat, m_hat2_kg=m_hat, b1_hat_m_s2=b_hat,
            b2_hat_m_s2=b_hat, j_hat_kg_m2=(j[0], j[1]), thrust_n=thrust,
            thrust_bound_paper_n=bound, thrust_bound_rigorous_n=bound, vdot_rhs=0.0)
        return cmd, status

    def _rate_control(self, w: Vec3, w_sp: Vec3, dt_s: float, adapt: bool) -> Vec3:
        """RateControl::update in angular-acceleration units times the nominal inertia."""
        k = self.gains
        j = k.j_nominal_kg_m2
        prev = self._prev_rate
        self._prev_rate = w
        use_d = prev is not None and dt_s > 0.0
        ri = self.rate_int
        alpha = []
        for i in range(3):
            e = w_sp[i] - w[i]
            d = (w[i] - prev[i]) / dt_s if use_d else 0.0  # type: ignore[index]
            alpha.append(k.rate_p[i] * e + ri[i] - k.rate_d[i] * d)
            if adapt:
                f = e / math.radians(400.0)
                x = ri[i] + max(0.0, 1.0 - f * f) * k.rate_i[i] * e * dt_s
                if math.isfinite(x):
                    lim = k.rate_int_lim[i]
                    ri[i] = max(-lim, min(lim, x))
        jw = (j[0] * w[0], j[1] * w[1], j[2] * w[2])
        return (j[0] * alpha[0] + w[1] * jw[2] - w[2] * jw[1],
                j[1] * alpha[1] + w[2] * jw[0] - w[0] * jw[2],
                j[2] * alpha[2] + w[0] * jw[1] - w[1] * jw[0])
