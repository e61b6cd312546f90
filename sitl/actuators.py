"""Actuator models of the plant (``docs/plants.md``): four rotors, a command delay, rotor
drag and battery sag. Pure: state and time in, forces out; no clock, no I/O.

**Rotors** (``actuators.model: rotors``): an X quadrotor, FRD body axes, rotors numbered as
PX4's quad X (1 front right CCW, 2 rear left CCW, 3 front left CW, 4 rear right CW). Rotor
``i`` turns at ``w_i`` in ``[w_min, w_max]`` and pushes ``T_i = kf w_i^2`` along ``-z``;
``4 kf w_max^2 = thrust_max_n`` and ``w_min = idle_frac w_max``. With ``a = arm/sqrt(2)``
and ``c = km/kf`` (``yaw_torque_per_thrust_m``)::

    T     = T1 + T2 + T3 + T4
    tau_x = a (-T1 + T2 + T3 - T4)        (left rotors roll right wing down)
    tau_y = a ( T1 - T2 + T3 - T4)        (front rotors pitch nose up)
    tau_z = c ( T1 + T2 - T3 - T4)        (a CCW rotor's reaction yaws nose right)

The mixer inverts this exactly (its columns are orthogonal): the commanded thrust and
torques give ``T_i_cmd``, the speed command is ``w_cmd = sqrt(T_i_cmd / kf)`` clipped to
``[w_min, w_max]`` (motor saturation), and each speed follows ``w' = (w_cmd - w) / tau_r``.
Speeds are held normalised (``u = w / w_max``, so ``T_i = (thrust_max_n / 4) u^2``): the
lag is linear in the speed, so the normalisation changes nothing. The lag is integrated
exactly over a step with the command held, and the thrust handed to the rigid body is the
exact mean of ``kf w^2`` over the step (the lag model's convention in ``sitl.dynamics``).

**Delay** (``cmd_delay_s``): a pure transport delay on the command the plant receives: a
command given at ``t`` acts from the first step starting at or after ``t + delay``; before
the first one arrives the plant holds its initial command (zero, or the trim).

**Drag** (``drag_n_s_m``): ``F_body = -diag(d) R^T v``, in N per m/s of velocity (no wind:
the air-relative velocity is the inertial one), added to the rigid body's acceleration.

**Sag** (``thrust_sag``): every rotor's thrust, hence the collective thrust and the torques,
scales by ``1 - frac min(t / over_s, 1)``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from offboard.types import Vec3

SQRT2 = math.sqrt(2.0)
# rotor i's sign in roll, pitch and yaw (module docstring), PX4 quad X order
ROLL_SIGN = (-1.0, 1.0, 1.0, -1.0)
PITCH_SIGN = (1.0, -1.0, 1.0, -1.0)
YAW_SIGN = (1.0, 1.0, -1.0, -1.0)


@dataclass(frozen=True, slots=True)
class RotorParams:
    """An X quadrotor's rotors: collective maximum thrust (all four at ``w_max``), arm
    (centre to rotor), rotor-speed time constant, ``km/kf`` and ``w_min / w_max``."""

    thrust_max_n: float
    arm_m: float
    rotor_tau_s: float = 0.0
    yaw_torque_per_thrust_m: float = 0.016
    idle_frac: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.thrust_max_n) and self.thrust_max_n > 0.0):
            raise ValueError("rotors need a finite thrust_max_n > 0")
        if not (self.arm_m > 0.0 and self.yaw_torque_per_thrust_m > 0.0):
            raise ValueError("rotors need arm_m > 0 and yaw_torque_per_thrust_m > 0")
        if not (0.0 <= self.idle_frac < 1.0 and self.rotor_tau_s >= 0.0):
            raise ValueError("rotors need 0 <= idle_frac < 1 and rotor_tau_s >= 0")

    @property
    def rotor_thrust_max_n(self) -> float:
        """One rotor's thrust at ``w_max``."""
        return 0.25 * self.thrust_max_n

    @property
    def thrust_min_n(self) -> float:
        """The collective thrust with every rotor at ``w_min``."""
        return self.idle_frac * self.idle_frac * self.thrust_max_n

    def torque_max_nm(self) -> Vec3:
        """The largest torque about each axis, from the geometry: two rotors at ``w_max``,
        the two opposite at ``w_min``."""
        span = 0.5 * self.thrust_max_n * (1.0 - self.idle_frac * self.idle_frac)
        a = self.arm_m / SQRT2
        return (a * span, a * span, self.yaw_torque_per_thrust_m * span)

    def mix(self, thrust_n: float, torque_nm: Vec3) -> tuple[float, float, float, float]:
        """Per-rotor thrusts (N) giving exactly ``thrust_n`` and ``torque_nm`` (before any
        saturation)."""
        q = 0.25 * thrust_n
        a4 = 4.0 * self.arm_m / SQRT2
        rx, ry = torque_nm[0] / a4, torque_nm[1] / a4
        rz = torque_nm[2] / (4.0 * self.yaw_torque_per_thrust_m)
        return (q - rx + ry + rz, q + rx - ry + rz, q + rx + ry - rz, q - rx - ry - rz)

    def wrench(self, thrusts: tuple[float, ...] | list[float]) -> tuple[float, Vec3]:
        """Collective thrust (N) and torques (N m) of per-rotor thrusts."""
        t1, t2, t3, t4 = thrusts
        a = self.arm_m / SQRT2
        c = self.yaw_torque_per_thrust_m
        return (t1 + t2 + t3 + t4,
                (a * (-t1 + t2 + t3 - t4), a * (t1 - t2 + t3 - t4), c * (t1 + t2 - t3 - t4)))

    def speed_command(self, thrust_n: float, torque_nm: Vec3) -> tuple[list[float], bool]:
        """Normalised speed commands ``w_cmd / w_max`` and whether any rotor saturated."""
        tr = self.rotor_thrust_max_n
        lo = self.idle_frac
        t_lo = lo * lo * tr
        out = []
        sat = False
        for ti in self.mix(thrust_n, torque_nm):
            if ti >= tr:
                out.append(1.0)
                sat = sat or ti > tr
            elif ti <= t_lo:
                out.append(lo)
                sat = sat or ti < t_lo
            else:
                out.append(math.sqrt(ti / tr))
        return out, sat


@dataclass(slots=True)
class Rotors:
    """The four rotors' speeds (normalised, ``w / w_max``), stepped with the command held."""

    params: RotorParams
    u: list[float] = field(default_factory=list)
    saturated_steps: int = 0
    _dt: float = field(default=-1.0, repr=False)
    _e: float = field(default=0.0, repr=False)
    _w1: float = field(default=0.0, repr=False)
    _w2: float = field(default=0.0, repr=False)

    def __post_init__(self) -> None:
        if not self.u:
            self.u = [self.params.idle_frac] * 4  # at rest: idle

    def trim(self, thrust_n: float, torque_nm: Vec3) -> None:
        """Start at the steady state of this command."""
        self.u = self.params.speed_command(thrust_n, torque_nm)[0]

    def thrusts(self) -> list[float]:
        """Each rotor's thrust now (N)."""
        tr = self.params.rotor_thrust_max_n
        return [tr * ui * ui for ui in self.u]

    def step(self, thrust_n: float, torque_nm: Vec3, dt_s: float) -> tuple[float, Vec3]:
        """Advance the speeds by ``dt_s`` towards the command; return the mean collective
        thrust and torques over the step."""
        p = self.params
        uc, sat = p.speed_command(thrust_n, torque_nm)
        if sat:
            self.saturated_steps += 1
        tr = p.rotor_thrust_max_n
        tau = p.rotor_tau_s
        if tau <= 0.0:
            self.u = uc
            return p.wrench([tr * c * c for c in uc])
        if dt_s != self._dt:
            self._dt = dt_s
            self._e = math.exp(-dt_s / tau)
            self._w1 = tau / dt_s * (1.0 - self._e)  # mean of e^(-s/tau) over the step
            self._w2 = 0.5 * tau / dt_s * (1.0 - self._e * self._e)  # mean of e^(-2s/tau)
        e, w1, w2 = self._e, self._w1, self._w2
        mean = []
        u = self.u
        for i in (0, 1, 2, 3):
            c = uc[i]
            d = u[i] - c
            mean.append(tr * (c * c + 2.0 * c * d * w1 + d * d * w2))  # exact mean of T_i
            u[i] = c + d * e
        return p.wrench(mean)


@dataclass(slots=True)
class DelayLine:
    """A pure transport delay of ``delay_s`` on (thrust, torque) commands."""

    delay_s: float
    out: tuple[float, Vec3] = (0.0, (0.0, 0.0, 0.0))
    _queue: deque[tuple[float, float, Vec3]] = field(default_factory=deque, repr=False)

    def push(self, t_s: float, thrust_n: float, torque_nm: Vec3) -> tuple[float, Vec3]:
        """The command given at ``t_s``; returns the command acting at ``t_s``."""
        q = self._queue
        q.append((t_s + self.delay_s, thrust_n, torque_nm))
        while q and q[0][0] <= t_s + 1e-9:
            _, th, tq = q.popleft()
            self.out = (th, tq)
        return self.out

    def fill(self, thrust_n: float, torque_nm: Vec3) -> None:
        """Hold this command until the first delayed one arrives (a trimmed start)."""
        self._queue.clear()
        self.out = (thrust_n, torque_nm)


def sag_factor(t_s: float, frac: float, over_s: float) -> float:
    """Battery sag: the fraction of its thrust a rotor still gives at ``t_s``."""
    return 1.0 - frac * min(max(t_s, 0.0) / over_s, 1.0)


def drag_accel(rot: tuple[float, ...], vel: tuple[float, ...], drag: Vec3,
               mass_kg: float) -> Vec3:
    """NED acceleration of the rotor drag ``F_body = -diag(drag) R^T v`` (``rot`` row-major,
    body to NED)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
    vx, vy, vz = vel
    k = -1.0 / mass_kg
    fx = k * drag[0] * (r00 * vx + r10 * vy + r20 * vz)
    fy = k * drag[1] * (r01 * vx + r11 * vy + r21 * vz)
    fz = k * drag[2] * (r02 * vx + r12 * vy + r22 * vz)
    return (r00 * fx + r01 * fy + r02 * fz, r10 * fx + r11 * fy + r12 * fz,
            r20 * fx + r21 * fy + r22 * fz)
