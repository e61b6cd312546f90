"""Fast codecs for the two messages of every tick, byte for byte what pymavlink does.

Both ends of the lockstep exchange use this one module: the state (ODOMETRY) goes from
the autopilot to the app, the setpoint (SET_ATTITUDE_TARGET) back.

* :func:`decode_odometry` (app) takes the common case (one unsigned MAVLink 2 ODOMETRY
  frame per datagram, good CRC) in ~6 us where pymavlink's generic decoder costs ~40 us;
  anything else goes through pymavlink.
* :func:`encode_attitude_target` (app) packs the unsigned MAVLink 2 frame pymavlink
  would, without its per-message objects.
* :func:`encode_odometry` (SITL) packs the ODOMETRY frame the SITL sends.
* :func:`decode_attitude_target` (SITL) takes one unsigned SET_ATTITUDE_TARGET frame per
  datagram, as :func:`decode_odometry` does ODOMETRY.

The encoders share :func:`pack_frame`, the decoders :func:`fields_decoder` (header,
length and CRC checks as pymavlink's parser makes them). With signing both ends use
pymavlink's path; without ``fastcrc`` (which pymavlink depends on) the fast paths are off
(:data:`FAST_CODECS`).
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

try:  # pymavlink depends on fastcrc; without it the fast path is off
    from fastcrc.crc16 import mcrf4xx as _crc16
except ImportError:  # pragma: no cover
    # typed as the CRC function: every use is behind FAST_CODECS
    _crc16 = None  # type: ignore[assignment, unused-ignore]

FAST_CODECS = _crc16 is not None  # every codec below needs the CRC
FAST_ODOMETRY = FAST_CODECS
FAST_ENCODE = FAST_CODECS

MAGIC_V2 = 0xFD  # MAVLink 2 start byte
HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
FRAME_OVERHEAD = HEADER_LEN + 2  # header and CRC of an unsigned frame
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")

_ODO = mavlink.MAVLink_odometry_message
ODOMETRY_ID: int = _ODO.id
_ODO_PACK = _ODO.unpacker.pack
_ODO_CRC_EXTRA = bytes([_ODO.crc_extra])
_NAN42 = (math.nan,) * 42  # ODOMETRY's pose and velocity covariances: unknown
# The ODOMETRY the SITL sends: pose in LOCAL_NED, velocity and rates in BODY_FRD, a NAIVE
# estimator at quality 100 (:func:`encode_odometry`, and pymavlink's path alike).
ODOMETRY_FRAME: int = mavlink.MAV_FRAME_LOCAL_NED
ODOMETRY_CHILD_FRAME: int = mavlink.MAV_FRAME_BODY_FRD
ODOMETRY_ESTIMATOR: int = mavlink.MAV_ESTIMATOR_TYPE_NAIVE
ODOMETRY_QUALITY = 100

_SAT = mavlink.MAVLink_set_attitude_target_message
SET_ATTITUDE_TARGET_ID: int = _SAT.id
_SAT_PACK = _SAT.unpacker.pack
_SAT_CRC_EXTRA = bytes([_SAT.crc_extra])


class FastOdometry:
    """The fields of ODOMETRY the app reads, with pymavlink's message interface."""

    __slots__ = ("_buf", "_comp", "_sys", "child_frame_id", "frame_id", "pitchspeed", "q",
                 "rollspeed", "time_usec", "vx", "vy", "vz", "x", "y", "yawspeed", "z")
    # the slots' types (annotations only: no class attributes beside the slots)
    time_usec: int
    x: float
    y: float
    z: float
    q: tuple[float, float, float, float]
    vx: float
    vy: float
    vz: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    frame_id: int
    child_frame_id: int
    _sys: int
    _comp: int
    _buf: bytes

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


def fields_decoder(msg_class: Any) -> Callable[[bytes], tuple[Any, ...] | None]:
    """A decoder of one message type: ``data`` -> its unpacked payload fields if ``data``
    is exactly one unsigned MAVLink 2 frame of that message with a good CRC, else None.

    Same rules as pymavlink's parser: a payload trimmed of trailing zeros is padded back,
    bytes beyond the message's size are ignored. The message's constants are bound in the
    closure, so a decode costs one call more than code written out for the message.
    """
    msg_id = msg_class.id
    id0, id1, id2 = msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16
    crc_extra = bytes([msg_class.crc_extra])
    size = msg_class.unpacker.size
    unpack = msg_class.unpacker.unpack
    magic, header, overhead = MAGIC_V2, HEADER_LEN, FRAME_OVERHEAD
    crc16 = _crc16

    def fields(data: bytes) -> tuple[Any, ...] | None:
        n = len(data)
        if (n < overhead or data[0] != magic or n != data[1] + overhead or data[2] != 0
                or data[7] != id0 or data[8] != id1 or data[9] != id2):
            return None
        if crc16(data[1:-2] + crc_extra, 0xFFFF) != data[-2] | (data[-1] << 8):
            return None
        payload = data[header:-2]
        if len(payload) < size:
            payload += bytes(size - len(payload))
        return unpack(payload[:size])

    return fields


_odometry_fields = fields_decoder(_ODO)
_attitude_target_fields = fields_decoder(_SAT)


def decode_odometry(data: bytes) -> FastOdometry | None:
    """One datagram holding exactly one unsigned MAVLink 2 ODOMETRY with a good CRC, or None
    (the rules of :func:`fields_decoder`)."""
    f = _odometry_fields(data)
    if f is None:
        return None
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
    frame = _HEADER.pack(MAGIC_V2, plen, 0, 0, seq, sysid, compid, msg_id & 0xFFFF,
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
    return pack_frame(seq, sysid, compid, SET_ATTITUDE_TARGET_ID, _SAT_CRC_EXTRA, payload)


def decode_attitude_target(data: bytes) -> tuple[Any, ...] | None:
    """One datagram holding exactly one unsigned MAVLink 2 SET_ATTITUDE_TARGET with a
    good CRC -> ``(time_boot_ms, q, (roll, pitch, yaw rate), thrust, target_system,
    target_component, type_mask)``; anything else -> None (then pymavlink parses it).

    The same checks and payload rules as pymavlink's parser (:func:`fields_decoder`),
    without its generic per-message machinery.
    """
    f = _attitude_target_fields(data)
    if f is None:
        return None
    (tb, q0, q1, q2, q3, roll, pitch, yaw, thrust, ts, tc, mask) = f
    return tb, (q0, q1, q2, q3), (roll, pitch, yaw), thrust, ts, tc, mask


def encode_odometry(seq: int, sysid: int, compid: int, t_us: int, pos: Any, q: Any,
                    vel_body: Any, omega: Any) -> bytes:
    """The ODOMETRY frame the SITL sends (LOCAL_NED / BODY_FRD, covariances unknown,
    NAIVE estimator, quality 100), packed exactly as pymavlink packs it, with sequence
    number ``seq`` (the caller advances it)."""
    payload = _ODO_PACK(t_us, pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3], vel_body[0],
                        vel_body[1], vel_body[2], omega[0], omega[1], omega[2], *_NAN42,
                        ODOMETRY_FRAME, ODOMETRY_CHILD_FRAME, 0, ODOMETRY_ESTIMATOR,
                        ODOMETRY_QUALITY)
    return pack_frame(seq, sysid, compid, ODOMETRY_ID, _ODO_CRC_EXTRA, payload)
