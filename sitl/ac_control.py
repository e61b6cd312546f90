"""ArduCopter's attitude target and motor spool, as the SITL's ArduCopter dialect flies them.

Pure: state in, state out. From ArduPilot (AC 4.8 read; 4.5 works the same way, with
centidegree units), as ``docs/autopilot-conformance.md`` quotes:

* :class:`AcAttitude` is ``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``:
  ``input_rate_bf_roll_pitch_yaw_rads`` shapes each body rate with
  ``attitude_command_model`` (``shape_angle_vel_accel``: acceleration limit ATC_ACC_*_MAX,
  jerk limit accel / tc, tc ACRO_RP_RATE_TC / PILOT_Y_RATE_TC or 10 loop periods when 0)
  and ``update_attitude_target`` rotates the **attitude target** by the shaped rates every
  loop; ``input_quaternion`` shapes the error to a desired quaternion with ATC_INPUT_TC and
  integrates the message's rates into it; ``attitude_controller_run_quat`` turns the error
  between target and vehicle into body rates (``update_ang_vel_target_from_att_error``,
  ``sqrt_controller`` with ATC_ANG_*_P) plus the target's rates as feed-forward. With
  ATC_RATE_FF_ENAB 0 the target is rotated by the raw rates, with no feed-forward. Rates
  the vehicle cannot follow (on the ground) build up an attitude error.
* :class:`AcMotors` is ``libraries/AP_Motors/AP_MotorsMulticopter.cpp: output_logic`` with
  the arming delay of ``ArduCopter/motors.cpp`` (ARMING_DELAY_SEC 2 s without motor
  interlock): SHUT_DOWN, GROUND_IDLE (spin ramps at 1 / MOT_SPOOL_TIME), SPOOLING_UP (the
  throttle ceiling ramps at the same rate), THROTTLE_UNLIMITED, SPOOLING_DOWN. No thrust
  before SPOOLING_UP.

Simplifications: the thrust/heading split of ``thrust_heading_rotation_angles`` is one
rotation vector (the same for small errors), no ATC_RATE_*_MAX limits (default 0: none),
no landed gain reduction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from offboard.types import Vec3
from sitl.autopilot import q_from_axis_angle, q_mul, q_to_axis_angle

Quat = tuple[float, float, float, float]
LOOP_DT_S = 1.0 / 400.0  # SCHED_LOOP_RATE 400: a time constant of 0 means 10 loop periods
ARMING_DELAY_S = 2.0  # ArduCopter/config.h ARMING_DELAY_SEC
MIN_SPOOL_TIME_S = 0.05  # output_logic's minimum_spool_time
# AC_AttitudeControl.h: the angle controller's acceleration limits (rad/s^2)
RP_CTRL_ACC = (math.radians(40.0), math.radians(720.0))
Y_CTRL_ACC = (math.radians(10.0), math.radians(120.0))
SHUT_DOWN, GROUND_IDLE, SPOOLING_UP, UNLIMITED, SPOOLING_DOWN = range(5)


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """AP_Math/control.cpp sqrt_controller: linear near zero, square root beyond."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        lin = second_ord_lim / (p * p)
        if error > lin:
            rate = math.sqrt(2.0 * second_ord_lim * (error - lin / 2.0))
        elif error < -lin:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - lin / 2.0))
        else:
            rate = error * p
    if dt > 0.0:
        lim = abs(error) / dt
        rate = max(-lim, min(lim, rate))
    return rate


def command_model(error: float, desired_vel: float, vel: float, accel: float,
                  accel_max: float, tc: float, dt: float) -> tuple[float, float]:
    """attitude_command_model -> shape_angle_vel_accel (no rate limit): the new
    (target rate, target acceleration) of one axis."""
    if accel_max <= 0.0:
        accel_max = math.radians(1800.0)
    if tc <= 0.0:
        tc = 10.0 * LOOP_DT_S
    jerk = accel_max / tc
    # shape_pos_vel_accel: velocity demand from the angle error (gain jerk / accel = 1 / tc;
    # its sqrt_controller_accel term left out), plus the desired rate
    vel_sp = sqrt_controller(error, 1.0 / tc, accel_max, dt) + desired_vel
    # shape_vel_accel: acceleration from the velocity error, limited; then jerk-limited
    a = sqrt_controller(vel_sp - vel, 1.0 / tc, jerk, dt)
    a = max(-accel_max, min(accel_max, a))
    step = jerk * dt
    accel += max(-step, min(step, a - accel))
    return vel + accel * dt, accel


def rotate(q: Quat, v: Vec3) -> Vec3:
    """``q v q^-1`` (the vector in the frame ``q`` maps to)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def norm(q: Quat) -> Quat:
    n = math.sqrt(sum(c * c for c in q)) or 1.0
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def yaw_of_q(q: Quat) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def level_q(yaw: float) -> Quat:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


@dataclass
class AcAttitude:
    """The attitude target and its shaped rates (module docstring)."""

    acc_max: Vec3 = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))
    ang_p: Vec3 = (4.5, 4.5, 4.5)
    input_tc: float = 0.15
    rate_rp_tc: float = 0.0
    rate_y_tc: float = 0.0
    ff_enabled: bool = True
    target: Quat = (1.0, 0.0, 0.0, 0.0)
    ang_vel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    ang_accel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def relax(self, q_body: Quat, gyro: Sequence[float]) -> None:
        """relax_attitude_controllers: the target is the vehicle, its rates the gyro."""
        self.target = norm(q_body)
        self.ang_vel = list(gyro)
        self.ang_accel = [0.0, 0.0, 0.0]

    def _update_target(self, dt: float) -> None:
        """update_attitude_target: rotate the target by its rates."""
        rot = q_from_axis_angle((self.ang_vel[0] * dt, self.ang_vel[1] * dt,
                                 self.ang_vel[2] * dt))
        self.target = norm(q_mul(self.target, rot))

    def _tcs(self) -> tuple[float, float, float]:
        return (self.rate_rp_tc, self.rate_rp_tc, self.rate_y_tc)

    def input_rate_bf(self, rates: Vec3, dt: float) -> None:
        """input_rate_bf_roll_pitch_yaw_rads."""
        self._update_target(dt)
        if self.ff_enabled:
            tcs = self._tcs()
            for i in range(3):
                self.ang_vel[i], self.ang_accel[i] = command_model(
                    0.0, rates[i], self.ang_vel[i], self.ang_accel[i], self.acc_max[i],
                    tcs[i], dt)
        else:
            self.target = norm(q_mul(self.target, q_from_axis_angle(
                (rates[0] * dt, rates[1] * dt, rates[2] * dt))))
            self.ang_vel = [0.0, 0.0, 0.0]
            self.ang_accel = [0.0, 0.0, 0.0]

    def input_quaternion(self, q_des: Quat, rates: Vec3, dt: float) -> Quat:
        """input_quaternion: shape toward ``q_des``; returns ``q_des`` advanced by the
        message's rates (ArduCopter keeps the integrated one until the next message)."""
        self._update_target(dt)
        q_des = norm(q_des)
        if self.ff_enabled:
            err = q_to_axis_angle(q_mul(conj(self.target), q_des))
            tcs = (self.input_tc, self.input_tc, self.rate_y_tc)
            for i in range(3):
                e = math.remainder(err[i], 2.0 * math.pi)
                self.ang_vel[i], self.ang_accel[i] = command_model(
                    e, 0.0, self.ang_vel[i], self.ang_accel[i], self.acc_max[i], tcs[i], dt)
        else:
            self.target = q_des
            self.ang_vel = list(rotate(q_des, rates))
        v = rotate(q_des, rates)
        return norm(q_mul(q_des, q_from_axis_angle((v[0] * dt, v[1] * dt, v[2] * dt))))

    def rate_setpoint(self, q_body: Quat, dt: float) -> Vec3:
        """attitude_controller_run_quat: body rates from the error, plus feed-forward."""
        q_body = norm(q_body)
        to_body = q_mul(conj(q_body), self.target)
        err = q_to_axis_angle(to_body)
        out = []
        for i in range(3):
            lo, hi = RP_CTRL_ACC if i < 2 else Y_CTRL_ACC
            lim = min(max(self.acc_max[i] / 2.0, lo), hi) if self.acc_max[i] > 0 else 0.0
            out.append(sqrt_controller(err[i], self.ang_p[i], lim, dt))
        ff = rotate(to_body, tuple(self.ang_vel))  # type: ignore[arg-type]
        return (out[0] + ff[0], out[1] + ff[1], out[2] + ff[2])


@dataclass
class AcMotors:
    """The spool state machine (module docstring)."""

    spool_time_s: float = 0.5
    spin_arm: float = 0.10
    spin_min: float = 0.15
    state: int = SHUT_DOWN
    spin_ratio: float = 0.0
    thrust_max: float = 0.0  # the throttle ceiling while spooling
    armed_for_s: float = 0.0

    def arm(self) -> None:
        self.state, self.spin_ratio, self.thrust_max, self.armed_for_s = SHUT_DOWN, 0.0, 0.0, 0.0

    def update(self, armed: bool, want_unlimited: bool, throttle: float, dt: float,
               spool: bool = True) -> None:
        """One step of output_logic (desired THROTTLE_UNLIMITED or GROUND_IDLE); without
        ``spool`` the motors are at once where they are asked to be."""
        if not spool:
            self.state = UNLIMITED if armed and want_unlimited else (
                GROUND_IDLE if armed else SHUT_DOWN)
            self.thrust_max = 1.0 if self.state == UNLIMITED else 0.0
            return
        t_spool = max(self.spool_time_s, MIN_SPOOL_TIME_S)
        step = dt / t_spool
        self.armed_for_s = self.armed_for_s + dt if armed else 0.0
        if not armed or self.armed_for_s < ARMING_DELAY_S:  # no interlock yet
            self.state, self.spin_ratio, self.thrust_max = SHUT_DOWN, 0.0, 0.0
            return
        st = self.state
        idle = self.spin_arm / self.spin_min if self.spin_min > 0 else 0.0
        if st == SHUT_DOWN:
            self.state = GROUND_IDLE
        elif st == GROUND_IDLE:
            self.thrust_max = 0.0
            if want_unlimited:
                self.spin_ratio += step
                if self.spin_ratio >= 1.0:
                    self.spin_ratio = 1.0
                    self.state = SPOOLING_UP
            else:
                self.spin_ratio += max(-step, min(step, idle - self.spin_ratio))
        elif st == SPOOLING_UP:
            if not want_unlimited:
                self.state = SPOOLING_DOWN
                return
            self.thrust_max += step
            if self.thrust_max >= min(throttle, 1.0):
                self.thrust_max = 1.0
                self.state = UNLIMITED
        elif st == UNLIMITED:
            if not want_unlimited:
                self.state = SPOOLING_DOWN
        elif st == SPOOLING_DOWN:
            if want_unlimited:
                self.state = SPOOLING_UP
                return
            self.thrust_max -= step
            if self.thrust_max <= 0.0:
                self.thrust_max = 0.0
                self.state = GROUND_IDLE

    def limit(self, throttle: float) -> float:
        """The throttle the motors give (0 before SPOOLING_UP, then the ceiling)."""
        if self.state in (SHUT_DOWN, GROUND_IDLE):
            return 0.0
        if self.state == UNLIMITED:
            return throttle
        return min(throttle, self.thrust_max)

    @property
    def has_authority(self) -> bool:
        """Attitude authority: limits are off from SPOOLING_UP on."""
        return self.state not in (SHUT_DOWN, GROUND_IDLE)
