"""The app's fast ODOMETRY decoder agrees with pymavlink, and refuses what it cannot take."""

from __future__ import annotations

import math
import os

from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.messages import decode_odometry, odometry_to_state

f32 = st.floats(-1e6, 1e6, allow_nan=False, width=32)
NAN21 = [math.nan] * 21


@given(st.integers(0, 2**63), f32, f32, f32, st.tuples(f32, f32, f32, f32), f32, f32, f32,
       f32, f32, f32, st.integers(0, 255), st.integers(0, 255), st.integers(0, 100),
       st.integers(1, 255), st.integers(0, 255))
@settings(max_examples=200, deadline=None)
def test_fast_odometry_matches_pymavlink(t, x, y, z, q, vx, vy, vz, p, qq, r, frame, child,
                                         quality, sysid, compid) -> None:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = enc.odometry_encode(t, frame, child, x, y, z, list(q), vx, vy, vz, p, qq, r, NAN21,
                              NAN21, 0, 0, quality)
    buf = msg.pack(enc)
    ref = mavlink.MAVLink(None).parse_buffer(buf)[0]
    fast = decode_odometry(buf)
    assert fast is not None
    for k in ("time_usec", "x", "y", "z", "vx", "vy", "vz", "rollspeed", "pitchspeed",
              "yawspeed", "frame_id", "child_frame_id"):
        assert getattr(fast, k) == getattr(ref, k), k
    assert list(fast.q) == list(ref.q)
    assert fast.get_srcSystem() == sysid and fast.get_srcComponent() == compid
    assert fast.get_msgbuf() == buf


def test_fast_odometry_refuses_bad_frames() -> None:
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = enc.odometry_encode(1, 1, 12, 0, 0, -1, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, NAN21,
                               NAN21, 0, 0, 100).pack(enc)
    assert decode_odometry(good) is not None
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    assert decode_odometry(bad_crc) is None
    assert decode_odometry(good[:-3]) is None  # truncated
    assert decode_odometry(good + good) is None  # two frames: left to pymavlink
    hb = enc.heartbeat_encode(2, 12, 1, 0, 3).pack(enc)
    assert decode_odometry(hb) is None


def test_odometry_body_velocity_rotated_to_ned() -> None:
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)  # yawed 90 deg: body x = east
    buf = enc.odometry_encode(2_000_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                              0, 0, -1, [c, 0, 0, s], 1.0, 0, 0, 0, 0, 0, NAN21, NAN21, 0, 0,
                              100).pack(enc)
    stt = odometry_to_state(decode_odometry(buf))
    assert stt is not None and stt.t_s == 2.0
    assert abs(stt.vel_ned_m_s[0]) < 1e-6 and abs(stt.vel_ned_m_s[1] - 1.0) < 1e-6


def test_serial_url_reads_and_writes_over_a_pty() -> None:
    """A flight controller on a UART: the Link opens DEVICE,BAUD (pyserial) and speaks."""
    import pty
    import time

    from offboard.link.connection import Link

    master, slave = pty.openpty()
    dev = os.ttyname(slave)
    link = Link(f"{dev},921600", 1, 191)
    try:
        enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        os.write(master, enc.heartbeat_encode(2, 12, 1, 0, 3).pack(enc))
        got: list = []
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            got = [m for m in link.poll(0.05) if m.get_type() == "HEARTBEAT"]
        assert got and got[0].autopilot == 12
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
        dec = mavlink.MAVLink(None)
        msgs: list = []
        deadline = time.monotonic() + 5.0
        while not msgs and time.monotonic() < deadline:
            msgs = dec.parse_buffer(os.read(master, 4096)) or []
        assert msgs and msgs[0].get_type() == "HEARTBEAT" and msgs[0].get_srcComponent() == 191
    finally:
        link.close()
        os.close(master)
        os.close(slave)
