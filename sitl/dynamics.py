"""The quadrotor plant of eqs. (1)-(2), exact, with actuators and events.

State (NED / FRD, SI): position ``p``, inertial velocity ``v``, rotation ``R``
(body to NED, row-major) and body rates ``w``::

    p' = v
    v' = -(T/m) R u3 + g u3 + b_v            (2), with Delta = 1/m
    R' = R S(w)                               (1)
    w' = J^-1 (tau - w x J w)                 (2), gyroscopic term kept

Integration is fixed-step RK4 (1 kHz by default) with the input held over a
step, followed by Gram-Schmidt re-orthonormalisation of ``R``.

Actuators (``docs/plants.md``), ``actuator_model``:

* ``lag`` (the default): an optional first-order lag (time constant ``motor_tau_s``) on
  thrust and torques, integrated exactly; the input held over the RK4 step is the lagged
  actuator's exact mean over that step. Thrust and torques are clipped to their limits
  after the lag.
* ``rotors``: four rotors whose speeds lag their commands, thrust and torque quadratic in
  the speeds, each speed within ``[w_min, w_max]`` (``sitl.actuators``); the input held
  over the RK4 step is the rotors' exact mean thrust and torques over that step.

Either model may add a transport delay on the command (``cmd_delay_s``), battery sag of
the produced thrust and torques (``thrust_sag_*``) and rotor drag linear in the velocity
(``drag_n_s_m``, evaluated at the step's start and held over it like the disturbance).

Events change mass, inertia or disturbance at scheduled times (cargo pick-up,
disturbance steps) or add a disturbance for a while (gust); an event may instead be timed
from lift-off (``after_takeoff``: the first time the vehicle leaves the ground; with no
ground, t = 0). A ground at
``z = ground_z_m`` (NED, so the ground is below when z is larger) holds the
vehicle until thrust exceeds its weight.

The offline simulator and the MAVLink SITL server both step this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.types import IDENTITY3, Mat3, Vec3, VehicleState
from sitl.actuators import DelayLine, RotorParams, Rotors, drag_accel, sag_factor

State = tuple[float, ...]  # 18 floats: p(3) v(3) R(9) w(3)

# Where each part of a State lives: named once here, used everywhere in sitl/. Slices of
# a State (a tuple) are tuples: ``s[POS]`` is the position, ``s[ROT]`` the row-major R.
PX, PY, PZ = 0, 1, 2  # position, NED (m)
VX, VY, VZ = 3, 4, 5  # inertial velocity, NED (m/s)
R00, R01, R02, R10, R11, R12, R20, R21, R22 = range(6, 15)  # R (body FRD to NED)
WX, WY, WZ = 15, 16, 17  # body rates, FRD (rad/s)
STATE_LEN = 18
POS = slice(PX, PZ + 1)
VEL = slice(VX, VZ + 1)
ROT = slice(R00, R22 + 1)
OMEGA = slice(WX, WZ + 1)


@dataclass(frozen=True, slots=True)
class Event:
    """A scheduled change of the plant at ``t_s`` (``after_takeoff``: ``t_s`` after the
    lift-off).

    ``kind``: ``mass`` (value kg), ``inertia`` (value 3-vector kg m^2),
    ``disturbance`` (value 3-vector m/s^2, replaces b_v), or ``gust``
    (value 3-vector m/s^2 added to b_v for ``duration_s``).
    """

    t_s: float
    kind: str
    value: float | Vec3
    duration_s: float = 0.0
    after_takeoff: bool = False


@dataclass(frozen=True, slots=True)
class PlantParams:
    """True vehicle parameters and actuator limits."""

    mass_kg: float = 0.2
    j_kg_m2: Vec3 = (6.5e-4, 6.5e-4, 1.3e-3)
    b_v_m_s2: Vec3 = (0.1, 0.2, 0.3)
    g_m_s2: float = 9.8
    motor_tau_s: float = 0.0
    thrust_max_n: float = math.inf
    thrust_min_n: float = -math.inf
    torque_max_nm: Vec3 = (math.inf, math.inf, math.inf)
    ground: bool = False
    ground_z_m: float = 0.0
    events: tuple[Event, ...] = ()
    actuator_model: str = "lag"  # lag | rotors (then ``rotors`` is required)
    rotors: RotorParams | None = None
    drag_n_s_m: Vec3 = (0.0, 0.0, 0.0)  # F_body = -diag(d) R^T v
    cmd_delay_s: float = 0.0
    thrust_sag_frac: float = 0.0  # thrust and torques scale by 1 - frac min(t / over_s, 1)
    thrust_sag_over_s: float = 60.0


def derivative(
    s: State, thrust_n: float, tau: Vec3, mass_kg: float, j: Vec3, b: Vec3, g: float
) -> State:
    """Right-hand side of (1)-(2) at state ``s`` with inputs held."""
    (_, _, _, vx, vy, vz, r00, r01, r02, r10, r11, r12, r20, r21, r22, w1, w2, w3) = s
    j1, j2, j3 = j
    a = -thrust_n / mass_kg
    # R S(w)
    return (
        vx,
        vy,
        vz,
        a * r02 + b[0],
        a * r12 + b[1],
        a * r22 + g + b[2],
        r01 * w3 - r02 * w2,
        r02 * w1 - r00 * w3,
        r00 * w2 - r01 * w1,
        r11 * w3 - r12 * w2,
        r12 * w1 - r10 * w3,
        r10 * w2 - r11 * w1,
        r21 * w3 - r22 * w2,
        r22 * w1 - r20 * w3,
        r20 * w2 - r21 * w1,
        (tau[0] - (j3 - j2) * w2 * w3) / j1,
        (tau[1] - (j1 - j3) * w1 * w3) / j2,
        (tau[2] - (j2 - j1) * w1 * w2) / j3,
    )


def rk4_step(
    s: State, dt: float, thrust_n: float, tau: Vec3, mass_kg: float, j: Vec3, b: Vec3, g: float
) -> State:
    """One classical RK4 step of (1)-(2) with inputs held, then re-orthonormalise R.

    Written out on plain floats, stage by stage (the same arithmetic as
    :func:`derivative`: v' = -T/m R e3 + g e3 + b, R' = R S(w),
    J w' = tau - w x J w); the position needs no stage evaluation of its own since
    ``p' = v``. The third row of R is integrated too, then replaced by the
    re-orthonormalisation (row 3 = row 1 x row 2).
    """
    (px, py, pz, vx, vy, vz, a0, a1, a2, b0, b1, b2, c0, c1, c2, w1, w2, w3) = s
    t1, t2, t3 = tau
    j1, j2, j3 = j
    bx, by, bz = b
    k = -thrust_n / mass_kg
    gz = g + bz
    i1, i2, i3 = 1.0 / j1, 1.0 / j2, 1.0 / j3
    e1, e2, e3 = j3 - j2, j1 - j3, j2 - j1
    h = 0.5 * dt
    # stage 1
    ka_vx, ka_vy, ka_vz = k * a2 + bx, k * b2 + by, k * c2 + gz
    A0, A1, A2 = a1 * w3 - a2 * w2, a2 * w1 - a0 * w3, a0 * w2 - a1 * w1
    B0, B1, B2 = b1 * w3 - b2 * w2, b2 * w1 - b0 * w3, b0 * w2 - b1 * w1
    C0, C1, C2 = c1 * w3 - c2 * w2, c2 * w1 - c0 * w3, c0 * w2 - c1 * w1
    O1, O2, O3 = (t1 - e1 * w2 * w3) * i1, (t2 - e2 * w1 * w3) * i2, (t3 - e3 * w1 * w2) * i3
    # stage 2 state
    x0, x1, x2 = a0 + h * A0, a1 + h * A1, a2 + h * A2
    y0, y1, y2 = b0 + h * B0, b1 + h * B1, b2 + h * B2
    z0, z1, z2 = c0 + h * C0, c1 + h * C1, c2 + h * C2
    u1, u2, u3 = w1 + h * O1, w2 + h * O2, w3 + h * O3
    vx2, vy2, vz2 = vx + h * ka_vx, vy + h * ka_vy, vz + h * ka_vz
    kb_vx, kb_vy, kb_vz = k * x2 + bx, k * y2 + by, k * z2 + gz
    A0b, A1b, A2b = x1 * u3 - x2 * u2, x2 * u1 - x0 * u3, x0 * u2 - x1 * u1
    B0b, B1b, B2b = y1 * u3 - y2 * u2, y2 * u1 - y0 * u3, y0 * u2 - y1 * u1
    C0b, C1b, C2b = z1 * u3 - z2 * u2, z2 * u1 - z0 * u3, z0 * u2 - z1 * u1
    O1b, O2b, O3b = (t1 - e1 * u2 * u3) * i1, (t2 - e2 * u1 * u3) * i2, (t3 - e3 * u1 * u2) * i3
    # stage 3
    x0, x1, x2 = a0 + h * A0b, a1 + h * A1b, a2 + h * A2b
    y0, y1, y2 = b0 + h * B0b, b1 + h * B1b, b2 + h * B2b
    z0, z1, z2 = c0 + h * C0b, c1 + h * C1b, c2 + h * C2b
    u1, u2, u3 = w1 + h * O1b, w2 + h * O2b, w3 + h * O3b
    vx3, vy3, vz3 = vx + h * kb_vx, vy + h * kb_vy, vz + h * kb_vz
    kc_vx, kc_vy, kc_vz = k * x2 + bx, k * y2 + by, k * z2 + gz
    A0c, A1c, A2c = x1 * u3 - x2 * u2, x2 * u1 - x0 * u3, x0 * u2 - x1 * u1
    B0c, B1c, B2c = y1 * u3 - y2 * u2, y2 * u1 - y0 * u3, y0 * u2 - y1 * u1
    C0c, C1c, C2c = z1 * u3 - z2 * u2, z2 * u1 - z0 * u3, z0 * u2 - z1 * u1
    O1c, O2c, O3c = (t1 - e1 * u2 * u3) * i1, (t2 - e2 * u1 * u3) * i2, (t3 - e3 * u1 * u2) * i3
    # stage 4
    x0, x1, x2 = a0 + dt * A0c, a1 + dt * A1c, a2 + dt * A2c
    y0, y1, y2 = b0 + dt * B0c, b1 + dt * B1c, b2 + dt * B2c
    z0, z1, z2 = c0 + dt * C0c, c1 + dt * C1c, c2 + dt * C2c
    u1, u2, u3 = w1 + dt * O1c, w2 + dt * O2c, w3 + dt * O3c
    vx4, vy4, vz4 = vx + dt * kc_vx, vy + dt * kc_vy, vz + dt * kc_vz
    kd_vx, kd_vy, kd_vz = k * x2 + bx, k * y2 + by, k * z2 + gz
    A0d, A1d, A2d = x1 * u3 - x2 * u2, x2 * u1 - x0 * u3, x0 * u2 - x1 * u1
    B0d, B1d, B2d = y1 * u3 - y2 * u2, y2 * u1 - y0 * u3, y0 * u2 - y1 * u1
    # (row 3's stage-4 slope is not needed: row 3 is rebuilt by the re-orthonormalisation)
    O1d, O2d, O3d = (t1 - e1 * u2 * u3) * i1, (t2 - e2 * u1 * u3) * i2, (t3 - e3 * u1 * u2) * i3
    c = dt / 6.0
    rot = orthonormalize((
        a0 + c * (A0 + 2.0 * (A0b + A0c) + A0d), a1 + c * (A1 + 2.0 * (A1b + A1c) + A1d),
        a2 + c * (A2 + 2.0 * (A2b + A2c) + A2d), b0 + c * (B0 + 2.0 * (B0b + B0c) + B0d),
        b1 + c * (B1 + 2.0 * (B1b + B1c) + B1d), b2 + c * (B2 + 2.0 * (B2b + B2c) + B2d)))
    return (
        px + c * (vx + 2.0 * (vx2 + vx3) + vx4),
        py + c * (vy + 2.0 * (vy2 + vy3) + vy4),
        pz + c * (vz + 2.0 * (vz2 + vz3) + vz4),
        vx + c * (ka_vx + 2.0 * (kb_vx + kc_vx) + kd_vx),
        vy + c * (ka_vy + 2.0 * (kb_vy + kc_vy) + kd_vy),
        vz + c * (ka_vz + 2.0 * (kb_vz + kc_vz) + kd_vz),
        *rot,
        w1 + c * (O1 + 2.0 * (O1b + O1c) + O1d),
        w2 + c * (O2 + 2.0 * (O2b + O2c) + O2d),
        w3 + c * (O3 + 2.0 * (O3b + O3c) + O3d),
    )


def orthonormalize(r: list[float] | tuple[float, ...]) -> list[float]:
    """Gram-Schmidt on the rows of R (row 3 = row 1 x row 2); keeps R in SO(3)."""
    a0, a1, a2, b0, b1, b2 = r[0], r[1], r[2], r[3], r[4], r[5]
    na = 1.0 / math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0 *= na
    a1 *= na
    a2 *= na
    d = a0 * b0 + a1 * b1 + a2 * b2
    b0 -= d * a0
    b1 -= d * a1
    b2 -= d * a2
    nb = 1.0 / math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    b0 *= nb
    b1 *= nb
    b2 *= nb
    return [a0, a1, a2, b0, b1, b2, a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]


def make_state(
    pos_ned_m: Vec3 = (0.0, 0.0, 0.0),
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0),
    rot_body_to_ned: Mat3 = IDENTITY3,
    omega_frd_rad_s: Vec3 = (0.0, 0.0, 0.0),
) -> State:
    """Pack a plant state."""
    return (*pos_ned_m, *vel_ned_m_s, *rot_body_to_ned, *omega_frd_rad_s)


@dataclass(slots=True)
class Plant:
    """A stepping plant: true parameters, events, actuator state, ground.

    ``step(thrust_cmd_n, torque_cmd_nm, dt_s)`` advances time by ``dt_s``.
    Pure apart from its own state: no clock, no I/O. ``thrust_act_n`` and
    ``torque_act_nm`` are the actuators' output at the end of the last step (before sag).
    """

    params: PlantParams
    s: State = field(default_factory=make_state)
    t_s: float = 0.0
    mass_kg: float = field(init=False)
    j_kg_m2: Vec3 = field(init=False)
    b_v_m_s2: Vec3 = field(init=False)
    thrust_act_n: float = field(init=False, default=0.0)
    torque_act_nm: Vec3 = field(init=False, default=(0.0, 0.0, 0.0))
    on_ground: bool = field(init=False, default=False)
    thrust_clips: int = field(init=False, default=0)
    _events: list[Event] = field(init=False, repr=False)
    _after_takeoff: list[Event] = field(init=False, repr=False)
    liftoff_t_s: float | None = field(init=False, default=None)
    _gusts: list[tuple[float, Vec3]] = field(init=False, repr=False)
    _lag_dt_s: float = field(init=False, repr=False, default=-1.0)
    _lag_e: float = field(init=False, repr=False, default=0.0)
    _lag_mean_w: float = field(init=False, repr=False, default=0.0)
    _rotors: Rotors | None = field(init=False, repr=False, default=None)
    _delay: DelayLine | None = field(init=False, repr=False, default=None)
    _drag: bool = field(init=False, repr=False, default=False)

    def __post_init__(self) -> None:
        p = self.params
        if p.actuator_model == "rotors":
            if p.rotors is None:
                raise ValueError("actuator_model 'rotors' needs PlantParams.rotors")
            self._rotors = Rotors(p.rotors)
            self.thrust_act_n, self.torque_act_nm = p.rotors.wrench(self._rotors.thrusts())
        elif p.actuator_model != "lag":
            raise ValueError(f"actuator_model must be lag or rotors, got {p.actuator_model!r}")
        if p.cmd_delay_s > 0.0:
            self._delay = DelayLine(p.cmd_delay_s)
        self._drag = any(d != 0.0 for d in p.drag_n_s_m)
        self.mass_kg = p.mass_kg
        self.j_kg_m2 = p.j_kg_m2
        self.b_v_m_s2 = p.b_v_m_s2
        self._events = sorted((e for e in p.events if not e.after_takeoff),
                              key=lambda e: e.t_s)
        self._after_takeoff = [e for e in p.events if e.after_takeoff]
        self._gusts = []
        self.s = tuple(float(x) for x in self.s)
        self.on_ground = p.ground and self.s[PZ] >= p.ground_z_m - 1e-9
        if self._after_takeoff and not p.ground:
            self.lift_off(self.t_s)  # no ground: airborne from the start
        if p.motor_tau_s <= 0.0 and self._rotors is None:
            self.thrust_act_n = 0.0

    def lift_off(self, t_s: float) -> None:
        """The vehicle left the ground at ``t_s`` (the first time counts): the events timed
        from lift-off are due from now on."""
        if self.liftoff_t_s is not None:
            return
        self.liftoff_t_s = t_s
        due = [Event(t_s + e.t_s, e.kind, e.value, e.duration_s) for e in self._after_takeoff]
        self._after_takeoff = []
        self._events = sorted(self._events + due, key=lambda e: e.t_s)

    def _apply_events(self) -> None:
        while self._events and self._events[0].t_s <= self.t_s + 1e-12:
            ev = self._events.pop(0)
            if ev.kind == "mass":
                self.mass_kg = float(ev.value)  # type: ignore[arg-type]
            elif ev.kind == "inertia":
                self.j_kg_m2 = tuple(ev.value)  # type: ignore[assignment,arg-type]
            elif ev.kind == "disturbance":
                self.b_v_m_s2 = tuple(ev.value)  # type: ignore[assignment,arg-type]
            elif ev.kind == "gust":
                self._gusts.append((ev.t_s + ev.duration_s, tuple(ev.value)))  # type: ignore[arg-type]
            else:
                raise ValueError(f"unknown event kind {ev.kind!r}")

    def disturbance(self) -> Vec3:
        """The disturbance acting now (b_v plus active gusts)."""
        b = self.b_v_m_s2
        if not self._gusts:
            return b
        self._gusts = [gu for gu in self._gusts if gu[0] > self.t_s]
        bx, by, bz = b
        for _, (gx, gy, gz) in self._gusts:
            bx, by, bz = bx + gx, by + gy, bz + gz
        return (bx, by, bz)

    @property
    def rotor_speeds(self) -> tuple[float, ...] | None:
        """The rotors' speeds as fractions of ``w_max`` (PX4 quad X order); None for the
        lag model."""
        return None if self._rotors is None else tuple(self._rotors.u)

    @property
    def rotor_saturations(self) -> int:
        """Steps in which a rotor's speed command was clipped to [w_min, w_max]."""
        return 0 if self._rotors is None else self._rotors.saturated_steps

    def set_actuators(self, thrust_n: float, torque_nm: Vec3) -> None:
        """Start the actuators at the steady state of this command (lag state, rotor speeds
        and the delay line), e.g. to begin in hover rather than with the motors at rest."""
        torque = (float(torque_nm[0]), float(torque_nm[1]), float(torque_nm[2]))
        if self._rotors is not None:
            self._rotors.trim(thrust_n, torque)
            self.thrust_act_n, self.torque_act_nm = self._rotors.params.wrench(
                self._rotors.thrusts())
        else:
            self.thrust_act_n, self.torque_act_nm = float(thrust_n), torque
        if self._delay is not None:
            self._delay.fill(float(thrust_n), torque)

    def step(self, thrust_cmd_n: float, torque_cmd_nm: Vec3, dt_s: float) -> None:
        """Advance by ``dt_s`` with the command held (zero-order hold)."""
        if self._events and self._events[0].t_s <= self.t_s + 1e-12:
            self._apply_events()
        p = self.params
        if self._delay is not None:
            thrust_cmd_n, torque_cmd_nm = self._delay.push(self.t_s, thrust_cmd_n,
                                                           torque_cmd_nm)
        tau = p.motor_tau_s
        if self._rotors is not None:
            # the rotors saturate by themselves; the collective limits only count clips
            if thrust_cmd_n > p.thrust_max_n or thrust_cmd_n < p.thrust_min_n:
                self.thrust_clips += 1
            rotors = self._rotors
            thrust, torque = rotors.step(thrust_cmd_n, torque_cmd_nm, dt_s)
            self.thrust_act_n, self.torque_act_nm = rotors.params.wrench(rotors.thrusts())
        elif tau > 0.0:
            if dt_s != self._lag_dt_s:
                self._lag_dt_s = dt_s
                self._lag_e = math.exp(-dt_s / tau)
                self._lag_mean_w = tau / dt_s * (1.0 - self._lag_e)  # weight of the start value
            e = self._lag_e
            mean_w = self._lag_mean_w
            t0 = self.thrust_act_n
            thrust = thrust_cmd_n + (t0 - thrust_cmd_n) * mean_w
            self.thrust_act_n = thrust_cmd_n + (t0 - thrust_cmd_n) * e
            c0, c1, c2 = torque_cmd_nm
            q0, q1, q2 = self.torque_act_nm
            torque = (c0 + (q0 - c0) * mean_w, c1 + (q1 - c1) * mean_w, c2 + (q2 - c2) * mean_w)
            self.torque_act_nm = (c0 + (q0 - c0) * e, c1 + (q1 - c1) * e, c2 + (q2 - c2) * e)
        else:
            thrust = thrust_cmd_n
            torque = torque_cmd_nm
            self.thrust_act_n = thrust
            self.torque_act_nm = torque
        if self._rotors is None:
            if thrust > p.thrust_max_n or thrust < p.thrust_min_n:
                self.thrust_clips += 1
                thrust = min(max(thrust, p.thrust_min_n), p.thrust_max_n)
            tm = p.torque_max_nm
            tx, ty, tz = torque
            if not (-tm[0] <= tx <= tm[0] and -tm[1] <= ty <= tm[1] and -tm[2] <= tz <= tm[2]):
                torque = (min(max(tx, -tm[0]), tm[0]), min(max(ty, -tm[1]), tm[1]),
                          min(max(tz, -tm[2]), tm[2]))
        if p.thrust_sag_frac > 0.0:
            f = sag_factor(self.t_s, p.thrust_sag_frac, p.thrust_sag_over_s)
            thrust *= f
            torque = (torque[0] * f, torque[1] * f, torque[2] * f)
        b = self.disturbance() if self._gusts else self.b_v_m_s2
        if self._drag:
            ax, ay, az = drag_accel(self.s[ROT], self.s[VEL], p.drag_n_s_m, self.mass_kg)
            b = (b[0] + ax, b[1] + ay, b[2] + az)
        if p.ground:
            if self.on_ground:
                # Resting on the ground: it pushes back until thrust lifts the weight.
                lift = thrust * self.s[R22] / self.mass_kg - p.g_m_s2 - b[2]  # upward accel
                if lift <= 0.0:
                    self._rest_on_ground()
                    self.t_s += dt_s
                    return
                self.on_ground = False
                if self.liftoff_t_s is None:
                    self.lift_off(self.t_s)
            self.s = rk4_step(self.s, dt_s, thrust, torque, self.mass_kg, self.j_kg_m2, b,
                              p.g_m_s2)
            if self.s[PZ] >= p.ground_z_m:
                self._rest_on_ground()
                self.on_ground = True
        else:
            self.s = rk4_step(self.s, dt_s, thrust, torque, self.mass_kg, self.j_kg_m2, b,
                              p.g_m_s2)
        self.t_s += dt_s

    def _rest_on_ground(self) -> None:
        s = list(self.s)
        s[PZ] = self.params.ground_z_m
        s[VEL] = [0.0, 0.0, 0.0]
        s[OMEGA] = [0.0, 0.0, 0.0]
        self.s = tuple(s)

    def vehicle_state(self) -> VehicleState:
        """The true state as a controller-facing value."""
        s = self.s
        return VehicleState(
            t_s=self.t_s,
            pos_ned_m=s[POS],  # type: ignore[arg-type]
            vel_ned_m_s=s[VEL],  # type: ignore[arg-type]
            rot_body_to_ned=s[ROT],  # type: ignore[arg-type]
            omega_frd_rad_s=s[OMEGA],  # type: ignore[arg-type]
        )
