"""``offboard netem``: a fault-injection UDP relay between the app and the SITL (loopback only).

Topology (the relay sits in the middle of the companion link)::

    SITL  --udpout-->  LISTEN [relay] (ephemeral port)  -->  FORWARD (app, udpin)
    SITL  <----------  LISTEN [relay] (ephemeral port)  <--  app replies

The SITL sends to the relay's ``listen`` address (``offboard sitl --connect
udpout:127.0.0.1:<listen>``); the relay forwards each datagram from a socket of its own to
``forward``, where the app listens (``udpin:127.0.0.1:<app>``). Datagrams coming back
from the app go to the SITL's source address. The relay remembers the last peer address on
each side: the last sender on ``listen`` is the SITL, the last sender on the app-facing
socket is the app (``forward`` until the app has spoken). A datagram from the app before
the SITL has sent anything has nowhere to go and is counted as ``no_peer``.

Faults, per datagram, in this order (``direction`` says which way they apply: ``both``,
``to_app`` = SITL -> app telemetry, ``to_sitl`` = app -> SITL commands and setpoints):

* **cut**: everything both ways is dropped while ``cut_at_s <= t < cut_at_s + cut_for_s``
  (``t`` from the relay's start), whatever ``direction`` says;
* **loss** ``P``: dropped;
* **corrupt** ``P``: 1 to 3 random bytes flipped (XOR with a random non-zero byte);
* **delay** ``delay_ms`` plus a uniform ``+- jitter_ms``. The queue is a FIFO per
  direction: jitter varies the delay but never reorders (a datagram is never sent before
  the one received before it);
* **reorder** ``P``: this datagram is held ``reorder_ms`` longer (outside the FIFO rule), so
  the datagrams received in the next ``reorder_ms`` overtake it;
* **duplicate** ``P``: a second copy is sent right after the first.

Deterministic: each direction has its own ``random.Random`` seeded from ``seed`` and the
direction's name, and every datagram draws the same amount from it whatever its fate, so the
``k``-th datagram of a direction meets the same faults for the same seed (a real-time run
differs only in how many datagrams arrive, and when).

The relay runs for ``duration_s`` and stops by itself (or on :meth:`Netem.stop`, SIGINT,
SIGTERM); datagrams still queued then are counted as ``pending_at_stop`` and not sent.
Counters per direction: ``received``, ``forwarded`` (datagrams sent, duplicates included),
``dropped`` (loss and cut), ``cut`` (of those, in the cut window), ``duplicated``,
``reordered``, ``corrupted``, ``no_peer``, ``send_errors``, ``pending_at_stop``.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import heapq
import ipaddress
import json
import math
import os
import random
import select
import signal
import socket
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any

TO_APP, TO_SITL = "to_app", "to_sitl"
DIRECTIONS = ("both", TO_APP, TO_SITL)
MAX_DATAGRAM = 65535
EXIT_OK, EXIT_USAGE = 0, 2


class NetemError(ValueError):
    """A bad configuration value; the message names it."""


@dataclass(frozen=True)
class NetemConfig:
    """What the relay does. Probabilities are 0..1, times in ms or s as named."""

    listen: str = "127.0.0.1:14540"
    forward: str = "127.0.0.1:14541"
    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = 10.0
    corrupt: float = 0.0
    cut_at_s: float | None = None
    cut_for_s: float = 0.0
    seed: int = 0
    duration_s: float = 600.0
    direction: str = "both"

    def validate(self) -> None:
        """Raise :class:`NetemError` naming the first bad value."""
        for name in ("listen", "forward"):
            loopback_address(getattr(self, name), name)
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise NetemError(f"{name} = {v!r}: must be a probability in [0, 1]")
        for name in ("delay_ms", "jitter_ms", "reorder_ms", "cut_for_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise NetemError(f"{name} = {v!r}: must be >= 0")
        if self.cut_at_s is not None and not (math.isfinite(self.cut_at_s)
                                              and self.cut_at_s >= 0.0):
            raise NetemError(f"cut_at_s = {self.cut_at_s!r}: must be >= 0")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise NetemError(f"duration_s = {self.duration_s!r}: must be > 0 (the relay is "
                             f"bounded)")
        if self.direction not in DIRECTIONS:
            raise NetemError(f"direction = {self.direction!r}: must be one of "
                             f"{', '.join(DIRECTIONS)}")
        if loopback_address(self.listen, "listen") == loopback_address(self.forward,
                                                                       "forward"):
            raise NetemError(f"forward = {self.forward!r}: must differ from listen")

    def applies(self, direction: str) -> bool:
        """Whether the random faults apply to ``direction`` (the cut always does)."""
        return self.direction in ("both", direction)


def loopback_address(value: str, what: str = "address") -> tuple[str, int]:
    """``"127.0.0.1:PORT"`` -> ``("127.0.0.1", PORT)``; anything not on loopback is refused."""
    host, sep, port_s = str(value).rpartition(":")
    if not sep:
        raise NetemError(f"{what} = {value!r}: must be HOST:PORT on loopback, "
                         f"e.g. 127.0.0.1:14540")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise NetemError(f"{what} = {value!r}: {host!r} is not an IP address; netem relays "
                         f"on loopback only (127.0.0.0/8)") from None
    if ip.version != 4 or not ip.is_loopback:
        raise NetemError(f"{what} = {value!r}: {host} is not an IPv4 loopback address; "
                         f"netem relays on loopback only (127.0.0.0/8)")
    try:
        port = int(port_s)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise NetemError(f"{what} = {value!r}: port must be 1..65535")
    return host, port


@dataclass
class Counters:
    """What happened to the datagrams of one direction."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    cut: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    no_peer: int = 0
    send_errors: int = 0
    pending_at_stop: int = 0


@dataclass
class _Direction:
    name: str
    rng: random.Random
    counters: Counters = field(default_factory=Counters)
    fifo_due: float = -math.inf  # due time of the latest in-order datagram


class Netem:
    """The relay. Binds its sockets at construction; :meth:`run` blocks until the end."""

    def __init__(self, cfg: NetemConfig) -> None:
        cfg.validate()
        self.cfg = cfg
        self.listen_addr = loopback_address(cfg.listen, "listen")
        self.forward_addr = loopback_address(cfg.forward, "forward")
        self.dirs = {d: _Direction(d, random.Random(f"netem:{cfg.seed}:{d}"))
                     for d in (TO_APP, TO_SITL)}
        self.sitl_peer: tuple[str, int] | None = None
        self.app_peer: tuple[str, int] = self.forward_addr
        self._queue: list[tuple[float, int, str, bytes]] = []  # (due, seq, direction, data)
        self._seq = 0
        self._stop = False
        self.t0: float | None = None
        self.sitl_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.app_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sitl_sock.bind(self.listen_addr)
            self.app_sock.bind((self.forward_addr[0], 0))
        except OSError:
            self.close()
            raise
        for s in (self.sitl_sock, self.app_sock):
            s.setblocking(False)

    # ------------------------------------------------------------------ public
    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """Counters per direction (``to_app``, ``to_sitl``)."""
        return {d: asdict(x.counters) for d, x in self.dirs.items()}

    @property
    def app_side_port(self) -> int:
        """The port the app sees the relay's datagrams come from."""
        return int(self.app_sock.getsockname()[1])

    def stop(self) -> None:
        """Ask :meth:`run` to return (from a signal handler or another thread)."""
        self._stop = True

    def close(self) -> None:
        for s in (self.sitl_sock, self.app_sock):
            with contextlib.suppress(OSError):
                s.close()

    def run(self) -> dict[str, dict[str, int]]:
        """Relay until ``duration_s`` has passed (or :meth:`stop`); returns the counters."""
        self.t0 = t0 = time.monotonic()
        end = t0 + self.cfg.duration_s
        socks = [self.sitl_sock, self.app_sock]
        try:
            while not self._stop:
                now = time.monotonic()
                if now >= end:
                    break
                wait = min(end - now, 0.1)
                if self._queue:
                    wait = min(wait, max(0.0, self._queue[0][0] - now))
                try:
                    ready, _, _ = select.select(socks, [], [], wait)
                except InterruptedError:  # pragma: no cover - PEP 475 retries select
                    ready = []
                for s in ready:
                    self._drain(s)
                self._send_due(time.monotonic())
        finally:
            for _, _, d, _ in self._queue:
                self.dirs[d].counters.pending_at_stop += 1
            self._queue.clear()
        return self.counters

    # ------------------------------------------------------------------ internals
    def _drain(self, s: socket.socket) -> None:
        for _ in range(1000):
            try:
                data, addr = s.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send: not fatal
                continue
            now = time.monotonic()
            if s is self.sitl_sock:
                self.sitl_peer = addr
                self._arrive(TO_APP, data, now)
            else:
                self.app_peer = addr
                self._arrive(TO_SITL, data, now)

    def _arrive(self, direction: str, data: bytes, now: float) -> None:
        cfg = self.cfg
        d = self.dirs[direction]
        c = d.counters
        c.received += 1
        rng = d.rng
        # A fixed number of draws per datagram: the k-th datagram's fate depends only on k.
        u_loss, u_corrupt, u_jitter = rng.random(), rng.random(), rng.random()
        u_reorder, u_dup, sub_seed = rng.random(), rng.random(), rng.getrandbits(64)
        assert self.t0 is not None
        t = now - self.t0
        if cfg.cut_at_s is not None and cfg.cut_at_s <= t < cfg.cut_at_s + cfg.cut_for_s:
            c.dropped += 1
            c.cut += 1
            return
        if not cfg.applies(direction):
            self._push(now, direction, data)
            return
        if u_loss < cfg.loss:
            c.dropped += 1
            return
        if u_corrupt < cfg.corrupt and data:
            data = corrupt_bytes(data, random.Random(sub_seed))
            c.corrupted += 1
        delay_s = max(0.0, cfg.delay_ms + (2.0 * u_jitter - 1.0) * cfg.jitter_ms) * 1e-3
        due = now + delay_s
        if u_reorder < cfg.reorder:
            c.reordered += 1
            due += cfg.reorder_ms * 1e-3  # held back, outside the FIFO: later ones overtake
        else:
            due = max(due, d.fifo_due)
            d.fifo_due = due
        self._enqueue(due, direction, data)
        if u_dup < cfg.duplicate:
            c.duplicated += 1
            self._enqueue(due, direction, data)

    def _push(self, now: float, direction: str, data: bytes) -> None:
        d = self.dirs[direction]
        due = max(now, d.fifo_due)
        d.fifo_due = due
        self._enqueue(due, direction, data)

    def _enqueue(self, due: float, direction: str, data: bytes) -> None:
        self._seq += 1
        heapq.heappush(self._queue, (due, self._seq, direction, data))

    def _send_due(self, now: float) -> None:
        q = self._queue
        while q and q[0][0] <= now:
            _, _, direction, data = heapq.heappop(q)
            c = self.dirs[direction].counters
            peer: tuple[str, int] | None
            if direction == TO_APP:
                sock, peer = self.app_sock, self.app_peer
            else:
                sock, peer = self.sitl_sock, self.sitl_peer
            if peer is None:
                c.no_peer += 1
                continue
            try:
                sock.sendto(data, peer)
                c.forwarded += 1
            except OSError:  # the peer is not listening (yet): UDP loses it
                c.send_errors += 1


def corrupt_bytes(data: bytes, rng: random.Random) -> bytes:
    """``data`` with 1 to 3 distinct random bytes XORed with a random non-zero byte."""
    buf = bytearray(data)
    n = 1 + rng.randrange(min(3, len(buf)))
    for i in rng.sample(range(len(buf)), n):
        buf[i] ^= rng.randrange(1, 256)
    return bytes(buf)


def format_counters(counters: dict[str, dict[str, int]]) -> str:
    """One line per direction."""
    lines = []
    for d, c in counters.items():
        lines.append(f"netem: {d}: " + ", ".join(f"{k} {v}" for k, v in c.items()))
    return "\n".join(lines)


# ---------------------------------------------------------------------- command line

def build_parser() -> argparse.ArgumentParser:
    from offboard.cli import Parser  # one-line usage errors, as the other commands

    p = Parser(
        prog="offboard netem",
        description="Fault-injection UDP relay between the app and the SITL, on loopback "
                    "only. The SITL sends to --listen (offboard sitl --connect "
                    "udpout:127.0.0.1:LISTEN); the relay forwards to --forward, where the app "
                    "listens (udpin:127.0.0.1:FORWARD), and sends the app's replies back to "
                    "the SITL.")
    p.add_argument("--listen", required=True, metavar="127.0.0.1:PORT",
                   help="where the SITL sends to")
    p.add_argument("--forward", required=True, metavar="127.0.0.1:PORT",
                   help="where the app listens")
    p.add_argument("--loss", type=float, default=0.0, metavar="P", help="drop probability")
    p.add_argument("--delay", type=float, default=0.0, metavar="MS", help="one-way delay (ms)")
    p.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                   help="uniform +- jitter on the delay (ms); order is kept")
    p.add_argument("--duplicate", type=float, default=0.0, metavar="P",
                   help="duplicate probability")
    p.add_argument("--reorder", type=float, default=0.0, metavar="P",
                   help="probability that a datagram is held --reorder-gap ms longer")
    p.add_argument("--reorder-gap", type=float, default=10.0, metavar="MS",
                   help="extra hold of a reordered datagram (default 10 ms)")
    p.add_argument("--corrupt", type=float, default=0.0, metavar="P",
                   help="probability of flipping 1-3 random bytes of a datagram")
    p.add_argument("--cut-at", type=float, default=None, metavar="S",
                   help="start of a full cut (both ways), seconds from the relay's start")
    p.add_argument("--cut-for", type=float, default=0.0, metavar="S", help="cut length (s)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed")
    p.add_argument("--duration", type=float, default=600.0, metavar="S",
                   help="stop after this many seconds (default 600)")
    p.add_argument("--direction", choices=DIRECTIONS, default="both",
                   help="where loss/delay/jitter/duplicate/reorder/corrupt apply (the cut "
                        "is always both ways)")
    p.add_argument("--stats", default=None, metavar="FILE",
                   help="also write the counters to FILE as JSON at exit")
    p.add_argument("--quiet", action="store_true", help="no start line")
    return p


def config_from_args(a: argparse.Namespace) -> NetemConfig:
    return NetemConfig(listen=a.listen, forward=a.forward, loss=a.loss, delay_ms=a.delay,
                       jitter_ms=a.jitter, duplicate=a.duplicate, reorder=a.reorder,
                       reorder_ms=a.reorder_gap, corrupt=a.corrupt, cut_at_s=a.cut_at,
                       cut_for_s=a.cut_for, seed=a.seed, duration_s=a.duration,
                       direction=a.direction)


def open_stats(path: str) -> Any:
    """Open ``--stats FILE`` for writing at the start (nothing written yet), so a path that
    cannot be written is refused before relaying. Non-blocking open: a FIFO without a
    reader is refused (ENXIO) instead of hanging. Raises :class:`NetemError`."""
    if not path or path.endswith(("/", os.sep)):
        raise NetemError(f"--stats {path!r}: allowed a file name")
    if os.path.isdir(path):
        raise NetemError(f"--stats {path!r}: is a directory; allowed a file name")
    flags = (os.O_WRONLY | os.O_CREAT | getattr(os, "O_NONBLOCK", 0)
             | getattr(os, "O_NOCTTY", 0))
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        why = ("a FIFO with no reader" if exc.errno == errno.ENXIO
               else exc.strerror or str(exc))
        raise NetemError(f"--stats {path!r}: cannot be written ({why}); allowed a "
                         f"writable file") from None
    with contextlib.suppress(OSError, AttributeError):  # blocking writes from here on
        os.set_blocking(fd, True)
    return os.fdopen(fd, "w")


def write_stats(f: Any, cfg: NetemConfig, counters: dict[str, dict[str, int]]) -> None:
    """The counters as JSON into the file :func:`open_stats` opened (replacing it)."""
    with f:
        with contextlib.suppress(OSError):  # a device or pipe cannot be truncated
            f.truncate(0)
        json.dump({"config": asdict(cfg), "counters": counters}, f, indent=1)


def main(argv: list[str] | None = None) -> int:
    """``offboard netem ...``; returns the exit code (2 for a bad option)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["--"]:  # ``offboard netem -- --listen ...`` passes the separator on
        args = args[1:]
    try:
        a = build_parser().parse_args(args)
    except SystemExit as exc:  # argparse: usage errors exit 2, --help exits 0
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    try:
        cfg = config_from_args(a)
        cfg.validate()
    except NetemError as exc:
        print(f"error: netem: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        relay = Netem(cfg)
    except OSError as exc:
        print(f"error: netem: cannot bind {cfg.listen}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    stats = None
    if a.stats is not None:
        try:
            stats = open_stats(a.stats)
        except NetemError as exc:
            relay.close()
            print(f"error: netem: {exc}", file=sys.stderr)
            return EXIT_USAGE
    old: dict[int, Any] = {}
    with contextlib.suppress(ValueError):  # not in the main thread: no handlers
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: relay.stop())
    if not a.quiet:
        print(f"netem: relaying {cfg.listen} <-> {cfg.forward} (from port "
              f"{relay.app_side_port}) for {cfg.duration_s:g} s: loss {cfg.loss:g}, delay "
              f"{cfg.delay_ms:g} +- {cfg.jitter_ms:g} ms, duplicate {cfg.duplicate:g}, "
              f"reorder {cfg.reorder:g}, corrupt {cfg.corrupt:g}, cut "
              f"{'none' if cfg.cut_at_s is None else f'{cfg.cut_at_s:g} s + {cfg.cut_for_s:g} s'}"
              f", direction {cfg.direction}, seed {cfg.seed}", flush=True)
    try:
        counters = relay.run()
    finally:
        relay.close()
        for signum, h in old.items():
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(signum, h)
    print(format_counters(counters), flush=True)
    if stats is not None:
        try:
            write_stats(stats, cfg, counters)
        except OSError as exc:
            print(f"error: netem: --stats {a.stats!r}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_USAGE
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
