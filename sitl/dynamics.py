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
    """One classical RK4 step of (1)-(2) with inputs held, then re-orthonormalise R."""
    k1 = derivative(s, thrust_n, tau, mass_kg, j, b, g)
    h = 0.5 * dt
    s2 = tuple([x + h * k for x, k in zip(s, k1)])
    k2 = derivative(s2, thrust_n, tau, mass_kg, j, b, g)
    s3 = tuple([x + h * k for x, k in zip(s, k2)])
    k3 = derivative(s3, thrust_n, tau, mass_kg, j, b, g)
    s4 = tuple([x + dt * k for x, k in zip(s, k3)])
    k4 = derivative(s4, thrust_n, tau, mass_kg, j, b, g)
    c = dt / 6.0
    out = [x + c * (a + 2.0 * bb + 2.0 * cc + d) for x, a, bb, cc, d in zip(s, k1, k2, k3, k4)]
    out[6:15] = orthonormalize(out[6:15])
    return tuple(out)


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
            torque = tuple(c + (q0 - c) * mean_w for c, q0 in zip(torque_cmd_nm, q))
            self.torque_act_nm = tuple(c + (q0 - c) * e for c, q0 in zip(torque_cmd_nm, q))
        else:
            thrust = thrust_cmd_n
            torque = torque_cmd_nm
            self.thrust_act_n = thrust
            self.torque_act_nm = tuple(torque)
        if thrust > p.thrust_max_n or thrust < p.thrust_min_n:
            self.thrust_clips += 1
            thrust = min(max(thrust, p.thrust_min_n), p.thrust_max_n)
        tm = p.torque_max_nm
        torque = (
            min(max(torque[0], -tm[0]), tm[0]),
            min(max(torque[1], -tm[1]), tm[1]),
            min(max(torque[2], -tm[2]), tm[2]),
        )
        b = self.disturbance()
        if p.ground and self.on_ground:
            # Resting on the ground: it pushes back until thrust lifts the weight.
            lift = thrust * self.s[14] / self.mass_kg - p.g_m_s2 - b[2]  # upward accel
            if lift <= 0.0:
                s = list(self.s)
                s[3:6] = [0.0, 0.0, 0.0]
                s[15:18] = [0.0, 0.0, 0.0]
                s[2] = p.ground_z_m
                self.s = tuple(s)
                self.t_s += dt_s
                return
            self.on_ground = False
        self.s = rk4_step(self.s, dt_s, thrust, torque, self.mass_kg, self.j_kg_m2, b, p.g_m_s2)
        if p.ground and self.s[2] >= p.ground_z_m:
            s = list(self.s)
            s[2] = p.ground_z_m
            s[3:6] = [0.0, 0.0, 0.0]
            s[15:18] = [0.0, 0.0, 0.0]
            self.s = tuple(s)
            self.on_ground = True
        self.t_s += dt_s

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
