"""What the SITL streams, dialect by dialect: default rates, the lockstep state, the
geodetic frame, sensor health, text chunks. Pure tables and arithmetic for
:mod:`sitl.server` (which packs the messages).

* **Default rates.** PX4 (``Mavlink::configure_streams_to_default``, onboard link, with
  this SITL's own ODOMETRY 50 Hz as before): the vehicle state, HOME_POSITION 0.5 Hz,
  GLOBAL_POSITION_INT 50 Hz, GPS_RAW_INT 8 Hz (measured on SIH). ArduCopter
  (``AP_MAV_DEFAULT_STREAM_RATE_*`` = 0 for copter): nothing but HEARTBEAT until asked,
  and HOME_POSITION once; it has **no ODOMETRY** (no ap_message: SET_MESSAGE_INTERVAL is
  DENIED with "No ap_message for mavlink id (331)", ``GCS_MAVLINK::set_message_interval``).
* **The state** a lockstep SITL publishes and waits an answer for (the app reads the same,
  ``offboard.link.protocol.STATE_MESSAGES``): ODOMETRY on PX4; on ArduCopter
  LOCAL_POSITION_NED then ATTITUDE_QUATERNION in the same physics step (one time_boot_ms),
  at the ATTITUDE_QUATERNION interval.
* **Geodetic**: NED from the home location on a flat earth (WGS-84 radii at home), PX4
  SIH's home (SIH_LOC_LAT0/LON0/H0) or ArduPilot's SITL ``--home`` of real-sitl.md.
* **SYS_STATUS**: present = enabled = healthy for gyro, accel, mag, baro, GPS, rate
  control and motors, and MAV_SYS_STATUS_PREARM_CHECK in health (as PX4 main sends it), so
  MAVSDK's ``health_all_ok`` and ``is_armable`` hold (``TelemetryImpl::process_sys_status``).
* **STATUSTEXT** (``MavlinkStreamStatustext::send``): up to 127 characters in 50-character
  chunks, one ``id`` per text, ``chunk_seq`` 0, 1, ...
"""

from __future__ import annotations

import math
from typing import Any

# Default stream rates (Hz; None: off until asked). SET_MESSAGE_INTERVAL changes them.
PX4_RATES_HZ: dict[str, float | None] = {
    "ODOMETRY": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 30.0,
    "ATTITUDE_QUATERNION": 50.0,
    "HIGHRES_IMU": 50.0,
    "ATTITUDE_TARGET": 10.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYSTEM_TIME": 1.0,
    "HEARTBEAT": 1.0,
    "GLOBAL_POSITION_INT": 50.0,
    "GPS_RAW_INT": 8.0,
    "HOME_POSITION": 0.5,
}
ARDUPILOT_RATES_HZ: dict[str, float | None] = {
    name: (1.0 if name == "HEARTBEAT" else None) for name in PX4_RATES_HZ
    if name != "ODOMETRY"}
# A rate SET_MESSAGE_INTERVAL's 0 ("default") restores where the default is off.
FALLBACK_HZ = 50.0
STATE_STREAMS: dict[str, tuple[str, ...]] = {
    "px4": ("ODOMETRY",),
    # the clock stream first; it is sent last, so ATTITUDE_QUATERNION completes the pair
    "ardupilot": ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"),
}
SENT_ONCE: dict[str, tuple[str, ...]] = {"px4": (), "ardupilot": ("HOME_POSITION",)}
# AP_Scheduler at 400 Hz: an interval below loop_period / 800 ms is DENIED (4.7+), capped
# (4.5): GCS_MAVLINK::cap_message_interval
ARDUPILOT_MIN_INTERVAL_MS = 3

HOMES: dict[str, tuple[float, float, float]] = {
    "px4": (47.397742, 8.545594, 489.4),  # sih_params.c SIH_LOC_LAT0 / LON0 / H0
    "ardupilot": (-35.363261, 149.165230, 584.0),  # docs/real-sitl.md --home
}
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3

GPS_FIX_3D, GPS_SATELLITES = 3, 16  # GPS_RAW_INT: a 3D fix (MAVSDK wants >= 3, >= 8)
GPS_EPH_CM = 70  # HDOP 0.7
TEXT_CHUNK = 50
GCS_HEARTBEAT_TIMEOUT_S = 2.5  # mavlink_receiver.cpp HEARTBEAT_TIMEOUT_US (PX4)
TEXT_STALE_S = 5.0  # STATUSTEXT.hpp: a text older than this is not sent
MAV_TYPE_GCS = 6


def default_rates(dialect: str) -> dict[str, float | None]:
    """The dialect's default rates (a fresh copy)."""
    return dict(PX4_RATES_HZ if dialect == "px4" else ARDUPILOT_RATES_HZ)


def home_lla(cfg: Any) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of home: the plant's ``autopilot.home_lla`` or the
    dialect's SITL home."""
    return cfg.home_lla if cfg.home_lla is not None else HOMES[cfg.dialect]


def ned_to_lla(home: tuple[float, float, float], ned: tuple[float, ...]
               ) -> tuple[float, float, float]:
    """Flat-earth NED (m, from home) to (lat, lon, alt AMSL)."""
    lat0, lon0, alt0 = home
    s = math.sin(math.radians(lat0))
    d = 1.0 - WGS84_E2 * s * s
    r_n = WGS84_A * (1.0 - WGS84_E2) / d ** 1.5  # meridian radius
    r_e = WGS84_A / math.sqrt(d)  # prime vertical radius
    lat = lat0 + math.degrees(ned[0] / r_n)
    lon = lon0 + math.degrees(ned[1] / (r_e * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - ned[2]


def text_chunks(text: str) -> list[bytes]:
    """A text (at most 127 characters) in 50-character chunks."""
    raw = text.encode("utf-8", "replace")[:127]
    return [raw[i:i + TEXT_CHUNK] for i in range(0, max(len(raw), 1), TEXT_CHUNK)]
