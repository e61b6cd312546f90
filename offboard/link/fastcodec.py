"""A fast decoder for the app's state message (ODOMETRY), with pymavlink's interface.

The state message arrives every tick; pymavlink's generic decoder costs ~40 us for it.
This decodes the common case (one unsigned MAVLink 2 ODOMETRY frame per datagram, good
CRC) in ~6 us; anything else goes through pymavlink as before.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

try:  # pymavlink depends on fastcrc; without it the fast path is off
    from fastcrc.crc16 import mcrf4xx as _crc16
except ImportError:  # pragma: no cover
    _crc16 = None

_ODO = mavlink.MAVLink_odometry_message
_ODO_UNPACK = _ODO.unpacker.unpack
_ODO_SIZE = _ODO.unpacker.size
_ODO_CRC_EXTRA = bytes([_ODO.crc_extra])
FAST_ODOMETRY = _crc16 is not None


class FastOdometry:
    """The fields of ODOMETRY the app reads, with pymavlink's message interface."""

    __slots__ = ("_buf", "_comp", "_sys", "child_frame_id", "frame_id", "pitchspeed", "q",
                 "rollspeed", "time_usec", "vx", "vy", "vz", "x", "y", "yawspeed", "z")

    def get_type(self) -> str:
        """``ODOMETRY``."""
        return "ODOMETRY"

    def get_srcSystem(self) -> int:
        """Sender's system id."""
        return self._sys

    def get_srcComponent(self) -> int:
        """Sender's component id."""
        return self._comp

    def get_msgbuf(self) -> bytes:
        """The raw frame (for the tlog)."""
        return self._buf


def decode_odometry(data: bytes) -> FastOdometry | None:
    """One datagram holding exactly one unsigned MAVLink 2 ODOMETRY with a good CRC, or None.

    Same rules as pymavlink's parser: a payload trimmed of trailing zeros is padded back.
    """
    n = len(data)
    if (n < 12 or data[0] != 0xFD or n != data[1] + 12 or data[2] != 0 or data[7] != 0x4B
            or data[8] != 0x01 or data[9] != 0x00):
        return None
    if _crc16(data[1:-2] + _ODO_CRC_EXTRA, 0xFFFF) != data[-2] | (data[-1] << 8):
        return None
    payload = data[10:-2]
    if len(payload) < _ODO_SIZE:
        payload += bytes(_ODO_SIZE - len(payload))
    f = _ODO_UNPACK(payload[:_ODO_SIZE])
    m = FastOdometry()
    m.time_usec, m.x, m.y, m.z = f[0], f[1], f[2], f[3]
    m.q = (f[4], f[5], f[6], f[7])
    m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed = f[8:14]
    m.frame_id, m.child_frame_id = f[56], f[57]
    m._sys, m._comp, m._buf = data[5], data[6], bytes(data)
    return m
