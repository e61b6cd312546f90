"""Garbage and fuzzing: random bytes and mutated MAVLink 2 / MAVLink 1 frames, at both ends.

Every datagram sent here is *garbage*: an oracle (a fresh pymavlink parser with the
rule both ends follow, "a datagram is a whole number of frames") finds in it nothing
but frames to drop (bad CRC, bad prefix, unknown id, bad flags, a partial frame at
the end) and valid frames poisoned with NaN or infinity in a field they need, which
must be refused. Anything that would decode as a usable message is left out, so the
flight can only be disturbed by a parser bug.

* Property tests (hypothesis): the SITL's real input path (an in-process
  :class:`sitl.server.SitlServer`, ``poll``) and the app's (:class:`offboard.link.
  connection.Link`, ``poll``) on loopback sockets take one garbage datagram and then a
  valid one. Nothing raises, no handler fails, the drop counters rise by exactly the
  oracle's count, the valid datagram behind the garbage still gets through, and the
  vehicle's state is untouched.
* A live flight (SITL child process, the app's :class:`offboard.runtime.runner.Runner` here, in
  lockstep): during tracking a separate UDP socket floods both ports with a few hundred
  garbage datagrams each, drawn from a seeded ``random.Random`` with the same
  generators. The flight completes, the SITL still answers, and both ends' drop
  counters rose by what was sent.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import select
import socket
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from sitl_helpers import DEMO_PLANT, MavClient, SitlProcess

from offboard.config import load_mission
from offboard.link.connection import Link
from offboard.runtime.runner import Runner, RunOptions
from offboard_lab.demo import free_udp_port

ROOT = Path(__file__).resolve().parent.parent
DEMO_MISSION = ROOT / "configs" / "missions" / "demo.yaml"
APP_IDS = (1, 191)  # the app's sysid / compid (the mission's target sysid, onboard computer)
SITL_IDS = (1, 1)
FORCE_MAGIC = 21196
PX4_AUTO, PX4_LOITER = 4, 3


# ---------------------------------------------------------------------------- frames
def _enc(src: tuple[int, int]) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, *src)


def _pack(src: tuple[int, int], msg: Any, v1: bool = False) -> bytes:
    return bytes(msg.pack(_enc(src), force_mavlink1=v1))


def _base_frames(src: tuple[int, int]) -> list[bytes]:
    """Valid frames of the messages the two ends act on, MAVLink 2 and (ids < 256) 1."""
    e = _enc(src)
    ts, tc = (1, 1) if src == APP_IDS else (1, 191)
    msgs = [
        e.heartbeat_encode(6, 8, 0, 0, 4),
        e.set_attitude_target_encode(1000, ts, tc, 128, [1.0, 0.0, 0.0, 0.0], 0.1, -0.2, 0.0,
                                     0.5),
        e.command_long_encode(ts, tc, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_MAGIC,
                              0, 0, 0, 0, 0),
        e.command_long_encode(ts, tc, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, PX4_AUTO, PX4_LOITER,
                              0, 0, 0, 0),
        e.timesync_encode(0, 123456789),
        e.sys_status_encode(1, 1, 1, 0, 16000, -1, 100, 0, 0, 0, 0, 0, 0),
        e.param_set_encode(ts, tc, b"MPC_XY_VEL_MAX", 1.0, mavlink.MAV_PARAM_TYPE_REAL32),
        e.set_actuator_control_target_encode(2000, 0, ts, tc, [0.0, 0.0, 0.0, 0.3, 0, 0, 0, 0]),
    ]
    frames = [_pack(src, m) for m in msgs]
    frames += [_pack(src, m, v1=True) for m in msgs if m.id < 256]
    frames.append(_pack(src, e.odometry_encode(
        5_000_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 0.0, 0.0, -1.5,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [math.nan] * 21, [math.nan] * 21, 0,
        mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)))
    return frames


TO_SITL = _base_frames(APP_IDS)   # what the app sends, as the SITL would see it
TO_APP = _base_frames(SITL_IDS)   # what the SITL sends, as the app would see it

KINDS = ("flip", "flips", "truncate", "length_lie", "bad_crc", "msgid", "flags", "prefix",
         "splice")


def mutate(frame: bytes, kind: str, a: int, b: int) -> bytes:
    """One mutation of a valid frame, fully determined by ``kind``, ``a`` and ``b``."""
    f = bytearray(frame)
    n = len(f)
    v2 = f[0] == 0xFD
    if kind == "flip":
        f[a % n] ^= 1 << (b % 8)
    elif kind == "flips":
        r = random.Random(b)
        for _ in range(2 + a % 7):
            f[r.randrange(n)] ^= 1 << r.randrange(8)
    elif kind == "truncate":
        del f[1 + a % (n - 1):]
    elif kind == "length_lie":
        f[1] = (f[1] + 1 + a % 255) % 256
    elif kind == "bad_crc":
        f[-1 - a % 2] ^= 1 + b % 255
    elif kind == "msgid":  # CRC left as computed for the true id
        if v2:
            new = a % (1 << 24)
            old = f[7] | f[8] << 8 | f[9] << 16
            new = new ^ 1 if new == old else new
            f[7:10] = bytes((new & 0xFF, new >> 8 & 0xFF, new >> 16))
        else:
            f[5] = (f[5] + 1 + a % 255) % 256
    elif kind == "flags":
        if v2:  # an unknown incompat flag, or "signed" without a signature
            f[2] = 1 if b % 2 else 2 + a % 254
        else:
            f[1] = (f[1] + 1 + a % 255) % 256
    elif kind == "prefix":
        f[0] = [x for x in range(256) if x not in (0xFD, 0xFE)][a % 254]
    elif kind == "splice":  # a cut frame whose header swallows the start of a whole one
        f = f[:2 + a % (n - 2)] + bytearray(frame)
    return bytes(f)


def nan_frame(src: tuple[int, int], which: int, field_i: int, bad: int, v1: bool) -> bytes:
    """A valid frame (good CRC) carrying NaN / +-inf where the receiver needs a number."""
    x = (math.nan, math.inf, -math.inf)[bad % 3]
    e = _enc(src)
    ts, tc = (1, 1) if src == APP_IDS else (1, 191)
    kind = which % (4 if src == SITL_IDS else 3)
    if kind == 0:  # SET_ATTITUDE_TARGET: one of q, the rates, thrust
        vals = [1.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.5]
        vals[field_i % 8] = x
        msg = e.set_attitude_target_encode(1000, ts, tc, 0, vals[:4], *vals[4:])
    elif kind == 1:  # force disarm with a NaN "disarm" parameter
        msg = e.command_long_encode(ts, tc, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, x,
                                    FORCE_MAGIC, 0, 0, 0, 0, 0)
    elif kind == 2:  # DO_SET_MODE to AUTO.LOITER with a NaN mode flag
        msg = e.command_long_encode(ts, tc, mavlink.MAV_CMD_DO_SET_MODE, 0, x, PX4_AUTO,
                                    PX4_LOITER, 0, 0, 0, 0)
    else:  # ODOMETRY (MAVLink 2 only) with a NaN position, velocity or rate
        vals = [0.0, 0.0, -1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        vals[field_i % 9] = x
        msg = e.odometry_encode(5_000_000, mavlink.MAV_FRAME_LOCAL_NED,
                                mavlink.MAV_FRAME_BODY_FRD, *vals[:3], [1.0, 0.0, 0.0, 0.0],
                                *vals[3:], [math.nan] * 21, [math.nan] * 21, 0,
                                mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        v1 = False
    return _pack(src, msg, v1=v1 and msg.id < 256)


# ---------------------------------------------------------------------------- the oracle
@dataclass
class Verdict:
    """What a correct receiver must make of one datagram."""

    bad: int = 0            # frames to drop: BAD_DATA, or a partial frame left at the end
    unknown: int = 0        # an id this dialect lacks (the CRC cannot be checked): the SITL
    #                         drops it, the app's link passes it on and the runner ignores it
    raised: bool = False    # pymavlink raised (each end then counts one bad datagram)
    nan_setpoints: int = 0  # valid setpoints for the SITL with a non-finite field
    nan_commands: int = 0   # valid commands for the SITL with a non-finite needed parameter
    nan_states: int = 0     # valid ODOMETRY with a non-finite field
    nan_other: int = 0      # a NaN setpoint or command addressed to someone else
    usable: int = 0         # anything else that decodes: not garbage

    @property
    def nan(self) -> int:
        return self.nan_setpoints + self.nan_commands + self.nan_states + self.nan_other

    @property
    def garbage(self) -> bool:
        return self.usable == 0 and self.bad + self.unknown + self.nan > 0

    @property
    def sitl_drops(self) -> int:
        """The SITL's SYS_STATUS.errors_comm increment."""
        return self.bad + self.unknown + self.nan_setpoints

    @property
    def app_drops(self) -> int:
        """The app's ``link_counters.rx_bad`` increment."""
        return 1 if self.raised else self.bad


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def classify(data: bytes) -> Verdict:
    v = Verdict()
    mav = mavlink.MAVLink(None, 250, 1)
    mav.robust_parsing = True
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:
        v.raised, v.bad, msgs = True, 1, []
    if mav.buf_len() > 0 and not v.raised:
        v.bad += 1
    for m in msgs:
        t = m.get_type()
        to_sitl = (getattr(m, "target_system", -1), getattr(m, "target_component", -1)) in (
            (0, 0), (0, 1), (1, 0), (1, 1))
        if t == "BAD_DATA":
            v.bad += 1
        elif t.startswith("UNKNOWN"):
            v.unknown += 1
        elif t == "SET_ATTITUDE_TARGET" and not _finite(
                *m.q, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust):
            if to_sitl:
                v.nan_setpoints += 1
            else:
                v.nan_other += 1
        elif (t == "COMMAND_LONG" and m.command in (mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                    mavlink.MAV_CMD_DO_SET_MODE)
              and not _finite(m.param1)):
            if to_sitl:
                v.nan_commands += 1
            else:
                v.nan_other += 1
        elif t == "ODOMETRY" and not _finite(m.x, m.y, m.z, *m.q, m.vx, m.vy, m.vz,
                                             m.rollspeed, m.pitchspeed, m.yawspeed):
            v.nan_states += 1
        else:
            v.usable += 1
    return v


def is_garbage(data: bytes) -> bool:
    return classify(data).garbage


def random_datagram(rng: random.Random, base: list[bytes], src: tuple[int, int]) -> bytes:
    """One datagram from the same families as the hypothesis strategy below."""
    family = rng.randrange(10)
    if family < 6:
        return mutate(rng.choice(base), rng.choice(KINDS), rng.getrandbits(32),
                      rng.getrandbits(32))
    if family < 8:
        return nan_frame(src, rng.randrange(4), rng.randrange(9), rng.randrange(3),
                         rng.random() < 0.3)
    if family == 8:
        return bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 300)))
    return bytes([rng.choice((0xFD, 0xFE)), rng.randrange(256)]) + bytes(
        rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))


def flood(rng: random.Random, n: int, base: list[bytes], src: tuple[int, int]) -> list[bytes]:
    out: list[bytes] = []
    while len(out) < n:
        d = random_datagram(rng, base, src)
        if is_garbage(d):
            out.append(d)
    return out


def garbage(base: list[bytes], src: tuple[int, int]) -> st.SearchStrategy[bytes]:
    u32 = st.integers(0, 2**32 - 1)
    return st.one_of(
        st.builds(mutate, st.sampled_from(base), st.sampled_from(KINDS), u32, u32),
        st.builds(nan_frame, st.just(src), st.integers(0, 3), st.integers(0, 8),
                  st.integers(0, 2), st.booleans()),
        st.binary(min_size=1, max_size=300),
        st.builds(lambda m, n, rest: bytes([m, n]) + rest, st.sampled_from([0xFD, 0xFE]),
                  st.integers(0, 255), st.binary(max_size=300)),
    ).filter(is_garbage)


def test_generators_make_what_they_claim() -> None:
    """The mutations of every kind are garbage (a usable frame is never one of them)."""
    rng = random.Random(7)
    for base in (TO_SITL, TO_APP):
        for frame in base:
            v = classify(frame)
            assert v.usable == 1 and v.bad == 0  # the base frames are valid
            for kind in KINDS:
                for _ in range(20):
                    d = mutate(frame, kind, rng.getrandbits(32), rng.getrandbits(32))
                    assert d != frame
                    v = classify(d)
                    assert v.garbage, (kind, d.hex())
    v1 = [f for f in TO_SITL if f[0] == 0xFE]
    assert len(v1) >= 6  # MAVLink 1 frames are mutated too
    for i in range(12):  # every NaN frame is refused, and counted as such
        v = classify(nan_frame(APP_IDS, i % 3, i, i, i % 2 == 0))
        assert v.garbage and v.nan_setpoints + v.nan_commands == 1
        v = classify(nan_frame(SITL_IDS, i, i, i, False))
        assert v.garbage and v.nan == 1 and v.bad == 0


# ---------------------------------------------------------------------------- in process
@dataclass
class InProcSitl:
    server: Any
    addr: tuple[str, int]
    sink: socket.socket
    tx: socket.socket

    def drain(self) -> list[Any]:
        """Every message the server sent to its companion address so far."""
        rx = mavlink.MAVLink(None, 1, 191)
        rx.robust_parsing = True
        out: list[Any] = []
        while select.select([self.sink], [], [], 0)[0]:
            out += rx.parse_buffer(self.sink.recv(65536)) or []
        return out


@pytest.fixture(scope="module")
def inproc_sitl() -> Iterator[InProcSitl]:
    from sitl.dynamics import Plant
    from sitl.plantconfig import autopilot_config, load_plant
    from sitl.server import ServerOptions, SitlServer

    cfg = load_plant(DEMO_PLANT)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    opts = ServerOptions(url=f"udpout:127.0.0.1:{sink.getsockname()[1]}", bind="127.0.0.1:0",
                         quiet=True)
    server = SitlServer(Plant(replace(cfg.params, ground=True), s=cfg.initial_state),
                        autopilot_config(cfg, "px4"), opts)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        yield InProcSitl(server, server.main.port.getsockname(), sink, tx)
    finally:
        server.close()
        sink.close()
        tx.close()


PROBE_CMD = 31010  # a command the SITL does not support: it answers UNSUPPORTED
PROBE = _pack(APP_IDS, _enc(APP_IDS).command_long_encode(1, 1, PROBE_CMD, 0, 0, 0, 0, 0, 0, 0,
                                                           0))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=garbage(TO_SITL, APP_IDS))
def test_sitl_drops_garbage_and_still_answers(inproc_sitl: InProcSitl, data: bytes) -> None:
    s = inproc_sitl
    srv = s.server
    v = classify(data)
    before = dict(srv.counters)
    errs0 = srv.comm_errors()
    state0 = (srv.ap.armed, srv.ap.custom_mode(), srv.ap.base_mode())
    s.drain()
    s.tx.sendto(data, s.addr)
    s.tx.sendto(PROBE, s.addr)  # a valid command straight behind the garbage
    srv.poll(0.0)
    got = s.drain()
    c = srv.counters
    assert c["rx_handler_errors"] == before["rx_handler_errors"], data.hex()
    if v.raised:  # one for the exception, one more if a partial frame was left
        assert srv.comm_errors() - errs0 in (1, 2), data.hex()
    else:
        assert srv.comm_errors() - errs0 == v.sitl_drops, data.hex()
    assert c["commands"] - before["commands"] == 1 + v.nan_commands, data.hex()
    acks = [(m.command, m.result) for m in got if m.get_type() == "COMMAND_ACK"]
    assert (PROBE_CMD, mavlink.MAV_RESULT_UNSUPPORTED) in acks, data.hex()
    # a NaN command is refused, not obeyed
    assert sorted(r for cmd, r in acks if cmd != PROBE_CMD) == [
        mavlink.MAV_RESULT_DENIED] * v.nan_commands, data.hex()
    assert (srv.ap.armed, srv.ap.custom_mode(), srv.ap.base_mode()) == state0


@pytest.fixture(scope="module")
def inproc_link() -> Iterator[tuple[Link, tuple[str, int], socket.socket]]:
    link = Link("udpin:127.0.0.1:0", *APP_IDS)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        yield link, link.conn.port.getsockname(), tx
    finally:
        link.close()
        tx.close()


PROBE_HB = _pack(SITL_IDS, _enc(SITL_IDS).heartbeat_encode(2, 12, 0, 0x60000, 4))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=garbage(TO_APP, SITL_IDS))
def test_app_link_drops_garbage_and_keeps_the_next_datagram(
        inproc_link: tuple[Link, tuple[str, int], socket.socket], data: bytes) -> None:
    link, addr, tx = inproc_link
    v = classify(data)
    bad0, msgs0 = link.counters["rx_bad"], link.counters["rx_msgs"]
    tx.sendto(data, addr)
    tx.sendto(PROBE_HB, addr)
    got = link.poll(0.0)
    assert link.counters["rx_bad"] - bad0 == v.app_drops, data.hex()
    # the heartbeat behind the garbage arrives whole: no partial frame swallowed it
    hbs = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert len(hbs) == 1 and hbs[0].custom_mode == 0x60000, data.hex()
    others = [m for m in got if m is not hbs[0]]
    assert len(others) == v.nan + v.unknown, data.hex()
    assert link.counters["rx_msgs"] - msgs0 == len(got)


# ---------------------------------------------------------------------------- live flight
_SUMMARY = re.compile(r"bad crc (\d+), bad frame (\d+), unknown (\d+), nan (\d+), "
                      r"unsigned rejected (\d+)")
N_FLOOD = 300  # datagrams to each port


def test_flood_both_ports_during_a_flight(tmp_path: Path) -> None:
    """A few hundred garbage datagrams to the SITL's port and to the app's, mid-flight."""
    rng = random.Random(20260101)
    to_sitl = flood(rng, N_FLOOD, TO_SITL, APP_IDS)
    to_app = flood(rng, N_FLOOD, TO_APP, SITL_IDS)
    want_sitl = sum(classify(d).sitl_drops for d in to_sitl)
    want_app = sum(classify(d).app_drops for d in to_app)
    assert want_sitl >= N_FLOOD // 2 and want_app >= N_FLOOD // 2
    kinds_v1 = sum(1 for d in to_sitl if d[:1] == b"\xfe")
    assert kinds_v1 > 10  # MAVLink 1 shapes are in the flood

    mission = replace(load_mission(DEMO_MISSION), duration_s=6.0)
    app_port = free_udp_port()
    sitl = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                       duration=300.0, log=tmp_path / "truth.csv", mavsdk_port=app_port)
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fuzz.bind(("127.0.0.1", 0))
    queue = [(d, ("127.0.0.1", sitl.sitl_port)) for d in to_sitl]
    queue += [(d, ("127.0.0.1", app_port)) for d in to_app]
    random.Random(3).shuffle(queue)
    sent: list[float] = []

    class FloodedRunner(Runner):
        """Sends two garbage datagrams after each state tick of the tracking phase."""

        def _tick(self, st_: Any, t_rx: float, stamp_us: int) -> None:
            super()._tick(st_, t_rx, stamp_us)
            if self.machine.phase_name == "track":
                for _ in range(2):
                    if len(sent) < len(queue):
                        fuzz.sendto(*queue[len(sent)])
                        sent.append(st_.t_s)

    client: MavClient | None = None
    try:
        code = FloodedRunner(mission, RunOptions(
            url=f"udpin:127.0.0.1:{app_port}", out_dir=str(tmp_path), lockstep=True,
            status_line=False, max_wall_s=60.0)).run()
        s = json.loads((tmp_path / "summary.json").read_text())
        assert len(sent) == len(queue), f"flood incomplete: {len(sent)} of {len(queue)}"
        assert code == 0, (s["exit_reason"], sitl.diagnostics())
        assert s["exit_reason"].startswith("completed")
        assert s["link_counters"]["rx_bad"] == want_app, s["link_counters"]
        # the SITL is alive and answering on the companion port
        assert sitl.proc.poll() is None, sitl.diagnostics()
        client = MavClient(app_port, lockstep=True)
        client.process = sitl
        client.wait("ODOMETRY", timeout=10.0, since=0)  # the SITL's address is known now
        assert client.command(PROBE_CMD, timeout=10.0) == mavlink.MAV_RESULT_UNSUPPORTED
        client.wait("SYS_STATUS", lambda m: m.errors_comm >= want_sitl, timeout=10.0)
        errors_comm = client.latest("SYS_STATUS").errors_comm
    finally:
        if client is not None:
            client.close()
        fuzz.close()
        sitl.stop()
    assert errors_comm == want_sitl
    m = _SUMMARY.search(sitl.stderr_path.read_text())
    assert m is not None, sitl.stderr_path.read_text()[-1000:]
    crc, frame, unknown, nan, unsigned = (int(x) for x in m.groups())
    assert crc + frame + unknown + nan + unsigned == want_sitl
    assert min(crc, frame, unknown, nan) > 0 and unsigned == 0, m.group(0)
    print(f"\nflood: {len(to_sitl)} datagrams to the SITL -> errors_comm {errors_comm} "
          f"(bad crc {crc}, bad frame {frame}, unknown {unknown}, nan {nan}); "
          f"{len(to_app)} to the app -> rx_bad {s['link_counters']['rx_bad']}; "
          f"{s['states_skipped']} NaN states skipped; exit {code}")
