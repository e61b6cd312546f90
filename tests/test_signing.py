"""MAVLink 2 signing (``--signing-key-file`` on ``offboard sitl`` and ``offboard run``),
a rogue sender on loopback, and the SITL's loopback-only sockets.

* Key files: 32 raw bytes or 64 hex characters; the CLI hands the key to both ends.
* In process: a signed SITL (:class:`sitl.server.SitlServer`) and a signed app link
  (:class:`offboard.link.connection.Link`) accept only frames signed with their key;
  unsigned and wrongly signed ones are dropped and counted (the SITL's
  ``rx_unsigned_rejected`` and pymavlink's bad-signature count, both in SYS_STATUS
  ``errors_count1`` / ``errors_count2`` and in its exit summary line; the app's
  ``link_counters.rx_unsigned_rejected``). A forged frame with the genuine sender's ids
  and a timestamp near 2**48 does not lock that sender out.
* Live flights (SITL child process in lockstep, the app's Runner here): a rogue with
  its own pymavlink connection (sysid 66) sends force-disarm and mode changes to the
  SITL's port during tracking. Without signing the attack works (the vehicle is
  disarmed in the air, or leaves OFFBOARD, and the flight fails); likewise a forged
  "disarmed" heartbeat sent to the app. With a key on both ends every rogue frame is
  rejected and counted, the app's own frames all pass, and the flight completes.
* Sockets: by default the SITL's sockets are on 127.0.0.1 only, a ``--gcs`` stream's too.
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
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from sitl_helpers import DEMO_PLANT, SitlProcess, free_udp_ports

from offboard.config import ConfigError, load_mission
from offboard.link.connection import Link
from offboard.link.keyfile import read_signing_key
from offboard.log import read_csv
from offboard.runtime.runner import Runner, RunOptions
from offboard_lab import cli
from offboard_lab.demo import stop_child

ROOT = Path(__file__).resolve().parent.parent
DEMO_MISSION = ROOT / "configs" / "missions" / "demo.yaml"
KEY = bytes(range(7, 39))          # the key of the SITL and the app
WRONG_KEY = bytes(range(100, 132))  # the rogue's
ROGUE_IDS = (66, 1)
APP_IDS = (1, 191)
SITL_IDS = (1, 1)
FORCE_MAGIC = 21196
DISARM, SET_MODE = mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE
OFFBOARD, LOITER, POSCTL, LAND = 6 << 16, (4 << 16) | (3 << 24), 3 << 16, (4 << 16) | (6 << 24)
FAR_FUTURE = 2**48 - 2  # a signing timestamp (10 us units) no genuine sender reaches


def write_key(path: Path, key: bytes = KEY, hex_text: bool = False) -> Path:
    path.write_bytes(key.hex().encode() + b"\n" if hex_text else key)
    return path


def encoder(ids: tuple[int, int], key: bytes | None = None, link_id: int = 0,
            timestamp: int | None = None) -> mavlink.MAVLink:
    """A pymavlink encoder; with ``key`` it signs what it packs."""
    mav = mavlink.MAVLink(None, *ids)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = (timestamp if timestamp is not None
                                 else int((time.time() - 1420070400) * 1e5))
    return mav


def frame(mav: mavlink.MAVLink, msg: Any) -> bytes:
    buf = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return buf


def loopback_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


# ---------------------------------------------------------------------------- key files, CLI
def test_key_file_formats(tmp_path: Path) -> None:
    assert read_signing_key(str(write_key(tmp_path / "raw.key"))) == KEY
    assert read_signing_key(str(write_key(tmp_path / "hex.key", hex_text=True))) == KEY
    for bad in (b"", KEY[:31], KEY + b"\x00", b"zz" * 32):
        (tmp_path / "bad.key").write_bytes(bad)
        with pytest.raises(ConfigError):
            read_signing_key(str(tmp_path / "bad.key"))
    with pytest.raises(ConfigError):
        read_signing_key(str(tmp_path / "missing.key"))


def test_cli_hands_the_key_to_both_ends(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import offboard.runtime.runner
    import sitl.server

    key_file = str(write_key(tmp_path / "k.key", hex_text=True))
    seen: dict[str, Any] = {}

    class FakeRunner:
        def __init__(self, mission: Any, opts: RunOptions) -> None:
            seen["run"] = opts

        def run(self) -> int:
            return 0

    class FakeServer:
        def __init__(self, plant: Any, ap_cfg: Any, opts: Any) -> None:
            seen["sitl"] = opts

    monkeypatch.setattr(offboard.runtime.runner, "Runner", FakeRunner)
    monkeypatch.setattr(sitl.server, "SitlServer", FakeServer)
    monkeypatch.setattr(sitl.server, "serve", lambda server: None)
    assert cli.main(["run", str(DEMO_MISSION), "--signing-key-file", key_file, "--out",
                     str(tmp_path / "out"), "--quiet"]) == 0
    assert cli.main(["sitl", "--signing-key-file", key_file, "--quiet"]) == 0
    assert seen["run"].signing_key == KEY and seen["sitl"].signing_key == KEY
    # and a bad key file is a config error (exit 2) before anything starts
    (tmp_path / "short.key").write_bytes(b"123")
    assert cli.main(["sitl", "--signing-key-file", str(tmp_path / "short.key")]) == 2


# ---------------------------------------------------------------------------- in process
@dataclass
class Signed:
    server: Any
    addr: tuple[str, int]
    sink: socket.socket
    tx: socket.socket

    def exchange(self, *datagrams: bytes) -> list[Any]:
        """Send the datagrams, let the server read them, return what it sent back."""
        for d in datagrams:
            self.tx.sendto(d, self.addr)
        self.server.poll(0.0)
        rx = mavlink.MAVLink(None, *APP_IDS)
        rx.robust_parsing = True
        out: list[Any] = []
        while select.select([self.sink], [], [], 0.05)[0]:
            out += rx.parse_buffer(self.sink.recv(65536)) or []
        return out


@pytest.fixture
def signed_sitl() -> Iterator[Signed]:
    from sitl.dynamics import Plant
    from sitl.plantconfig import autopilot_config, load_plant
    from sitl.server import ServerOptions, SitlServer

    cfg = load_plant(DEMO_PLANT)
    sink = loopback_socket()
    opts = ServerOptions(url=f"udpout:127.0.0.1:{sink.getsockname()[1]}", bind="127.0.0.1:0",
                         signing_key=KEY, quiet=True)
    server = SitlServer(Plant(replace(cfg.params, ground=True), s=cfg.initial_state),
                        autopilot_config(cfg, "px4"), opts)
    tx = loopback_socket()
    try:
        yield Signed(server, server.main.port.getsockname(), sink, tx)
    finally:
        server.close()
        sink.close()
        tx.close()


def _cmd(mav: mavlink.MAVLink, command: int, *p: float) -> bytes:
    q = [float(x) for x in p] + [0.0] * (7 - len(p))
    return frame(mav, mav.command_long_encode(1, 1, command, 0, *q))


def _acks(msgs: list[Any]) -> list[tuple[int, int, int]]:
    return [(m.command, m.result, m.target_system) for m in msgs
            if m.get_type() == "COMMAND_ACK"]


def test_signed_sitl_accepts_only_its_key(signed_sitl: Signed) -> None:
    s = signed_sitl
    srv = s.server
    c = srv.counters
    app = encoder(APP_IDS, KEY)
    probe = 31010  # unsupported: a good frame gets an UNSUPPORTED ack
    # the key holder is heard, and every frame the SITL sends is signed
    got = s.exchange(_cmd(app, probe))
    assert _acks(got) == [(probe, mavlink.MAV_RESULT_UNSUPPORTED, 1)]
    assert all(m.get_header().incompat_flags & 1 for m in got)
    # unsigned (MAVLink 2 and 1), and signed with a wrong key: dropped, counted, no answer
    unsigned, rogue_signed = encoder(ROGUE_IDS), encoder(ROGUE_IDS, WRONG_KEY)
    v1 = bytes(unsigned.command_long_encode(1, 1, DISARM, 0, 0, FORCE_MAGIC, 0, 0, 0, 0, 0)
               .pack(unsigned, force_mavlink1=True))
    sp = unsigned.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.0)
    bad = [_cmd(unsigned, DISARM, 0, FORCE_MAGIC), _cmd(unsigned, SET_MODE, 1, 4, 3), v1,
           frame(unsigned, sp), _cmd(encoder(APP_IDS), DISARM, 0, FORCE_MAGIC),
           _cmd(rogue_signed, DISARM, 0, FORCE_MAGIC), _cmd(rogue_signed, SET_MODE, 1, 3, 0)]
    cmds0, errs0 = c["commands"], srv.comm_errors()
    assert _acks(s.exchange(*bad)) == []
    assert c["commands"] == cmds0 and c["rx_unsigned_rejected"] == len(bad)
    assert srv.bad_signatures() == 2 and srv.comm_errors() - errs0 == len(bad)
    assert c["rx_bad_frame"] == 0  # a rejection is not also counted as a malformed frame
    # RADIO_STATUS alone may come unsigned (as ArduPilot allows)
    radio = frame(unsigned, unsigned.radio_status_encode(200, 190, 80, 10, 10, 0, 0))
    s.exchange(radio)
    assert c["rx_unsigned_rejected"] == len(bad)
    # a forged frame with the app's ids and a far-future timestamp does not lock it out
    forged = encoder(APP_IDS, WRONG_KEY, link_id=0, timestamp=FAR_FUTURE)
    assert _acks(s.exchange(_cmd(forged, probe))) == []
    assert _acks(s.exchange(_cmd(app, probe))) == [(probe, mavlink.MAV_RESULT_UNSUPPORTED, 1)]
    # a replayed genuine frame is refused (its timestamp is not newer)
    replay = _cmd(app, probe)
    assert len(_acks(s.exchange(replay))) == 1
    assert _acks(s.exchange(replay)) == []
    n_rejected = len(bad) + 2
    assert c["rx_unsigned_rejected"] == n_rejected and srv.bad_signatures() == 4
    # SYS_STATUS carries both counts (errors_count1, errors_count2) and errors_comm
    srv._send_stream("SYS_STATUS")
    st_ = [m for m in s.exchange() if m.get_type() == "SYS_STATUS"][-1]
    assert (st_.errors_count1, st_.errors_count2) == (n_rejected, 4)
    assert st_.errors_comm == srv.comm_errors() == n_rejected
    assert not srv.ap.armed and srv.ap.custom_mode() == POSCTL  # nothing obeyed


def test_signed_app_link_accepts_only_its_key() -> None:
    link = Link("udpin:127.0.0.1:0", *APP_IDS, signing_key=KEY)
    tx = loopback_socket()
    addr = link.conn.port.getsockname()
    try:
        sitl_mav = encoder(SITL_IDS, KEY)

        def hb(mav: mavlink.MAVLink, base_mode: int = 129) -> bytes:
            return frame(mav, mav.heartbeat_encode(2, 12, base_mode, OFFBOARD, 4))

        def poll(*datagrams: bytes) -> list[Any]:
            for d in datagrams:
                tx.sendto(d, addr)
            return link.poll(0.05)

        assert [m.get_type() for m in poll(hb(sitl_mav))] == ["HEARTBEAT"]
        # unsigned and wrongly signed "disarmed" heartbeats from the SITL's ids: refused
        lies = [hb(encoder(SITL_IDS), 0), hb(encoder(SITL_IDS, WRONG_KEY), 0),
                hb(encoder(SITL_IDS, WRONG_KEY, 0, FAR_FUTURE), 0)]
        assert poll(*lies) == []
        assert link.counters["rx_unsigned_rejected"] == 3 and link.counters["rx_bad"] == 3
        # the forged far-future frame did not lock the SITL out
        got = poll(hb(sitl_mav))
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].base_mode == 129
        # and what the app sends is signed
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
        assert select.select([tx], [], [], 2.0)[0] and tx.recv(4096)[2] & 1
    finally:
        link.close()
        tx.close()


# ---------------------------------------------------------------------------- flights
Attack = Callable[[int, Any], None]  # (burst index, state) -> sends


@dataclass
class Flight:
    code: int
    summary: dict[str, Any]
    truth: dict[str, list[float]]
    sitl_stderr: str
    bursts: list[float]
    out: Path


def fly(tmp_path: Path, attack: Callable[[int, int], Attack], *, signed: bool,
        bursts: int = 5) -> Flight:
    """Fly a short demo mission in lockstep; ``attack(app_port, sitl_port)`` returns the
    sender run ``bursts`` times during tracking, from 1 s into it, 0.2 s apart (sim time)."""
    mission = replace(load_mission(DEMO_MISSION), duration_s=6.0)
    (app_port,) = free_udp_ports(1)
    extra = ("--signing-key-file", str(write_key(tmp_path / "sitl.key"))) if signed else ()
    sitl = SitlProcess(tmp_path, autopilot="px4", lockstep=True, lockstep_timeout=0.5,
                       duration=300.0, log=tmp_path / "truth.csv", extra=extra,
                       mavsdk_port=app_port)
    done: list[float] = []
    try:
        send = attack(app_port, sitl.sitl_port)
        track0: list[float] = []

        class AttackedRunner(Runner):
            def _tick(self, st: Any, t_rx: float, stamp_us: int) -> None:
                super()._tick(st, t_rx, stamp_us)
                if self.machine.phase_name != "track" or len(done) >= bursts:
                    return
                if not track0:
                    track0.append(st.t_s)
                if st.t_s >= track0[0] + 1.0 + 0.2 * len(done):
                    send(len(done), st)
                    done.append(st.t_s)

        key = read_signing_key(str(write_key(tmp_path / "app.key", hex_text=True))) if signed \
            else None
        code = AttackedRunner(mission, RunOptions(
            url=f"udpin:127.0.0.1:{app_port}", out_dir=str(tmp_path), lockstep=True,
            status_line=False, max_wall_s=60.0, signing_key=key)).run()
    finally:
        sitl.stop()
    return Flight(code, json.loads((tmp_path / "summary.json").read_text()),
                  read_csv(tmp_path / "truth.csv"), sitl.stderr_path.read_text(), done, tmp_path)


def rogue_conn(port: int, ids: tuple[int, int] = ROGUE_IDS, key: bytes | None = None,
               timestamp: int | None = None) -> Any:
    """A pymavlink connection of its own, on a loopback socket, to ``port``."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=ids[0],
                                      source_component=ids[1], dialect="common")
    conn.port.bind(("127.0.0.1", 0))
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=0, initial_timestamp=timestamp)
    return conn


def _airborne(truth: dict[str, list[float]], t_from: float) -> list[int]:
    return [i for i, (t, g, z) in enumerate(zip(truth["t_s"], truth["on_ground"], truth["z_m"]))
            if t >= t_from and g == 0 and z < -0.3]


ROGUE_COMMANDS = {
    "disarm": (DISARM, 0, FORCE_MAGIC),        # force disarm, in the air
    "loiter": (SET_MODE, 1, 4, 3),             # PX4 AUTO.LOITER
    "posctl": (SET_MODE, 1, 3, 0),             # PX4 POSCTL
}


@pytest.mark.parametrize("what", sorted(ROGUE_COMMANDS))
def test_without_signing_a_rogue_takes_the_vehicle(tmp_path: Path, what: str) -> None:
    conns: list[Any] = []

    def attack(app_port: int, sitl_port: int) -> Attack:
        rogue = rogue_conn(sitl_port)
        conns.append(rogue)
        cmd, *params = ROGUE_COMMANDS[what]
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return lambda i, st: rogue.mav.command_long_send(1, 1, cmd, 0, *p)

    try:
        f = fly(tmp_path, attack, signed=False)
    finally:
        for c in conns:
            c.close()
    assert f.bursts, "the flight never reached tracking"
    t_attack = f.bursts[0]
    assert f.code != 0 and not f.summary["exit_reason"].startswith("completed"), f.summary
    tr = f.truth
    air = _airborne(tr, t_attack)
    if what == "disarm":
        assert any(tr["armed"][i] == 0 for i in air), "never disarmed in the air"
    else:
        mode = LOITER if what == "loiter" else POSCTL
        assert any(tr["custom_mode"][i] == mode and tr["armed"][i] == 1 for i in air)
        assert f.summary["exit_reason"].startswith("offboard lost"), f.summary["exit_reason"]
        assert ("LOITER" if what == "loiter" else "POSCTL") in f.summary["exit_reason"]
    assert "unsigned rejected 0, bad signature 0" in f.sitl_stderr


def test_without_signing_a_forged_heartbeat_from_elsewhere_is_ignored(tmp_path: Path) -> None:
    """A forged "disarmed" HEARTBEAT with the autopilot's ids once fooled the app (it gave up
    in the air, the vehicle still armed). The link now pins its peer: a datagram from any
    other address is dropped and counted (rx_foreign), so the flight completes. (From the
    autopilot's own address only signing helps; see the next test.)"""
    conns: list[Any] = []

    def attack(app_port: int, sitl_port: int) -> Attack:
        liar = rogue_conn(app_port, SITL_IDS)
        conns.append(liar)
        return lambda i, st: liar.mav.heartbeat_send(2, 12, 1, OFFBOARD, 4)  # "disarmed"

    try:
        f = fly(tmp_path, attack, signed=False, bursts=1)
    finally:
        for c in conns:
            c.close()
    assert f.bursts
    assert f.code == 0 and f.summary["exit_reason"].startswith("completed"), f.summary
    assert f.summary["link_counters"]["rx_foreign"] >= 1


_SUMMARY = re.compile(r"unsigned rejected (\d+), bad signature (\d+)")


def test_with_signing_the_rogue_fails_and_the_flight_completes(tmp_path: Path) -> None:
    conns: list[Any] = []
    sent = {"sitl_unsigned": 0, "sitl_wrong_key": 0, "app_unsigned": 0, "app_wrong_key": 0}

    def attack(app_port: int, sitl_port: int) -> Attack:
        unsigned = rogue_conn(sitl_port)
        wrong = rogue_conn(sitl_port, key=WRONG_KEY)
        as_app = rogue_conn(sitl_port, APP_IDS)  # unsigned, with the app's ids
        # with the genuine sender's ids and a far-future timestamp (wrong key): one frame
        # would lock that sender out for good if the stream timestamp were kept
        forged_to_sitl = rogue_conn(sitl_port, APP_IDS, WRONG_KEY, FAR_FUTURE)
        to_app = rogue_conn(app_port, SITL_IDS)
        to_app_wrong = rogue_conn(app_port, SITL_IDS, WRONG_KEY)
        forged_to_app = rogue_conn(app_port, SITL_IDS, WRONG_KEY, FAR_FUTURE)
        conns.extend([unsigned, wrong, as_app, forged_to_sitl, to_app, to_app_wrong,
                      forged_to_app])

        def send(i: int, st: Any) -> None:
            for conn in (unsigned, wrong):
                for cmd, *params in ROGUE_COMMANDS.values():
                    p = [float(x) for x in params] + [0.0] * (7 - len(params))
                    conn.mav.command_long_send(1, 1, cmd, 0, *p)
                # a setpoint too: zero thrust, stamped with the state's time
                conn.mav.set_attitude_target_send(int(st.t_s * 1000), 1, 1, 128,
                                                  [1, 0, 0, 0], 0, 0, 0, 0.0)
            sent["sitl_unsigned"] += 4
            sent["sitl_wrong_key"] += 4
            as_app.mav.command_long_send(1, 1, DISARM, 0, 0, FORCE_MAGIC, 0, 0, 0, 0, 0)
            sent["sitl_unsigned"] += 1
            for conn in (to_app, to_app_wrong):  # "disarmed, in AUTO.LOITER, landed"
                conn.mav.heartbeat_send(2, 12, 1, LOITER, 4)
                conn.mav.extended_sys_state_send(0, 1)
            sent["app_unsigned"] += 2
            sent["app_wrong_key"] += 2
            if i == 0:
                forged_to_sitl.mav.heartbeat_send(18, 8, 0, 0, 4)
                forged_to_app.mav.heartbeat_send(2, 12, 1, LOITER, 4)
                sent["sitl_wrong_key"] += 1
                sent["app_wrong_key"] += 1

        return send

    try:
        f = fly(tmp_path, attack, signed=True)
    finally:
        for c in conns:
            c.close()
    s = f.summary
    assert len(f.bursts) == 5
    assert f.code == 0 and s["exit_reason"].startswith("completed"), s["exit_reason"]
    tr = f.truth
    assert tr["armed"][-1] == 0 and tr["on_ground"][-1] == 1  # landed and disarmed
    # in the air from the first burst on: armed, and only OFFBOARD or the final AUTO.LAND
    air = _airborne(tr, f.bursts[0])
    assert len(air) > 100
    assert all(tr["armed"][i] == 1 for i in air)
    assert {tr["custom_mode"][i] for i in air} <= {OFFBOARD, LAND}
    assert all(tr["custom_mode"][i] == OFFBOARD for i in air if tr["t_s"][i] <= f.bursts[-1] + 1)
    # the SITL rejected and counted every rogue frame and none of the app's
    m = _SUMMARY.search(f.sitl_stderr)
    assert m is not None, f.sitl_stderr[-1000:]
    rejected, bad_sig = int(m.group(1)), int(m.group(2))
    assert rejected == sent["sitl_unsigned"] + sent["sitl_wrong_key"], (m.group(0), sent)
    assert bad_sig == sent["sitl_wrong_key"], (m.group(0), sent)
    # the app rejected and counted every forged frame sent to it
    lc = s["link_counters"]
    assert lc["rx_unsigned_rejected"] == sent["app_unsigned"] + sent["app_wrong_key"], lc
    # the signed link carried the whole flight: every frame in the tlog is signed
    log = mavutil.mavlink_connection(str(f.out / "telemetry.tlog"))
    flags: dict[str, set[int]] = {}
    for _ in range(100000):
        msg = log.recv_match()
        if msg is None:
            break
        if msg.get_type() != "BAD_DATA":
            flags.setdefault(msg.get_type(), set()).add(msg.get_header().incompat_flags)
    log.close()
    for t in ("ODOMETRY", "HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "SET_ATTITUDE_TARGET"):
        assert flags.get(t) == {1}, (t, flags.get(t))
    assert s["setpoints_sent"] > 3000
    print(f"\nsigned flight: SITL rejected {rejected} rogue frames ({bad_sig} with a bad "
          f"signature); app rejected {lc['rx_unsigned_rejected']}; exit {f.code}")


# ---------------------------------------------------------------------------- loopback
def test_defaults_are_loopback() -> None:
    from sitl.server import ServerOptions

    a = cli.build_parser().parse_args(["sitl"])
    assert a.connect == "udpout:127.0.0.1:14540" and a.bind == "127.0.0.1:14580"
    assert a.gcs is None
    o = ServerOptions()
    assert o.url == "udpout:127.0.0.1:14540" and o.bind == "127.0.0.1:14580"
    assert load_mission(DEMO_MISSION).link.url == "udpin:127.0.0.1:14540"
    assert cli.build_parser().parse_args(["run", str(DEMO_MISSION)]).connect is None


def _udp_sockets_of(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of each UDP socket the process holds (Linux /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        if not os.path.exists(table):
            continue
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                f = line.split()
                if f[9] in inodes:
                    addr, port = f[1].split(":")
                    if len(addr) == 8:
                        ip = socket.inet_ntoa(bytes.fromhex(addr)[::-1])
                    else:
                        ip = "ipv6:" + addr
                    out.append((ip, int(port, 16)))
    return out


def _sitl_sockets(tmp_path: Path, args: list[str]) -> list[tuple[str, int]]:
    """Start ``offboard sitl ARGS``, wait for it to serve, list its UDP sockets, stop it."""
    cmd = [sys.executable, "-m", "offboard_lab.cli", "sitl", "--duration", "30", *args]
    p = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    try:
        assert p.stderr is not None
        deadline = time.monotonic() + 20.0
        line = b""
        while b"offboard sitl:" not in line:  # printed once every socket is open
            left = deadline - time.monotonic()
            if left <= 0 or p.poll() is not None:
                raise AssertionError(f"the SITL did not start: rc {p.poll()} {line!r}")
            if select.select([p.stderr], [], [], min(left, 0.5))[0]:
                line = p.stderr.readline()
        time.sleep(0.3)  # a few sends: an unbound socket would be bound by now
        return _udp_sockets_of(p.pid)
    finally:
        stop_child(p)


@pytest.mark.skipif(not os.path.exists("/proc/net/udp"), reason="needs Linux /proc")
def test_sitl_sockets_stay_on_loopback(tmp_path: Path) -> None:
    a, b, g = free_udp_ports(3)
    # the defaults (127.0.0.1:14580 -> 127.0.0.1:14540), when 14580 is free here
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(("0.0.0.0", 14580))
        default_free = True
    except OSError:
        default_free = False
    finally:
        probe.close()
    cases = [["--connect", f"udpout:127.0.0.1:{a}", "--bind", f"127.0.0.1:{b}", "--gcs",
              f"udpout:127.0.0.1:{g}"],
             ["--connect", f"udpout:127.0.0.1:{a}", "--bind", "none"],
             ["--connect", f"udpin:127.0.0.1:{b}"]]
    if default_free:
        cases.insert(0, [])
    for args in cases:
        socks = _sitl_sockets(tmp_path, args)
        assert socks, args
        assert all(ip == "127.0.0.1" for ip, _ in socks), (args, socks)
        if not args:
            assert ("127.0.0.1", 14580) in socks
        if "--gcs" in args:
            assert len(socks) == 2 and ("127.0.0.1", b) in socks
