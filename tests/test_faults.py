"""Fault injection: the relay (:mod:`offboard_lab.netem`) on its own, then flights through it.

The unit tests drive :class:`offboard_lab.netem.Netem` in a thread with plain sockets. The
flights are three processes over loopback, in real time (lockstep plus loss only stalls):

    offboard sitl --connect udpout:127.0.0.1:LISTEN   (the SITL, truth log)
    python -m offboard_lab.netem --listen LISTEN --forward APP ...   (the faults)
    offboard run MISSION --connect udpin:127.0.0.1:APP           (the app, a child too)

The mission is ``configs/missions/demo.yaml`` with ``duration_s`` shortened to
``TRACK_S`` (written to a temporary YAML, as ``dataclasses.replace(mission, duration_s=...)``
would, since the app is a child process); the plant is ``configs/plants/demo.yaml`` with
its cargo steps moved to 7 s and 11 s after lift-off (timed from lift-off: how long the app
spends before take-off varies, e.g. parameter reads under loss), so both happen while
tracking and the steady-error window (the last 10 s of tracking) comes after them.

Flights run two or three at a time (each is about a third of a core), in fixed groups so
the clean reference flies next to the 10 % loss flight it is compared with; a test asks for
the flights it needs and gets the group they belong to (cached for the module). After the
app exits, the SITL runs on until the truth log shows the vehicle disarmed on the ground
(an app that gave up leaves the vehicle to the autopilot's failsafe). Measured numbers go
to the junit XML (``record_property``) and to stdout with ``-s``; docs/faults.md has them.
"""

from __future__ import annotations

import contextlib
import json
import math
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.config import load_mission
from offboard.log import read_csv
from offboard_lab import netem
from offboard_lab.demo import start_sitl, stop_child
from offboard_lab.netem import Netem, NetemConfig

ROOT = Path(__file__).resolve().parent.parent
DEMO_MISSION = ROOT / "configs" / "missions" / "demo.yaml"
DEMO_PLANT = ROOT / "configs" / "plants" / "demo.yaml"

TRACK_S = 20.0  # tracking time of the shortened demo mission
MASS_STEPS = ((7.0, 0.25), (11.0, 0.30))  # (s after lift-off, kg)
CUT_AT_S = 19.0  # relay time; tracking runs from about 12 s to 32 s of relay time
APP_TIMEOUT_S = 150.0
CHILD_DURATION_S = 200.0  # --duration of the SITL (sim s) and of the relay (s)
PX4_OFFBOARD, PX4_LOITER, PX4_LAND = (6, 0), (4, 3), (4, 6)
COM_OF_LOSS_T, SIM_FS_HOLD_T = 1.0, 3.0  # the SITL's PX4 defaults


# =============================================================================== the relay

class _Peer:
    """A UDP socket on loopback that records what it receives (payload, arrival time)."""

    def __init__(self, port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.addr: tuple[str, int] = self.sock.getsockname()
        self.got: list[tuple[bytes, float, tuple[str, int]]] = []

    def send(self, data: bytes, to: tuple[str, int]) -> None:
        self.sock.sendto(data, to)

    def pump(self, until: Callable[[], bool], timeout: float = 3.0) -> None:
        deadline = time.monotonic() + timeout
        while not until() and time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError, socket.timeout):
                data, addr = self.sock.recvfrom(65535)
                self.got.append((data, time.monotonic(), addr))

    def drain(self) -> None:
        """Read whatever is waiting, without blocking."""
        self.sock.setblocking(False)
        try:
            while True:
                data, addr = self.sock.recvfrom(65535)
                self.got.append((data, time.monotonic(), addr))
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            self.sock.settimeout(0.05)

    def close(self) -> None:
        self.sock.close()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def relay(**kw: Any) -> Iterator[tuple[Netem, _Peer, _Peer]]:
    """A running relay between a fake SITL and a fake app; stopped and joined after."""
    app = _Peer()
    sitl = _Peer()
    cfg = NetemConfig(listen=f"127.0.0.1:{_free_port()}", forward=f"127.0.0.1:{app.addr[1]}",
                      **{"duration_s": 20.0, **kw})
    n = Netem(cfg)
    th = threading.Thread(target=n.run, daemon=True)
    th.start()
    try:
        _wait_for(lambda: n.t0 is not None, 5.0, "the relay thread")
        yield n, sitl, app
    finally:
        n.stop()
        th.join(5.0)
        n.close()
        app.close()
        sitl.close()
    assert not th.is_alive()


def _burst(n: Netem, sitl: _Peer, app: _Peer, count: int, spacing_s: float = 0.0) -> None:
    """Send ``count`` numbered datagrams to the relay, reading the app side meanwhile and
    never more than 50 ahead of the relay (socket buffers hold only a few hundred)."""
    for i in range(count):
        sitl.send(i.to_bytes(4, "big") + b"payload", n.listen_addr)
        deadline = time.monotonic() + 3.0
        while (i + 1 - n.dirs["to_app"].counters.received > 50
               and time.monotonic() < deadline):
            time.sleep(0.0005)
            app.drain()
        app.drain()
        if spacing_s:
            time.sleep(spacing_s)


def _index(data: bytes) -> int:
    return int.from_bytes(data[:4], "big")


@pytest.mark.parametrize("bad", ["10.0.0.1:14540", "192.168.1.5:1", "0.0.0.0:5000",
                                 "example.com:5000", "::1:5000", "127.0.0.1:99999"])
def test_cli_rejects_non_loopback(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Exit code 2 and one line naming the value, for --listen and --forward alike."""
    for args in (["--listen", bad, "--forward", "127.0.0.1:14541"],
                 ["--listen", "127.0.0.1:14541", "--forward", bad]):
        assert netem.main([*args, "--duration", "1"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and bad in err and err.startswith("error: netem: "), err


def test_cli_process_rejects_and_reports(tmp_path: Path) -> None:
    """As a process: a bad address exits 2; a short run prints counters and writes --stats."""
    bad = subprocess.run([sys.executable, "-m", "offboard_lab.netem", "--listen", "10.1.2.3:9",
                          "--forward", "127.0.0.1:9"], cwd=ROOT, capture_output=True,
                         text=True, timeout=30)
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "10.1.2.3:9" in bad.stderr
    stats = tmp_path / "netem.json"
    ok = subprocess.run([sys.executable, "-m", "offboard_lab.netem", "--listen",
                         f"127.0.0.1:{_free_port()}", "--forward", f"127.0.0.1:{_free_port()}",
                         "--loss", "0.1", "--duration", "0.5", "--stats", str(stats)],
                        cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert ok.returncode == 0, ok.stderr
    assert "netem: to_app: received 0" in ok.stdout and "netem: to_sitl:" in ok.stdout
    doc = json.loads(stats.read_text())
    assert doc["config"]["loss"] == 0.1 and set(doc["counters"]) == {"to_app", "to_sitl"}


def test_config_validation() -> None:
    for kw in ({"loss": 1.5}, {"corrupt": -0.1}, {"delay_ms": -1.0}, {"duration_s": 0.0},
               {"duration_s": math.inf}, {"direction": "up"}, {"cut_at_s": -1.0},
               {"forward": "127.0.0.1:14540"}):
        with pytest.raises(netem.NetemError):
            NetemConfig(**kw).validate()  # type: ignore[arg-type]
    NetemConfig(listen="localhost:1000", forward="127.0.0.2:1000").validate()


def test_relays_both_ways_and_remembers_peers() -> None:
    with relay() as (n, sitl, app):
        sitl.send(b"hello app", n.listen_addr)
        app.pump(lambda: len(app.got) >= 1)
        data, _, src = app.got[0]
        assert data == b"hello app" and src[1] == n.app_side_port
        app.send(b"hello sitl", src)  # the app answers whoever sent (pymavlink udpin does)
        sitl.pump(lambda: len(sitl.got) >= 1)
        assert sitl.got[0][0] == b"hello sitl" and sitl.got[0][2] == n.listen_addr
        # the relay counts right after sendto returns, which may be after the datagram
        # is already here
        _wait_for(lambda: n.dirs["to_sitl"].counters.forwarded == 1, 2.0, "the count")
        c = n.counters
    assert c["to_app"]["received"] == c["to_app"]["forwarded"] == 1
    assert c["to_sitl"]["received"] == c["to_sitl"]["forwarded"] == 1


def test_reply_before_any_sitl_datagram_has_no_peer() -> None:
    with relay() as (n, sitl, app):
        app.send(b"too early", ("127.0.0.1", n.app_side_port))
        _wait_for(lambda: n.dirs["to_sitl"].counters.no_peer == 1, 2.0, "no_peer")
        sitl.pump(lambda: False, timeout=0.1)
        c = n.counters["to_sitl"]
    assert sitl.got == [] and c["received"] == 1 and c["no_peer"] == 1


def _fates(seed: int, direction: str, n: int, p: float) -> set[int]:
    """Which datagrams a relay with loss ``p`` lets through (the draws it makes)."""
    rng = random.Random(f"netem:{seed}:{direction}")
    kept = set()
    for i in range(n):
        u = [rng.random() for _ in range(5)]
        rng.getrandbits(64)
        if u[0] >= p:
            kept.add(i)
    return kept


def test_loss_is_seeded_per_datagram() -> None:
    """Loss 0.3: about 30 % dropped, and exactly the datagrams the seed says."""
    n_sent = 1500
    got = []
    for _ in range(2):
        with relay(loss=0.3, seed=7) as (n, sitl, app):
            _burst(n, sitl, app, n_sent)
            def settled() -> bool:
                c = n.dirs["to_app"].counters
                return (c.received == n_sent and c.dropped + c.forwarded == n_sent
                        and len(app.got) >= c.forwarded)

            app.pump(settled)
            c = n.counters["to_app"]
        got.append({_index(d) for d, _, _ in app.got})
        assert c["received"] == n_sent and c["dropped"] + c["forwarded"] == n_sent
        assert 0.25 < c["dropped"] / n_sent < 0.35
    assert got[0] == got[1] == _fates(7, "to_app", n_sent, 0.3)
    assert _fates(8, "to_app", n_sent, 0.3) != got[0]


def test_direction_option() -> None:
    """--direction to_sitl: telemetry passes untouched, replies are lost."""
    with relay(loss=1.0, direction="to_sitl") as (n, sitl, app):
        _burst(n, sitl, app, 20)
        app.pump(lambda: len(app.got) >= 20)
        app.send(b"reply", app.got[0][2])
        _wait_for(lambda: n.dirs["to_sitl"].counters.dropped == 1, 2.0, "the drop")
        sitl.pump(lambda: False, timeout=0.1)
        c = n.counters
    assert len(app.got) == 20 and sitl.got == []
    assert c["to_app"]["dropped"] == 0 and c["to_sitl"]["dropped"] == 1


def test_delay_and_jitter_keep_order() -> None:
    with relay(delay_ms=30.0, jitter_ms=20.0, seed=3) as (n, sitl, app):
        sent = {}
        for i in range(100):
            sent[i] = time.monotonic()
            sitl.send(i.to_bytes(4, "big"), n.listen_addr)
            time.sleep(0.002)
            app.drain()
        app.pump(lambda: len(app.got) >= 100)
    idx = [_index(d) for d, _, _ in app.got]
    assert idx == list(range(100))  # jitter never reorders
    delays = sorted(t - sent[_index(d)] for d, t, _ in app.got)
    assert delays[0] >= 0.009  # never earlier than delay - jitter
    assert 0.025 <= delays[len(delays) // 2] <= 0.08


def test_duplicate_reorder_corrupt() -> None:
    with relay(duplicate=1.0) as (n, sitl, app):
        _burst(n, sitl, app, 30)
        app.pump(lambda: len(app.got) >= 60)
        assert n.counters["to_app"]["duplicated"] == 30
    assert sorted(_index(d) for d, _, _ in app.got) == sorted(list(range(30)) * 2)

    with relay(reorder=0.3, reorder_ms=15.0, seed=1) as (n, sitl, app):
        _burst(n, sitl, app, 200, spacing_s=0.002)
        app.pump(lambda: len(app.got) >= 200)
        reordered = n.counters["to_app"]["reordered"]
    idx = [_index(d) for d, _, _ in app.got]
    assert sorted(idx) == list(range(200)) and idx != list(range(200))
    assert 30 <= reordered <= 90

    with relay(corrupt=1.0, seed=2) as (n, sitl, app):
        msgs = [bytes(random.Random(i).randrange(256) for _ in range(40)) for i in range(50)]
        for m in msgs:
            sitl.send(m, n.listen_addr)
            time.sleep(0.001)
        app.pump(lambda: len(app.got) >= 50)
        assert n.counters["to_app"]["corrupted"] == 50
    for m, (d, _, _) in zip(msgs, app.got):
        assert len(d) == len(m) and 1 <= sum(a != b for a, b in zip(d, m)) <= 3


def test_cut_window_both_ways() -> None:
    with relay(cut_at_s=0.3, cut_for_s=0.4) as (n, sitl, app):
        t0 = time.monotonic()
        stamps = []
        while time.monotonic() - t0 < 1.0:
            stamps.append(time.monotonic() - t0)
            sitl.send(len(stamps).to_bytes(4, "big"), n.listen_addr)
            time.sleep(0.005)
            app.drain()
        app.pump(lambda: len(app.got) >= n.counters["to_app"]["forwarded"])
        c = n.counters
    arrived = sorted(t - t0 for _, t, _ in app.got)
    gap = max(b - a for a, b in zip(arrived, arrived[1:]))
    assert 0.35 <= gap <= 0.55, gap
    assert c["to_app"]["cut"] == c["to_app"]["dropped"] > 0


def test_cut_drops_replies_too() -> None:
    with relay(cut_at_s=0.2, cut_for_s=0.5) as (n, sitl, app):
        sitl.send(b"x", n.listen_addr)
        app.pump(lambda: len(app.got) >= 1)
        while time.monotonic() - (n.t0 or 0.0) < 0.3:
            time.sleep(0.01)
        app.send(b"during the cut", app.got[0][2])
        _wait_for(lambda: n.dirs["to_sitl"].counters.received == 1, 2.0, "the reply")
        sitl.pump(lambda: False, timeout=0.1)
        c = n.counters["to_sitl"]
    assert sitl.got == [] and c["cut"] == 1


def test_run_stops_at_duration() -> None:
    n = Netem(NetemConfig(listen=f"127.0.0.1:{_free_port()}", forward="127.0.0.1:9",
                          duration_s=0.3))
    t0 = time.monotonic()
    try:
        n.run()
    finally:
        n.close()
    assert 0.25 <= time.monotonic() - t0 < 2.0


# =============================================================================== flights

@dataclass(frozen=True)
class Spec:
    """One flight: netem options, and how long to keep the SITL after the app exits."""

    name: str
    netem_args: tuple[str, ...] = ()
    seed: int = 0
    linger_until_relay_s: float | None = None  # keep the SITL up until this relay time


@dataclass
class Flight:
    spec: Spec
    out: Path
    code: int
    app_exit_relay_s: float  # when the app exited, on the relay's clock
    wall_s: float
    summary: dict[str, Any]
    cols: dict[str, list[float]]
    truth: dict[str, list[float]]
    netem: dict[str, Any]
    files_complete: dict[str, bool] = field(default_factory=dict)

    def landed(self) -> bool:
        return self.truth["armed"][-1] == 0 and self.truth["on_ground"][-1] == 1

    def describe(self) -> str:
        s = self.summary
        return (f"{self.spec.name}: exit {self.code} ({s.get('exit_reason')}); ss mean "
                f"{s.get('ss_mean_err_m')}; wall {self.wall_s:.1f} s; out {self.out}")


SPECS = {
    "clean": Spec("clean"),
    "loss10": Spec("loss10", ("--loss", "0.1"), seed=1),
    "loss30": Spec("loss30", ("--loss", "0.3"), seed=2),
    "delay20": Spec("delay20", ("--delay", "20", "--jitter", "10"), seed=3),
    "cut2": Spec("cut2", ("--cut-at", f"{CUT_AT_S:g}", "--cut-for", "2"),
                 linger_until_relay_s=CUT_AT_S + 2.0 + 3.0),
}
# flown together (the cut is short and its app exits early: it fits beside the 30 % loss run)
PAIRS = (("clean", "loss10"), ("loss30", "delay20", "cut2"))

_port_lock = threading.Lock()
_ports_taken: set[int] = set()


def _ports(n: int) -> list[int]:
    """``n`` free loopback UDP ports, never handed out twice in this module."""
    with _port_lock:
        out: list[int] = []
        while len(out) < n:
            p = _free_port()
            if p not in _ports_taken:
                _ports_taken.add(p)
                out.append(p)
        return out


def write_configs(base: Path) -> tuple[Path, Path]:
    """The shortened demo mission and the demo plant with earlier cargo steps."""
    mission = yaml.safe_load(DEMO_MISSION.read_text())
    mission["duration_s"] = TRACK_S
    mission_file = base / "mission.yaml"
    mission_file.write_text(yaml.safe_dump(mission, sort_keys=False))
    assert load_mission(mission_file).duration_s == TRACK_S
    plant = yaml.safe_load(DEMO_PLANT.read_text())
    plant["events"] = [{"after_takeoff_s": t, "mass_kg": m} for t, m in MASS_STEPS]
    plant_file = base / "plant.yaml"
    plant_file.write_text(yaml.safe_dump(plant, sort_keys=False))
    return mission_file, plant_file


def _wait_for(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.05)


def _tail(path: Path, n: int = 1500) -> str:
    try:
        return path.read_text()[-n:]
    except OSError:
        return ""


def _complete(path: Path) -> bool:
    """A whole file: exists and its last line is terminated."""
    try:
        data = path.read_bytes()
    except OSError:
        return False
    return len(data) > 0 and data.endswith(b"\n")


def fly(spec: Spec, out: Path, mission_file: Path, plant_file: Path) -> Flight:
    """SITL -> relay -> app, all children; every child stopped by its PID at the end."""
    out.mkdir(parents=True, exist_ok=True)
    app_port, listen, sitl_port = _ports(3)
    procs: list[subprocess.Popen] = []
    files = []
    wall0 = time.monotonic()
    try:
        ne_out = open(out / "netem.out", "w")  # noqa: SIM115
        files.append(ne_out)
        ne = subprocess.Popen(
            [sys.executable, "-m", "offboard_lab.netem", "--listen", f"127.0.0.1:{listen}",
             "--forward", f"127.0.0.1:{app_port}", "--seed", str(spec.seed), "--duration",
             f"{CHILD_DURATION_S:g}", "--stats", str(out / "netem.json"), *spec.netem_args],
            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=ne_out, stderr=subprocess.STDOUT)
        procs.append(ne)
        _wait_for(lambda: "netem: relaying" in _tail(out / "netem.out") or ne.poll() is not None,
                  15.0, "the relay to start")
        relay0 = time.monotonic()
        assert ne.poll() is None, _tail(out / "netem.out")
        procs.append(start_sitl(str(plant_file), listen, sitl_port, lockstep=False,
                                truth=out / "truth.csv", autopilot="px4",
                                duration_s=CHILD_DURATION_S))
        app_err = open(out / "app.stderr", "w")  # noqa: SIM115
        files.append(app_err)
        app = subprocess.Popen(
            [sys.executable, "-m", "offboard_lab.cli", "run", str(mission_file), "--connect",
             f"udpin:127.0.0.1:{app_port}", "--out", str(out), "--quiet"],
            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=app_err, stderr=subprocess.STDOUT)
        procs.append(app)
        try:
            code = app.wait(APP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{spec.name}: the app still runs after {APP_TIMEOUT_S:g} s"
                                 f"\n{_tail(out / 'app.stderr')}") from None
        app_exit = time.monotonic() - relay0
        linger = spec.linger_until_relay_s or 0.0

        def settled() -> bool:
            """An app that gave up leaves the vehicle to the autopilot's failsafe: watch it
            to the ground (and, for a cut, past the link's return)."""
            if time.monotonic() - relay0 < linger:
                return False
            try:
                t = read_csv(out / "truth.csv")
            except (OSError, ValueError):
                return False
            return bool(t.get("armed")) and t["armed"][-1] == 0 and t["on_ground"][-1] == 1

        _wait_for(settled, 40.0 + linger, f"{spec.name}: the SITL to be disarmed on the "
                  f"ground\n{_tail(out / 'app.stderr')}")
    finally:
        for p in reversed(procs):
            stop_child(p)
        for f in files:
            f.close()
    s = json.loads((out / "summary.json").read_text())
    return Flight(spec, out, code, app_exit, time.monotonic() - wall0, s,
                  read_csv(out / "flight.csv"), read_csv(out / "truth.csv"),
                  json.loads((out / "netem.json").read_text()),
                  {n: _complete(out / n) for n in ("flight.csv", "summary.json", "truth.csv")})


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Flight]:
    """``get(name)``: the flight, flown (with its group, side by side) on first use."""
    base = tmp_path_factory.mktemp("faults")
    mission_file, plant_file = write_configs(base)
    done: dict[str, Flight] = {}

    def get(name: str) -> Flight:
        if name not in done:
            pair = next(p for p in PAIRS if name in p)
            with ThreadPoolExecutor(max_workers=len(pair)) as ex:
                futs = {n: ex.submit(fly, SPECS[n], base / n, mission_file, plant_file)
                        for n in pair if n not in done}
                for n, fut in futs.items():
                    done[n] = fut.result()
                    print(done[n].describe())
        return done[name]

    return get


def _px4_modes(truth: dict[str, list[float]]) -> list[tuple[float, tuple[int, int]]]:
    """(sim time, (main, sub)) at each change of the SITL's mode (HEARTBEAT custom_mode)."""
    out: list[tuple[float, tuple[int, int]]] = []
    for t, cm in zip(truth["t_s"], truth["custom_mode"]):
        c = int(cm)
        mode = ((c >> 16) & 0xFF, (c >> 24) & 0xFF)
        if not out or out[-1][1] != mode:
            out.append((t, mode))
    return out


def _cut_in_log(cols: dict[str, list[float]]) -> tuple[int, float, float | None]:
    """(row before the cut, its time, time of the next row or None): the longest gap."""
    t = cols["t_s"]
    gaps = [(b - a, i) for i, (a, b) in enumerate(zip(t, t[1:]))]
    big = max(gaps, default=(0.0, len(t) - 1))
    if big[0] > 0.5:
        return big[1], t[big[1]], t[big[1] + 1]
    return len(t) - 1, t[-1], None  # no rows after the cut


def _steady(f: Flight) -> float:
    v = f.summary.get("ss_mean_err_m")
    assert isinstance(v, float) and math.isfinite(v), f.describe()
    return v


def _common_checks(f: Flight) -> None:
    s = f.summary
    assert not str(s.get("exit_reason", "")).startswith("exception"), f.describe()
    for k in ("exit_reason", "exit_code", "duration_s", "states_received", "setpoints_sent",
              "link_counters", "phases", "events"):
        assert k in s, (k, sorted(s))
    assert s["exit_code"] == f.code
    assert all(f.files_complete.values()), f.files_complete
    t = f.cols["t_s"]
    assert t and all(b > a for a, b in zip(t, t[1:]))


def _record(record_property: Callable[[str, object], None], f: Flight, **extra: Any) -> None:
    """What docs/faults.md reports (in the junit XML with ``--junitxml``)."""
    record_property("exit_code", f.code)
    record_property("exit_reason", f.summary.get("exit_reason"))
    record_property("ss_mean_err_m", f.summary.get("ss_mean_err_m"))
    record_property("netem", json.dumps(f.netem["counters"]))
    record_property("wall_s", round(f.wall_s, 1))
    whole = _vehicle_during(f, -math.inf, math.inf)
    record_property("flight_max_tilt_deg", round(whole["max_tilt_deg"], 1))
    record_property("flight_impact_m_s", round(whole["impact_m_s"], 2))
    if "summary_error" in f.summary:
        record_property("summary_error", f.summary["summary_error"])
    for k, v in extra.items():
        record_property(k, v)


def test_clean_reference(flights: Callable[[str], Flight],
                         record_property: Callable[[str, object], None]) -> None:
    f = flights("clean")
    _common_checks(f)
    assert f.code == 0 and f.landed(), f.describe()
    c = f.netem["counters"]
    assert c["to_app"]["dropped"] == c["to_sitl"]["dropped"] == 0
    _record(record_property, f)


def test_loss_10_percent_completes(flights: Callable[[str], Flight],
                                   record_property: Callable[[str, object], None]) -> None:
    """10 % loss both ways: completes, lands; steady error at most twice the clean one."""
    clean, f = flights("clean"), flights("loss10")
    _common_checks(f)
    assert f.code == 0, f.describe()
    assert f.summary["exit_reason"].startswith("completed") and f.landed()
    for d in ("to_app", "to_sitl"):
        c = f.netem["counters"][d]
        assert 0.07 < c["dropped"] / c["received"] < 0.13, c
    ratio = _steady(f) / _steady(clean)
    _record(record_property, f, ratio_vs_clean=ratio, clean_ss=_steady(clean))
    assert ratio <= 2.0, (f.describe(), clean.describe())


def test_loss_30_percent_completes_or_aborts_safely(
        flights: Callable[[str], Flight], record_property: Callable[[str, object], None]
) -> None:
    """30 % loss: a completed flight or a safe abort (landed, disarmed; or refused before
    arming), never a crash."""
    f = flights("loss30")
    s = f.summary
    _record(record_property, f)
    assert f.code in (0, 1, 2, 3), f.describe()
    if f.code == 2:  # refused before arming: e.g. every SET_MESSAGE_INTERVAL lost, so the
        # stream stays at its default 50 Hz and the sampling check refuses the delta
        assert str(s.get("exit_reason", "")).startswith("preflight refused"), f.describe()
    assert not str(s.get("exit_reason", "")).startswith("exception"), f.describe()
    assert f.landed(), f.describe()
    assert all(f.files_complete.values()), f.files_complete
    # Not asserted here: a full summary. An abort between PRIME and ARM (e.g. three
    # heartbeats lost in a row after OFFBOARD is ACCEPTED) writes only exit_reason and
    # summary_error; see test_summary_of_an_abort_before_arming.
    if f.code == 0:
        ratio = _steady(f) / _steady(flights("clean"))
        record_property("ratio_vs_clean", ratio)


def test_delay_jitter_completes(flights: Callable[[str], Flight],
                                record_property: Callable[[str, object], None]) -> None:
    """20 ms +- 10 ms each way (about 50 ms of round trip with the relay's order-keeping):
    the flight completes. The app measures the round trip (TIMESYNC) and predicts the state
    over it (latency_compensation: auto); without that the rate-output loop rings and the
    45 deg tilt limit tripped in about one run in four. Degradation: docs/faults.md."""
    clean, f = flights("clean"), flights("delay20")
    _common_checks(f)
    assert f.code == 0, f.describe()
    assert f.landed(), f.describe()
    s = f.summary
    assert s["latency_compensation"] == "auto"
    assert 35.0 <= s["rtt_p50_ms"] <= 80.0, s["rtt_p50_ms"]  # the relay's delay, measured
    assert s["horizon_p50_ms"] >= s["rtt_p50_ms"], s  # the 90th percentile of the RTT
    assert clean.summary["horizon_p50_ms"] < 10.0, clean.summary  # loopback: ~1 ms
    ratio = _steady(f) / _steady(clean)
    _record(record_property, f, ratio_vs_clean=ratio, outcome="completed",
            rtt_p50_ms=s["rtt_p50_ms"], horizon_p50_ms=s["horizon_p50_ms"])
    # measured 0.031 m (2.5x clean) in 4 of 4 seeds; without compensation 0.11 - 0.14 m
    assert _steady(f) < 0.08, (f.describe(), clean.describe())
    assert abs(s["m_hat_final_kg"] - 0.30) < 0.015, s["m_hat_final_kg"]


def _failsafe_checks(f: Flight, t_cut: float) -> tuple[float, float]:
    """The SITL after a cut at sim ``t_cut``: hold after COM_OF_LOSS_T, then land, then
    disarmed on the ground; never OFFBOARD again. Returns (hold, land) sim times."""
    modes = _px4_modes(f.truth)
    after = [(t, m) for t, m in modes if t > t_cut]
    assert after and after[0][1] == PX4_LOITER, (t_cut, modes)
    t_hold = after[0][0]
    assert COM_OF_LOSS_T - 0.05 <= t_hold - t_cut <= COM_OF_LOSS_T + 0.25, (t_cut, modes)
    lands = [t for t, m in after if m == PX4_LAND]
    assert lands, modes
    assert all(m != PX4_OFFBOARD for _, m in after), modes  # never re-entered
    assert f.landed()
    return t_hold, lands[0]


def _vehicle_during(f: Flight, t0: float, t1: float) -> dict[str, float]:
    """Worst tilt and ground impact speed of the vehicle between sim t0 and t1."""
    tr = f.truth
    tilt, impact = 0.0, 0.0
    prev_ground, prev_vz = 1.0, 0.0
    for i, t in enumerate(tr["t_s"]):
        g, vz = tr["on_ground"][i], tr["vz_m_s"][i]
        if t0 <= t <= t1:
            qx, qy = tr["qx"][i], tr["qy"][i]
            tilt = max(tilt, math.degrees(math.acos(max(-1.0, min(1.0,
                                                                  1 - 2 * (qx * qx + qy * qy))))))
            if g == 1 and prev_ground == 0:
                impact = max(impact, prev_vz)
        prev_ground, prev_vz = g, vz
    return {"max_tilt_deg": tilt, "impact_m_s": impact}


def test_cut_2s_link_lost(flights: Callable[[str], Flight],
                          record_property: Callable[[str, object], None]) -> None:
    """A 2 s cut while tracking.

    The app: no state for ``safety.state_timeout_s`` (0.5 s), so it stops sending and ends
    with "link lost", exit 3, while the cut is still on; flight.csv and summary.json are
    whole and end at the cut. The SITL: hold (AUTO.LOITER) after COM_OF_LOSS_T, land
    after SIM_FS_HOLD_T, disarmed on the ground; after the link returns nothing puts it
    back in OFFBOARD (``safety.reenter_offboard: false``, and the app has gone).
    """
    f = flights("cut2")
    _common_checks(f)
    i, t_cut, t_back = _cut_in_log(f.cols)
    assert t_back is None, "no rows after the cut: the app exits before the link returns"
    assert f.cols["phase"][i] == 2, "the cut should hit the tracking phase"
    assert f.code == 3, f.describe()
    reason = f.summary["exit_reason"]
    assert reason.startswith("link lost"), reason
    assert f.summary["duration_s"] > 0 and f.summary["setpoints_sent"] > 1000
    assert CUT_AT_S + 0.45 <= f.app_exit_relay_s <= CUT_AT_S + 2.0, f.app_exit_relay_s
    t_hold, t_land = _failsafe_checks(f, t_cut)
    assert SIM_FS_HOLD_T - 0.05 <= t_land - t_hold <= SIM_FS_HOLD_T + 0.2, (t_hold, t_land)
    assert f.truth["t_s"][-1] > t_cut + 2.5  # watched past the link's return
    c = f.netem["counters"]
    assert c["to_app"]["cut"] > 300  # the telemetry the app did not see
    assert c["to_sitl"]["cut"] <= 3  # the app stopped sending (a heartbeat at most)
    v = _vehicle_during(f, t_cut, t_hold)
    _record(record_property, f, t_cut_s=t_cut, hold_after_s=t_hold - t_cut,
            land_after_s=t_land - t_cut, app_exit_after_cut_s=f.app_exit_relay_s - CUT_AT_S,
            **v)


def test_summary_of_an_abort_before_arming(tmp_path: Path) -> None:
    """A flight that ends after PRIME and before ARM (mode rejected, link lost while
    priming...) has a plan that was never scheduled; its summary must still be whole."""
    from offboard.mission.plan import build_reference_plan
    from offboard.runtime.runner import Runner, RunOptions

    m = load_mission(DEMO_MISSION)
    r = Runner(m, RunOptions(url="udpin:127.0.0.1:9", out_dir=str(tmp_path),
                             status_line=False))
    r.plan = build_reference_plan(m, (0.0, 0.0, 0.0))  # what PRIME hands the runner
    r.exit_reason, r.exit_code = "mode rejected: (test)", 1
    s = r.summary()
    assert s["exit_code"] == 1 and "link_counters" in s


def test_cut_vehicle_survives(flights: Callable[[str], Flight]) -> None:
    """The SITL holds the last rate setpoint for COM_OF_LOSS_T: with a smooth rate command
    (not chattering at its clip) the vehicle rides out the cut upright."""
    f = flights("cut2")
    _, t_cut, _ = _cut_in_log(f.cols)
    v = _vehicle_during(f, t_cut, t_cut + 2.0)
    assert v["max_tilt_deg"] < 45.0 and v["impact_m_s"] < 1.0, v
