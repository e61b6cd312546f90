"""Rotations and frame conversions: the one place frames change.

``R`` is body (FRD) to inertial (NED), row-major 9-tuple. Quaternions are
``(w, x, y, z)`` Hamilton, body to NED, as MAVLink's ATTITUDE_QUATERNION.
"""

from __future__ import annotations

import math

from offboard.types import Mat3, Vec3


def quat_to_rot(q: tuple[float, float, float, float]) -> Mat3:
    """Unit quaternion (w, x, y, z) -> R (normalises the input)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"invalid quaternion {q}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )


def rot_to_quat(r: Mat3) -> tuple[float, float, float, float]:
    """R -> unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


def euler_to_rot(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Mat3:
    """ZYX (yaw, pitch, roll) Euler angles -> R, the aerospace convention."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    )


def rot_to_euler(r: Mat3) -> Vec3:
    """R -> (roll, pitch, yaw) in rad, ZYX."""
    pitch = -math.asin(max(-1.0, min(1.0, r[6])))
    return (math.atan2(r[7], r[8]), pitch, yaw_of(r))


def yaw_of(r: Mat3) -> float:
    """Heading (ZYX yaw) of R in rad: ``atan2(R10, R00)``."""
    return math.atan2(r[3], r[0])


def tilt_rad(r: Mat3) -> float:
    """Angle between body z and NED z."""
    return math.acos(max(-1.0, min(1.0, r[8])))
