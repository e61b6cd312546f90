"""The safety monitor: the first limit a state breaks."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from offboard.geometry import tilt_rad
from offboard.types import VehicleState

if TYPE_CHECKING:
    from offboard.config import SafetyConfig

def check_safety(safety: SafetyConfig, state: VehicleState) -> str | None:
    """The first limit ``state`` breaks (tilt, speed, body rate, geofence), or None.

    The state timeout is the state machine's own job (it sees the receive times).
    """
    tilt = math.degrees(tilt_rad(state.rot_body_to_ned))
    if tilt > safety.max_tilt_deg:
        return f"tilt {tilt:.1f} deg > safety.max_tilt_deg = {safety.max_tilt_deg:g}"
    v = math.hypot(*state.vel_ned_m_s)
    if v > safety.max_speed_m_s:
        return f"speed {v:.2f} m/s > safety.max_speed_m_s = {safety.max_speed_m_s:g}"
    w = math.hypot(*state.omega_frd_rad_s)
    if w > safety.max_rate_rad_s:
        return f"body rate {w:.2f} rad/s > safety.max_rate_rad_s = {safety.max_rate_rad_s:g}"
    return safety.geofence.violation(state.pos_ned_m)
