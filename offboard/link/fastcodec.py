"""Fast codecs for the two messages of every tick, byte for byte what pymavlink does.

* The state message (ODOMETRY) arrives every tick; pymavlink's generic decoder costs
  ~40 us for it. :func:`decode_odometry` takes the common case (one unsigned MAVLink 2
  ODOMETRY frame per datagram, good CRC) in ~6 us; anything else goes through pymavlink.
* The setpoint (SET_ATTITUDE_TARGET) leaves every tick; :func:`encode_attitude_target`
  packs the unsigned MAVLink 2 frame pymavlink would, without its per-message objects.
  With signing the app uses pymavlink's path.
"""

from __future__ import annotations

import os
import struct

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
FAST_ENCODE = _crc16 is not None

_SAT = mavlink.MAVLink_set_attitude_target_message
_SAT_PACK = _SAT.unpacker.pack
_SAT_CRC_EXTRA = bytes([_SAT.crc_extra])
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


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


def pack_frame(seq: int, sysid: int, compid: int, msg_id: int, crc_extra: bytes,
               payload: bytes) -> bytes:
    """An unsigned MAVLink 2 frame around ``payload`` as pymavlink packs it: trailing zero
    bytes of the payload dropped (one kept), then the header, and the CRC with
    ``crc_extra``."""
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    frame = _HEADER.pack(253, plen, 0, 0, seq, sysid, compid, msg_id & 0xFFFF,
                         msg_id >> 16) + payload[:plen]
    return frame + _CRC.pack(_crc16(frame[1:] + crc_extra, 0xFFFF))


def encode_attitude_target(seq: int, sysid: int, compid: int, time_boot_ms: int,
                           target_system: int, target_component: int, type_mask: int,
                           q: tuple[float, float, float, float], roll_rate: float,
                           pitch_rate: float, yaw_rate: float, thrust: float) -> bytes:
    """The unsigned MAVLink 2 SET_ATTITUDE_TARGET frame that pymavlink packs for these
    fields, with sequence number ``seq`` (the caller advances it)."""
    payload = _SAT_PACK(time_boot_ms, q[0], q[1], q[2], q[3], roll_rate, pitch_rate, yaw_rate,
                        thrust, target_system, target_component, type_mask)
    return pack_frame(seq, sysid, compid, 82, _SAT_CRC_EXTRA, payload)
