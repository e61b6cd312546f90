"""MAVLink messages <-> the core's typed records.

Frames: MAVLink's LOCAL_NED and BODY_FRD are the paper's frames, so positions,
quaternions and body rates pass through unchanged. ODOMETRY carries its
velocity in ``child_frame_id``; a BODY_FRD velocity is rotated to NED here
(the one place the link changes a frame).
"""

from __future__ import annotations

import math
from typing import Any

from offboard.geometry import quat_to_rot
from offboard.link.connection import mavlink
from offboard.thrustcurve import ThrustCurve
from offboard.types import TorqueCommand, VehicleState


def odometry_to_state(m: Any) -> VehicleState | None:
    """ODOMETRY -> VehicleState (t_s from ``time_usec``); None if unusable."""
    q = m.q
    # One test for all 14 fields: a NaN or infinity anywhere makes the sum non-finite, and
    # the fields are float32 on the wire, so finite ones cannot overflow the float64 sum.
    if not math.isfinite(m.x + m.y + m.z + q[0] + q[1] + q[2] + q[3] + m.vx + m.vy + m.vz
                         + m.rollspeed + m.pitchspeed + m.yawspeed):
        return None
    if m.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD):
        return None
    try:
        r = quat_to_rot(tuple(q))
    except ValueError:
        return None
    if m.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        vb = (m.vx, m.vy, m.vz)
        vel = (r[0] * vb[0] + r[1] * vb[1] + r[2] * vb[2],
               r[3] * vb[0] + r[4] * vb[1] + r[5] * vb[2],
               r[6] * vb[0] + r[7] * vb[1] + r[8] * vb[2])
    else:
        vel = (m.vx, m.vy, m.vz)
    return VehicleState(m.time_usec * 1e-6, (m.x, m.y, m.z), vel, r,
                        (m.rollspeed, m.pitchspeed, m.yawspeed))


MAX_PAIR_SKEW_S = 0.003  # ATTITUDE_QUATERNION and LOCAL_POSITION_NED of one state


class StatePairer:
    """The vehicle state from ATTITUDE_QUATERNION (attitude, FRD body rates) and
    LOCAL_POSITION_NED (NED position and velocity), for autopilots without ODOMETRY
    (ArduCopter). A state is made when the second of a pair arrives whose ``time_boot_ms``
    lie within :data:`MAX_PAIR_SKEW_S` of each other, stamped with the later one; each
    message is used once. ``skewed`` counts messages dropped for an unmatched time, and
    ``invalid`` those with a non-finite field or a bad quaternion."""

    def __init__(self) -> None:
        self._att: Any = None
        self._pos: Any = None
        self.skewed = 0
        self.invalid = 0

    def add(self, m: Any) -> VehicleState | None:
        """Take one ATTITUDE_QUATERNION or LOCAL_POSITION_NED; the state when a pair is whole."""
        if m.get_type() == "ATTITUDE_QUATERNION":
            if self._att is not None:
                self.skewed += 1  # its partner never came
            self._att = m
        else:
            if self._pos is not None:
                self.skewed += 1
            self._pos = m
        a, p = self._att, self._pos
        if a is None or p is None:
            return None
        dt = (a.time_boot_ms - p.time_boot_ms) * 1e-3
        if abs(dt) > MAX_PAIR_SKEW_S:  # keep the newer one, wait for its partner
            if dt > 0:
                self._pos = None
            else:
                self._att = None
            self.skewed += 1
            return None
        self._att = self._pos = None
        q = (a.q1, a.q2, a.q3, a.q4)
        if not math.isfinite(p.x + p.y + p.z + p.vx + p.vy + p.vz + sum(q) + a.rollspeed
                             + a.pitchspeed + a.yawspeed):
            self.invalid += 1
            return None
        try:
            r = quat_to_rot(q)
        except ValueError:
            self.invalid += 1
            return None
        t = max(a.time_boot_ms, p.time_boot_ms) * 1e-3
        return VehicleState(t, (p.x, p.y, p.z), (p.vx, p.vy, p.vz), r,
                            (a.rollspeed, a.pitchspeed, a.yawspeed))


def actuator_setpoint(mav: Any, cmd: TorqueCommand, curve: ThrustCurve,
                      torque_max_nm: tuple[float, float, float], stamp_us: int,
                      target: tuple[int, int]) -> tuple[Any, bool, bool]:
    """SET_ACTUATOR_CONTROL_TARGET group 0: torques normalized by their maxima, thrust 0..1.

    Returns the message and whether the thrust, and any torque, had to be clipped.
    """
    u, clipped = curve.to_normalized(cmd.thrust_n)
    tq = []
    tq_clipped = False
    for t, tm in zip(cmd.torque_frd_nm, torque_max_nm):
        x = t / tm
        if x > 1.0 or x < -1.0:
            tq_clipped = True
            x = 1.0 if x > 1.0 else -1.0
        tq.append(x)
    controls = [tq[0], tq[1], tq[2], u, 0.0, 0.0, 0.0, 0.0]
    msg = mav.set_actuator_control_target_encode(stamp_us, 0, target[0], target[1], controls)
    return msg, clipped, tq_clipped


from offboard.link.fastcodec import FAST_ODOMETRY, FastOdometry, decode_odometry  # noqa: E402

__all__ = ["FAST_ODOMETRY", "FastOdometry", "StatePairer", "actuator_setpoint",
           "decode_odometry", "odometry_to_state"]
