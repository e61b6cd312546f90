"""A hostile loopback: rogue datagrams, a second app, a client out of lockstep, a replayed
capture. Every test has a real second process (the SITL, a rogue sender, a second app).

* **A datagram's sender is no destination.** pymavlink's ``udpin`` sends to every address it
  ever heard from. The app's link is pinned to the autopilot's address (its first valid
  frame) and drops what comes from any other, counted in ``link_counters.rx_foreign``: a
  rogue process floods the app's port with 2000 junk datagrams, HEARTBEATs from sysid 2 and
  forged "disarmed" HEARTBEATs with the autopilot's ids during a lockstep flight; the flight
  completes, the tick latency stays the app's own (p99 < 20 ms) and the rogue receives
  nothing. A ``udpin`` SITL likewise sends to the first companion alone.
* **A second app cannot take the port.** ``udpin`` is bound without ``SO_REUSEADDR``: a second
  ``offboard run`` on the flying app's port exits 2 at once naming the port ("address in
  use"), and the first flight completes.
* **TIMESYNC is no lockstep answer unless it answers the state.** The round-trip probes of an
  app run without ``--lockstep`` (ts1 = its own clock) let a lockstep SITL run ahead, deaf to
  commands. Now only ts1 = the published state's time advances the clock; the SITL says once
  (STATUSTEXT, and on stderr) that the client must answer each state, the app gives up on a
  frozen state stream, and the SITL still answers commands at sim time 0.
* **A capture replayed at a restarted signed SITL is refused.** The app's tlog of a signed
  flight, its own frames replayed from a raw socket at a freshly started SITL with the same
  key: nothing armed, every frame rejected and counted (the SITL's stream timestamps start
  above its start and the timestamp it kept). A second legitimate flight with the key works,
  and the app's signing timestamps start above those of its first flight.
"""

from __future__ import annotations

import json
import os
import re
import select
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from sitl_helpers import DEMO_PLANT, MavClient, SitlProcess, free_udp_ports

from offboard.config import load_mission
from offboard.link.connection import (
    Link,
    SigningState,
    signing_now,
    signing_state_path,
)
from offboard.runtime.runner import Runner, RunOptions
from offboard_lab.demo import stop_child

ROOT = Path(__file__).resolve().parent.parent
DEMO_MISSION = ROOT / "configs" / "missions" / "demo.yaml"
KEY = bytes(range(41, 73))
APP_IDS = (1, 191)
SITL_IDS = (1, 1)
PROBE_CMD = 31010  # unsupported: a live SITL answers it with MAV_RESULT_UNSUPPORTED
N_JUNK, N_HB, N_LIES = 2000, 20, 5
PX4_OFFBOARD = 6 << 16


def short_mission(tmp_path: Path, duration_s: float = 6.0, rate_hz: float | None = None
                  ) -> Path:
    """The demo mission as a file, with ``duration_s`` of tracking (6 s: as test_signing /
    test_fuzz fly it) and, for the flights where only the flight matters, a slower rate."""
    d = yaml.safe_load(DEMO_MISSION.read_text())
    d["duration_s"] = duration_s
    if rate_hz is not None:
        d["controller"]["rate_hz"] = rate_hz
    path = tmp_path / f"mission-{duration_s:g}-{rate_hz or 0:g}.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def app_cmd(mission: Path, port: int, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "offboard_lab.cli", "run", str(mission), "--connect",
            f"udpin:127.0.0.1:{port}", "--out", str(out), "--quiet", *extra]


stop = stop_child  # terminate by PID, kill if it does not stop


def wait_for(cond: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


# ---------------------------------------------------------------------------- 1. rogue sender
ROGUE = r'''
import json, os, random, select, socket, sys, time
os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

target = ("127.0.0.1", int(sys.argv[1]))
n_junk, n_hb, n_lies = (int(x) for x in sys.argv[2:5])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
s.setblocking(False)
print(s.getsockname()[1], flush=True)
received = 0

def drain():
    global received
    while True:
        try:
            s.recvfrom(65535)
        except BlockingIOError:
            return
        received += 1

rng = random.Random(20260214)
other = mavlink.MAVLink(None, 2, 1)  # a ground station, sysid 2
liar = mavlink.MAVLink(None, 1, 1)   # the autopilot's ids: "disarmed, in OFFBOARD"
plan = [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 120))) for _ in range(n_junk)]
for i in range(n_hb):
    plan.insert(i * n_junk // n_hb, bytes(other.heartbeat_encode(6, 8, 0, 0, 4).pack(other)))
    other.seq = (other.seq + 1) % 256
for i in range(n_lies):
    plan.insert(i * n_junk // n_lies + 7,
                bytes(liar.heartbeat_encode(2, 12, 1, 6 << 16, 4).pack(liar)))
    liar.seq = (liar.seq + 1) % 256
sys.stdin.readline()  # go: the app is tracking
for d in plan:
    s.sendto(d, target)
    drain()
    time.sleep(0.0003)
while select.select([sys.stdin, s], [], [], 5.0)[0]:  # until the test closes stdin
    drain()
    if select.select([sys.stdin], [], [], 0)[0] and not sys.stdin.readline():
        break
time.sleep(0.2)
drain()
print(json.dumps({"sent": len(plan), "received": received}), flush=True)
'''


def test_rogue_datagrams_reach_no_one_and_the_flight_completes(tmp_path: Path) -> None:
    mission = replace(load_mission(DEMO_MISSION), duration_s=6.0)
    (app_port,) = free_udp_ports(1)
    sitl = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                       duration=300.0, mavsdk_port=app_port)
    rogue = subprocess.Popen([sys.executable, "-c", ROGUE, str(app_port), str(N_JUNK),
                              str(N_HB), str(N_LIES)], cwd=ROOT, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    go: list[float] = []

    class Attacked(Runner):
        def _tick(self, st: Any, t_rx: float, stamp_us: int) -> None:
            super()._tick(st, t_rx, stamp_us)
            if not go and self.machine.phase_name == "track":
                go.append(st.t_s)
                assert rogue.stdin is not None
                rogue.stdin.write("go\n")
                rogue.stdin.flush()

    try:
        assert rogue.stdout is not None
        assert rogue.stdout.readline().strip().isdigit()  # bound, ready
        code = Attacked(mission, RunOptions(url=f"udpin:127.0.0.1:{app_port}",
                                            out_dir=str(tmp_path), lockstep=True,
                                            status_line=False, max_wall_s=90.0)).run()
        assert rogue.stdin is not None
        rogue.stdin.close()
        got = json.loads(rogue.stdout.readline())
        rogue.wait(10.0)
    finally:
        stop(rogue)
        sitl.stop()
    s = json.loads((tmp_path / "summary.json").read_text())
    lc = s["link_counters"]
    assert go, "the flight never reached tracking"
    assert code == 0 and s["exit_reason"].startswith("completed"), (s["exit_reason"], lc)
    assert got["sent"] == N_JUNK + N_HB + N_LIES
    assert got["received"] == 0, got  # no datagram of the app's went to the rogue
    # each one read, dropped and counted, except those the kernel itself dropped when the
    # burst overran the socket buffer (seen on a loaded 2-core host: 1781 of 2025)
    assert got["sent"] // 2 <= lc["rx_foreign"] <= got["sent"], lc
    assert s["tick_latency_p99_ms"] < 20.0, s["tick_latency_p99_ms"]
    print(f"\nrogue: {got['sent']} datagrams at the app's port, {got['received']} back; "
          f"rx_foreign {lc['rx_foreign']}, rx_bad {lc['rx_bad']}; tick latency p99 "
          f"{s['tick_latency_p99_ms']:.2f} ms; exit {code}")


def test_udpin_sitl_sends_to_its_first_companion_only(tmp_path: Path) -> None:
    """``offboard sitl --connect udpin:``: junk and a rogue's frames after the companion's
    first frame never make the rogue a destination."""
    (sitl_port,) = free_udp_ports(1)
    args = [sys.executable, "-m", "offboard_lab.cli", "sitl", "--plant", str(DEMO_PLANT),
            "--connect", f"udpin:127.0.0.1:{sitl_port}", "--duration", "60", "--quiet"]
    proc = subprocess.Popen(args, cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rogue.bind(("127.0.0.1", 0))
    comp = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sitl_port}", source_system=245,
                                      source_component=191, dialect="common")
    comp.port.bind(("127.0.0.1", 0))
    other = mavlink.MAVLink(None, 2, 1)
    try:
        def hear(seconds: float) -> int:
            n, end = 0, time.monotonic() + seconds
            while time.monotonic() < end:
                n += comp.recv_match(blocking=True, timeout=0.05) is not None
            return n

        deadline = time.monotonic() + 15.0
        while not hear(0.1):  # the companion's first frame pins it
            assert time.monotonic() < deadline, "the udpin SITL never answered"
            rogue.sendto(b"\xfd\x09junk", ("127.0.0.1", sitl_port))  # no valid frame
            comp.mav.heartbeat_send(18, 8, 0, 0, 4)
        for _ in range(20):  # then a rogue: junk and valid frames from sysid 2
            rogue.sendto(b"\xfd\x09junk", ("127.0.0.1", sitl_port))
            rogue.sendto(bytes(other.heartbeat_encode(6, 8, 0, 0, 4).pack(other)),
                         ("127.0.0.1", sitl_port))
            other.seq = (other.seq + 1) % 256
            comp.mav.heartbeat_send(18, 8, 0, 0, 4)
            assert hear(0.05) > 0, "the companion stopped hearing the SITL"
        time.sleep(0.3)
        rogue.setblocking(False)
        leaked = 0
        with pytest.raises(BlockingIOError):
            while True:
                rogue.recvfrom(65535)
                leaked += 1
        assert leaked == 0
    finally:
        comp.close()
        rogue.close()
        stop(proc)


# ---------------------------------------------------------------------------- 2. second app
def test_second_app_on_the_port_exits_2_and_the_first_flies(tmp_path: Path) -> None:
    mission = short_mission(tmp_path, 3.0, 100.0)
    (app_port,) = free_udp_ports(1)
    sitl = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                       duration=300.0, mavsdk_port=app_port)
    out1, out2 = tmp_path / "first", tmp_path / "second"
    first = subprocess.Popen(app_cmd(mission, app_port, out1, "--lockstep"), cwd=ROOT,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    try:
        def flying() -> bool:  # past PRIME: flight.csv has rows
            f = out1 / "flight.csv"
            return f.exists() and f.read_text().count("\n") > 20

        wait_for(flying, 60.0, "the first app to fly")
        t0 = time.monotonic()
        second = subprocess.run(app_cmd(mission, app_port, out2, "--lockstep"), cwd=ROOT,
                                stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                timeout=60)
        took = time.monotonic() - t0
        _, err1 = first.communicate(timeout=120)
    finally:
        stop(first)
        sitl.stop()
    assert second.returncode == 2, (second.returncode, second.stderr[-1500:])
    assert took < 10.0
    assert "address in use" in second.stderr and str(app_port) in second.stderr, second.stderr
    s1 = json.loads((out1 / "summary.json").read_text())
    assert first.returncode == 0 and s1["exit_reason"].startswith("completed"), (
        first.returncode, s1["exit_reason"], err1[-1500:])
    s2 = json.loads((out2 / "summary.json").read_text())
    assert s2["exit_code"] == 2 and "address in use" in s2["exit_reason"]
    print(f"\nsecond app: exit {second.returncode} in {took:.1f} s: "
          f"{second.stderr.strip().splitlines()[-1]}")


# ---------------------------------------------------------------------------- 3. TIMESYNC
def test_app_out_of_lockstep_neither_deafens_nor_hangs(tmp_path: Path) -> None:
    mission = short_mission(tmp_path)
    (app_port,) = free_udp_ports(1)
    sitl = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                       duration=300.0, mavsdk_port=app_port)
    out = tmp_path / "out"
    client: MavClient | None = None
    try:
        t0 = time.monotonic()
        app = subprocess.run(app_cmd(mission, app_port, out), cwd=ROOT,  # no --lockstep
                             stdin=subprocess.DEVNULL, capture_output=True, text=True,
                             timeout=60)
        took = time.monotonic() - t0
        # the SITL is not deaf: it answers a command, its clock still at the start
        client = MavClient(app_port)
        client.process = sitl
        odo = client.wait("ODOMETRY", timeout=5.0, since=0).msg
        t_ack = time.monotonic()
        assert client.command(PROBE_CMD, timeout=5.0) == mavlink.MAV_RESULT_UNSUPPORTED
        ack_s = time.monotonic() - t_ack
    finally:
        if client is not None:
            client.close()
        sitl.stop()
    s = json.loads((out / "summary.json").read_text())
    assert app.returncode != 0 and took < 30.0, (app.returncode, took, s["exit_reason"])
    assert s["exit_reason"].startswith("no state"), s["exit_reason"]
    texts = [e[1] for e in s["events"]]
    assert any("lockstep SITL: answer each state (run --lockstep)" in t for t in texts), texts
    assert odo.time_usec == 0 and ack_s < 2.0, (odo.time_usec, ack_s)
    err = sitl.stderr_path.read_text()
    assert err.count("answer each state") == 1, err[-1500:]
    assert "stopped at t = 0.000 s" in err, err[-1500:]
    print(f"\nout of lockstep: app exit {app.returncode} in {took:.1f} s "
          f"({s['exit_reason']}); SITL still at t = 0, ACK in {ack_s * 1e3:.0f} ms")


# ---------------------------------------------------------------------------- 4. replay
def _stamp_of(buf: bytes) -> int | None:
    """The signing timestamp of a signed MAVLink 2 frame."""
    if buf[0] != 0xFD or not buf[2] & 1:
        return None
    return int.from_bytes(buf[-12:-6], "little")


def _frames_from(tlog: Path, compid: int) -> list[bytes]:
    """The raw frames of component ``compid`` in a tlog, in order."""
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    try:
        for _ in range(500000):
            m = log.recv_match()
            if m is None:
                break
            if m.get_type() != "BAD_DATA" and m.get_srcComponent() == compid:
                out.append(bytes(m.get_msgbuf()))
    finally:
        log.close()
    return out


@pytest.fixture
def state_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """XDG_STATE_HOME in a temporary directory, for this process and its children."""
    home = tmp_path / "state"
    monkeypatch.setenv("XDG_STATE_HOME", str(home))
    yield home


def _fly_signed(tmp_path: Path, out: Path, app_port: int) -> tuple[int, dict[str, Any]]:
    mission = load_mission(short_mission(tmp_path, 3.0, 100.0))  # signing is slow: 100 Hz
    code = Runner(mission, RunOptions(url=f"udpin:127.0.0.1:{app_port}", out_dir=str(out),
                                      lockstep=True, status_line=False, max_wall_s=90.0,
                                      signing_key=KEY)).run()
    return code, json.loads((out / "summary.json").read_text())


def test_replayed_capture_at_a_restarted_sitl_is_refused(tmp_path: Path,
                                                         state_home: Path) -> None:
    key_file = tmp_path / "sitl.key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o600)
    extra = ("--signing-key-file", str(key_file))
    (app_port,) = free_udp_ports(1)
    first = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                        duration=300.0, extra=extra, mavsdk_port=app_port)
    try:
        code, s = _fly_signed(tmp_path, tmp_path / "flight1", app_port)
    finally:
        first.stop()
    assert code == 0 and s["exit_reason"].startswith("completed"), s["exit_reason"]
    capture = _frames_from(tmp_path / "flight1" / "telemetry.tlog", APP_IDS[1])
    stamps = [t for t in map(_stamp_of, capture) if t is not None]
    assert len(stamps) == len(capture) > 1000  # every frame of the app's signed
    cmds = sum(1 for f in capture if f[7] == mavlink.MAVLINK_MSG_ID_COMMAND_LONG)
    assert cmds >= 3
    # both ends kept their last timestamp (SIGTERM ends the SITL cleanly)
    kept_app = SigningState(signing_state_path(KEY, "app")).saved
    kept_sitl = SigningState(signing_state_path(KEY, "sitl")).saved
    assert kept_app >= max(stamps) and kept_sitl >= max(stamps), (kept_app, kept_sitl)

    # a fresh SITL with the same key; the capture replayed from a raw socket on the app's port
    second = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                         duration=300.0, extra=extra, mavsdk_port=app_port)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", app_port))
    parser = mavlink.MAVLink(None, 250, 1)  # no key: reads the signed frames unchecked
    parser.robust_parsing = True
    seen: list[Any] = []

    def read(timeout: float) -> None:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            if select.select([raw], [], [], left)[0]:
                seen.extend(parser.parse_buffer(raw.recv(65535)) or [])

    try:
        read(3.0)
        assert any(m.get_type() == "HEARTBEAT" for m in seen), "the second SITL is silent"
        sitl_stamps = [t for t in (_stamp_of(bytes(m.get_msgbuf())) for m in seen) if t]
        assert sitl_stamps and min(sitl_stamps) > kept_sitl  # it started above what it kept
        for i, f in enumerate(capture):
            raw.sendto(f, ("127.0.0.1", second.sitl_port))
            if i % 20 == 19:
                read(0.001)
        read(2.0)
        heartbeats = [m for m in seen if m.get_type() == "HEARTBEAT"]
        acks = [m for m in seen if m.get_type() == "COMMAND_ACK"]
    finally:
        raw.close()
    try:
        # the legitimate app, same key, on the same SITL after the replay
        code2, s2 = _fly_signed(tmp_path, tmp_path / "flight2", app_port)
    finally:
        second.stop()
    assert not any(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for hb in heartbeats)
    assert acks == []  # not one replayed command was heard
    assert code2 == 0 and s2["exit_reason"].startswith("completed"), s2["exit_reason"]
    # every replayed frame was rejected for its timestamp (pymavlink counts a bad
    # signature) and counted, and nothing of the second flight's
    err = second.stderr_path.read_text()
    rejected = re.search(r"unsigned rejected (\d+), bad signature (\d+)", err)
    assert rejected is not None, err[-1500:]
    assert [int(x) for x in rejected.groups()] == [len(capture)] * 2, rejected.group(0)
    stamps2 = [t for t in map(_stamp_of, _frames_from(tmp_path / "flight2" / "telemetry.tlog",
                                                      APP_IDS[1])) if t is not None]
    assert min(stamps2) > max(stamps)  # the app started above its first flight's timestamps
    print(f"\nreplay: {len(capture)} captured frames ({cmds} commands) at a restarted SITL: "
          f"{rejected.group(0)}, no ACK, never armed; second flight {s2['exit_reason'][:9]}")


def test_kept_timestamp_raises_both_ends(tmp_path: Path) -> None:
    """In process: a kept timestamp above the wall clock (a clock set back, or timestamps
    that ran ahead) is where the app's outgoing and the SITL's accepted timestamps start."""
    from sitl.dynamics import Plant
    from sitl.plantconfig import autopilot_config, load_plant
    from sitl.server import ServerOptions, SitlServer

    ahead = signing_now() + 3600 * 100_000  # an hour ahead
    for name in ("app.stamp", "sitl.stamp"):
        (tmp_path / name).write_text(f"{ahead}\n")
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cfg = load_plant(DEMO_PLANT)
    server = SitlServer(Plant(replace(cfg.params, ground=True), s=cfg.initial_state),
                        autopilot_config(cfg, "px4"),
                        ServerOptions(url=f"udpout:127.0.0.1:{sink.getsockname()[1]}",
                                      bind="127.0.0.1:0", signing_key=KEY, quiet=True,
                                      signing_state=str(tmp_path / "sitl.stamp")))
    link = Link("udpin:127.0.0.1:0", *APP_IDS, signing_key=KEY,
                signing_state=tmp_path / "app.stamp")
    try:
        addr = server.main.port.getsockname()

        def probe(ts: int) -> int:
            mav = mavlink.MAVLink(None, 7, 1)
            mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
            mav.signing.link_id, mav.signing.timestamp = 3, ts
            tx.sendto(bytes(mav.command_long_encode(1, 1, PROBE_CMD, 0, 0, 0, 0, 0, 0, 0, 0)
                            .pack(mav)), addr)
            n0 = server.counters["commands"]
            server.poll(0.05)
            return server.counters["commands"] - n0

        assert probe(signing_now()) == 0  # signed now: older than what the SITL kept
        assert server.counters["rx_replay_rejected"] == 1
        assert probe(ahead + 1000) == 1
        server.send_heartbeat()
        sent = _stamp_of(sink.recv(4096))
        assert sent is not None and sent > ahead  # and it signs above it
        # the app signs above its kept timestamp, and keeps the last it used at close
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))  # no peer yet: not sent
        assert link.counters["tx_no_peer"] == 1 and link.mav.signing.timestamp > ahead
        used = link.mav.signing.timestamp
    finally:
        link.close()
        server.close()
        sink.close()
        tx.close()
    assert int((tmp_path / "app.stamp").read_text()) >= used
    assert int((tmp_path / "sitl.stamp").read_text()) > ahead
