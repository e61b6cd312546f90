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

# SET_ATTITUDE_TARGET type_mask: attitude ignored, body rates used, thrust used
RATES_ONLY_MASK = 128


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
        r = quat_to_rot(tuple(q))  # type: ignore[arg-type]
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

__all__ = ["FAST_ODOMETRY", "FastOdometry", "actuator_setpoint", "decode_odometry",
           "odometry_to_state"]
