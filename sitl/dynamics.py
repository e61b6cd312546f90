"""The quadrotor plant of eqs. (1)-(2), exact, with actuators and events.

State (NED / FRD, SI): position ``p``, inertial velocity ``v``, rotation ``R``
(body to NED, row-major) and body rates ``w``::

    p' = v
    v' = -(T/m) R u3 + g u3 + b_v            (2), with Delta = 1/m
    R' = R S(w)                               (1)
    w' = J^-1 (tau - w x J w)                 (2), gyroscopic term kept

Integration is fixed-step RK4 (1 kHz by default) with the input held over a
step, followed by Gram-Schmidt re-orthonormalisation of ``R``.

Actuators: an optional first-order lag (time constant ``motor_tau_s``) on thrust
and torques, integrated exactly; the input held over the RK4 step is the lagged
actuator's exact mean over that step. Thrust and torques are clipped to their
limits after the lag.

Events change mass, inertia or disturbance at scheduled times (cargo pick-up,
disturbance steps) or add a disturbance for a while (gust). A ground at
``z = ground_z_m`` (NED, so the ground is below when z is larger) holds the
vehicle until thrust exceeds its weight.

The offline simulator and the MAVLink SITL server both step this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.types import IDENTITY3, Mat3, Vec3, VehicleState

State = tuple[float, ...]  # 18 floats: p(3) v(3) R(9) w(3)


@dataclass(frozen=True, slots=True)
class Event:
    """A scheduled change of the plant at ``t_s``.

    ``kind``: ``mass`` (value kg), ``inertia`` (value 3-vector kg m^2),
    ``disturbance`` (value 3-vector m/s^2, replaces b_v), or ``gust``
    (value 3-vector m/s^2 added to b_v for ``duration_s``).
    """

    t_s: float
    kind: str
    value: float | Vec3
    duration_s: float = 0.0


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

    Unrolled on plain floats (the same arithmetic as :func:`derivative`); the
    position needs no stage evaluation of its own since ``p' = v``.
    """
    (px, py, pz, vx, vy, vz, a0, a1, a2, b0, b1, b2, c0, c1, c2, w1, w2, w3) = s
    t1, t2, t3 = tau
    j1, j2, j3 = j
    bx, by, bz = b
    k = -thrust_n / mass_kg
    gz = g + bz
    i1, i2, i3 = 1.0 / j1, 1.0 / j2, 1.0 / j3
    e1, e2, e3 = j3 - j2, j1 - j3, j2 - j1

    def f(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, c0: float,
          c1: float, c2: float, w1: float, w2: float, w3: float) -> tuple[float, ...]:
        return (
            k * a2 + bx, k * b2 + by, k * c2 + gz,
            a1 * w3 - a2 * w2, a2 * w1 - a0 * w3, a0 * w2 - a1 * w1,
            b1 * w3 - b2 * w2, b2 * w1 - b0 * w3, b0 * w2 - b1 * w1,
            c1 * w3 - c2 * w2, c2 * w1 - c0 * w3, c0 * w2 - c1 * w1,
            (t1 - e1 * w2 * w3) * i1, (t2 - e2 * w1 * w3) * i2, (t3 - e3 * w1 * w2) * i3,
        )

    h = 0.5 * dt
    d1 = f(a0, a1, a2, b0, b1, b2, c0, c1, c2, w1, w2, w3)
    (va, vb, vc, q0, q1, q2, q3, q4, q5, q6, q7, q8, o1, o2, o3) = d1
    vx2, vy2, vz2 = vx + h * va, vy + h * vb, vz + h * vc
    d2 = f(a0 + h * q0, a1 + h * q1, a2 + h * q2, b0 + h * q3, b1 + h * q4, b2 + h * q5,
           c0 + h * q6, c1 + h * q7, c2 + h * q8, w1 + h * o1, w2 + h * o2, w3 + h * o3)
    (va, vb, vc, q0, q1, q2, q3, q4, q5, q6, q7, q8, o1, o2, o3) = d2
    vx3, vy3, vz3 = vx + h * va, vy + h * vb, vz + h * vc
    d3 = f(a0 + h * q0, a1 + h * q1, a2 + h * q2, b0 + h * q3, b1 + h * q4, b2 + h * q5,
           c0 + h * q6, c1 + h * q7, c2 + h * q8, w1 + h * o1, w2 + h * o2, w3 + h * o3)
    (va, vb, vc, q0, q1, q2, q3, q4, q5, q6, q7, q8, o1, o2, o3) = d3
    vx4, vy4, vz4 = vx + dt * va, vy + dt * vb, vz + dt * vc
    d4 = f(a0 + dt * q0, a1 + dt * q1, a2 + dt * q2, b0 + dt * q3, b1 + dt * q4, b2 + dt * q5,
           c0 + dt * q6, c1 + dt * q7, c2 + dt * q8, w1 + dt * o1, w2 + dt * o2, w3 + dt * o3)
    c = dt / 6.0
    rest = [x + c * (p1 + 2.0 * (p2 + p3) + p4) for x, p1, p2, p3, p4 in
            zip((vx, vy, vz, a0, a1, a2, b0, b1, b2, c0, c1, c2, w1, w2, w3), d1, d2, d3, d4)]
    rot = orthonormalize(rest[3:12])
    return (
        px + c * (vx + 2.0 * (vx2 + vx3) + vx4),
        py + c * (vy + 2.0 * (vy2 + vy3) + vy4),
        pz + c * (vz + 2.0 * (vz2 + vz3) + vz4),
        rest[0], rest[1], rest[2], *rot, rest[12], rest[13], rest[14],
    )


def orthonormalize(r: list[float] | Mat3) -> list[float]:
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
    Pure apart from its own state: no clock, no I/O.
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
    _gusts: list[tuple[float, Vec3]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.params
        self.mass_kg = p.mass_kg
        self.j_kg_m2 = p.j_kg_m2
        self.b_v_m_s2 = p.b_v_m_s2
        self._events = sorted(p.events, key=lambda e: e.t_s)
        self._gusts = []
        self.s = tuple(float(x) for x in self.s)
        self.on_ground = p.ground and self.s[2] >= p.ground_z_m - 1e-9
        if p.motor_tau_s <= 0.0:
            self.thrust_act_n = 0.0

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

    def step(self, thrust_cmd_n: float, torque_cmd_nm: Vec3, dt_s: float) -> None:
        """Advance by ``dt_s`` with the command held (zero-order hold)."""
        if self._events and self._events[0].t_s <= self.t_s + 1e-12:
            self._apply_events()
        p = self.params
        tau = p.motor_tau_s
        if tau > 0.0:
            e = math.exp(-dt_s / tau)
            mean_w = tau / dt_s * (1.0 - e)  # weight of the initial value in the step mean
            t0 = self.thrust_act_n
            thrust = thrust_cmd_n + (t0 - thrust_cmd_n) * mean_w
            self.thrust_act_n = thrust_cmd_n + (t0 - thrust_cmd_n) * e
            q = self.torque_act_nm
            torque = tuple([c + (q0 - c) * mean_w for c, q0 in zip(torque_cmd_nm, q)])
            self.torque_act_nm = tuple([c + (q0 - c) * e for c, q0 in zip(torque_cmd_nm, q)])
        else:
            thrust = thrust_cmd_n
            torque = torque_cmd_nm
            self.thrust_act_n = thrust
            self.torque_act_nm = torque
        if thrust > p.thrust_max_n or thrust < p.thrust_min_n:
            self.thrust_clips += 1
            thrust = min(max(thrust, p.thrust_min_n), p.thrust_max_n)
        tm = p.torque_max_nm
        tx, ty, tz = torque
        if not (-tm[0] <= tx <= tm[0] and -tm[1] <= ty <= tm[1] and -tm[2] <= tz <= tm[2]):
            torque = (min(max(tx, -tm[0]), tm[0]), min(max(ty, -tm[1]), tm[1]),
                      min(max(tz, -tm[2]), tm[2]))
        b = self.disturbance() if self._gusts else self.b_v_m_s2
        if p.ground:
            if self.on_ground:
                # Resting on the ground: it pushes back until thrust lifts the weight.
                lift = thrust * self.s[14] / self.mass_kg - p.g_m_s2 - b[2]  # upward accel
                if lift <= 0.0:
                    self._rest_on_ground()
                    self.t_s += dt_s
                    return
                self.on_ground = False
            self.s = rk4_step(self.s, dt_s, thrust, torque, self.mass_kg, self.j_kg_m2, b,
                              p.g_m_s2)
            if self.s[2] >= p.ground_z_m:
                self._rest_on_ground()
                self.on_ground = True
        else:
            self.s = rk4_step(self.s, dt_s, thrust, torque, self.mass_kg, self.j_kg_m2, b,
                              p.g_m_s2)
        self.t_s += dt_s

    def _rest_on_ground(self) -> None:
        s = list(self.s)
        s[2] = self.params.ground_z_m
        s[3:6] = [0.0, 0.0, 0.0]
        s[15:18] = [0.0, 0.0, 0.0]
        self.s = tuple(s)

    def vehicle_state(self) -> VehicleState:
        """The true state as a controller-facing value."""
        s = self.s
        return VehicleState(
            t_s=self.t_s,
            pos_ned_m=(s[0], s[1], s[2]),
            vel_ned_m_s=(s[3], s[4], s[5]),
            rot_body_to_ned=tuple(s[6:15]),  # type: ignore[arg-type]
            omega_frd_rad_s=(s[15], s[16], s[17]),
        )
