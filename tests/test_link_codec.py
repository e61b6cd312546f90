"""The fast codecs (offboard.link.fastcodec) agree with pymavlink byte for byte, and refuse
what they cannot take: the app's ODOMETRY decoder and setpoint encoder, the SITL's ODOMETRY
encoder and setpoint decoder."""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.fastcodec import decode_odometry
from offboard.link.messages import odometry_to_state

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


FIELDS14 = ("x", "y", "z", "q0", "q1", "q2", "q3", "vx", "vy", "vz", "rollspeed", "pitchspeed",
            "yawspeed")


@given(st.sampled_from(FIELDS14), st.sampled_from((math.nan, math.inf, -math.inf)))
@settings(max_examples=60, deadline=None)
def test_odometry_with_a_non_finite_field_is_refused(field: str, bad: float) -> None:
    vals = {"x": 1.0, "y": -2.0, "z": -3.0, "vx": 0.5, "vy": 0.0, "vz": 0.1, "rollspeed": 0.2,
            "pitchspeed": -0.1, "yawspeed": 0.0}
    q = [1.0, 0.0, 0.0, 0.0]
    if field.startswith("q") and field[1:].isdigit():
        q[int(field[1])] = bad
    else:
        vals[field] = bad
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = enc.odometry_encode(5, 1, 12, vals["x"], vals["y"], vals["z"], q, vals["vx"],
                              vals["vy"], vals["vz"], vals["rollspeed"], vals["pitchspeed"],
                              vals["yawspeed"], NAN21, NAN21, 0, 0, 100).pack(enc)
    for m in (decode_odometry(buf), mavlink.MAVLink(None).parse_buffer(buf)[0]):
        assert m is not None and odometry_to_state(m) is None


@given(st.integers(0, 2**32 - 1), st.integers(0, 255), st.integers(0, 255),
       st.integers(0, 255), st.tuples(f32, f32, f32, f32), f32, f32, f32,
       st.floats(0.0, 1.0, width=32), st.integers(0, 255), st.integers(1, 255),
       st.integers(0, 255))
@settings(max_examples=300, deadline=None)
def test_fast_attitude_target_encoder_matches_pymavlink(tb, ts, tc, mask, q, r, p, y, thrust,
                                                        seq, sysid, compid) -> None:
    from offboard.link.fastcodec import encode_attitude_target

    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.seq = seq
    ref = enc.set_attitude_target_encode(tb, ts, tc, mask, list(q), r, p, y, thrust).pack(enc)
    assert encode_attitude_target(seq, sysid, compid, tb, ts, tc, mask, q, r, p, y,
                                  thrust) == ref


def test_link_sends_the_same_setpoint_bytes_fast_or_signed(tmp_path) -> None:
    """Link.send_attitude_target: the fast encoder's frame is pymavlink's, and with a signing
    key it goes through pymavlink (signed); both decode to the same fields."""
    import socket

    from offboard.link.connection import Link

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    port = rx.getsockname()[1]
    frames = []
    for key in (None, b"k" * 32):
        link = Link(f"udpout:127.0.0.1:{port}", 7, 191, tlog_path=str(tmp_path / "t.tlog"),
                    signing_key=key)
        try:
            link.send_attitude_target(4321, (1, 1), 128, (1.0, 0.0, 0.0, 0.0), (0.1, -0.2, 0.3),
                                      0.55)
            frames.append(rx.recv(512))
        finally:
            link.close()
    rx.close()
    fast, signed = frames
    ref = mavlink.MAVLink(None, srcSystem=7, srcComponent=191)
    want = ref.set_attitude_target_encode(4321, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.1, -0.2,
                                          0.3, 0.55).pack(ref)
    assert fast == want
    assert signed[2] & 0x01 and len(signed) == len(want) + 13  # signed: flag and signature
    for buf in (fast, signed):
        m = mavlink.MAVLink(None).parse_buffer(buf)[0]
        assert m.get_type() == "SET_ATTITUDE_TARGET" and m.time_boot_ms == 4321
        assert (m.type_mask, m.thrust) == (128, pytest.approx(0.55))
        assert (m.body_roll_rate, m.body_yaw_rate) == (pytest.approx(0.1), pytest.approx(0.3))


def test_busy_poll_only_with_two_cpus(monkeypatch: pytest.MonkeyPatch) -> None:
    from offboard.link import connection

    monkeypatch.setattr(connection.os, "sched_getaffinity", lambda _pid: {0})
    assert connection.default_busy_poll_s() == 0.0  # one CPU: spinning would starve the peer
    monkeypatch.setattr(connection.os, "sched_getaffinity", lambda _pid: {0, 1})
    assert connection.default_busy_poll_s() == connection.BUSY_POLL_S > 0.0


# ------------------------------------------------------------------ the SITL's fast codecs
# The SITL's side of the lockstep exchange (ODOMETRY out, SET_ATTITUDE_TARGET in) must
# agree with pymavlink byte for byte (tests/test_sitl_link.py's end-to-end tests exercise
# them over the link as well).
SITL_IDS = (1, 1)  # the SITL's sysid, compid
_f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


@settings(max_examples=150, deadline=None)
@given(seq=st.integers(0, 255), t_us=st.integers(0, 2**64 - 1),
       vals=st.lists(_f32, min_size=13, max_size=13))
def test_fast_odometry_encoder_matches_pymavlink(seq: int, t_us: int, vals: list[float]) -> None:
    from offboard.link.fastcodec import encode_odometry

    pos, q, vb, om = vals[0:3], vals[3:7], vals[7:10], vals[10:13]
    mav = mavlink.MAVLink(None, *SITL_IDS)
    mav.seq = seq
    ref = mav.odometry_encode(t_us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                              *pos, q, *vb, *om, [math.nan] * 21, [math.nan] * 21, 0,
                              mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100).pack(mav)
    assert encode_odometry(seq, *SITL_IDS, t_us, pos, q, vb, om) == ref


@settings(max_examples=150, deadline=None)
@given(tb=st.integers(0, 2**32 - 1), vals=st.lists(_f32, min_size=8, max_size=8),
       ids=st.tuples(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)),
       seq=st.integers(0, 255), cut=st.integers(0, 3))
def test_fast_attitude_target_decoder_matches_pymavlink(tb: int, vals: list[float],
                                                        ids: tuple[int, int, int], seq: int,
                                                        cut: int) -> None:
    from offboard.link.fastcodec import decode_attitude_target

    tx = mavlink.MAVLink(None, 245, 191)
    tx.seq = seq
    frame = tx.set_attitude_target_encode(tb, ids[0], ids[1], ids[2], vals[:4], *vals[4:]
                                          ).pack(tx)
    rx = mavlink.MAVLink(None, 1, 1)
    rx.robust_parsing = True
    ref = rx.parse_buffer(frame)[0]
    got = decode_attitude_target(frame)
    assert got is not None

    def same(a: float, b: float) -> bool:
        return a == b or (math.isnan(a) and math.isnan(b))

    tb2, q, rates, thrust, ts, tc, mask = got
    assert (tb2, ts, tc, mask) == (ref.time_boot_ms, ref.target_system, ref.target_component,
                                   ref.type_mask)
    want = (*ref.q, ref.body_roll_rate, ref.body_pitch_rate, ref.body_yaw_rate, ref.thrust)
    assert all(same(a, b) for a, b in zip((*q, *rates, thrust), want))
    # a bad CRC, a second frame, a cut frame, a signed flag: left to pymavlink
    bad = bytearray(frame)
    bad[-1 - cut] ^= 0x01
    assert decode_attitude_target(bytes(bad)) is None
    assert decode_attitude_target(frame + frame) is None
    assert decode_attitude_target(frame[:-1 - cut]) is None
    signed = bytearray(frame)
    signed[2] = 1
    assert decode_attitude_target(bytes(signed)) is None
