"""A MAVLink connection that reads every message once and never waits without a timeout.

Wraps a pymavlink connection URL (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``,
a serial device with ``,BAUD``). ``poll(timeout_s)`` waits at most
``timeout_s`` for input and returns every decoded message that arrived, in
order; nothing is filtered away (unlike a ``recv_match`` loop). Bad frames
are counted, not raised (``rx_bad`` counts every dropped frame, including those
rejected for their signature, which ``rx_unsigned_rejected`` counts as well). On
UDP a datagram is a whole number of frames: a partial frame left at its end
(truncated, or a length byte that lies) is counted and dropped, so it cannot
swallow the next datagram. Every received and sent message can be written to a
``.tlog`` (pymavlink's format: 8-byte big-endian microseconds, then the raw
frame), which pymavlink's tools read.

With a signing key, only correctly signed MAVLink 2 frames are accepted, and a
forged frame cannot lock a sender out (see :func:`guard_stream_timestamps`); the last
signing timestamp can be kept across runs (:class:`SigningState`, see :func:`setup_signing`).

One peer on UDP. pymavlink's ``udpin`` sends to every address it ever heard from. Here the
address of the first datagram with a valid frame from the expected peer is the link's one
peer (:func:`pin_peer`): the only one a ``udpin`` sends to (none before), and the only one
the Link hears; a datagram from another is parsed and counted, its messages dropped
(``rx_foreign``). ``udpin`` binds exclusively (no ``SO_REUSEADDR``): a second process gets
"address in use" instead of the stream.

The transport's parts are functions that the bundled SITL's server uses as well:
:func:`open_connection` (URL, robust parsing, loopback binding, exclusive ``udpin``),
:func:`setup_signing` (signing, replay guard, rejections counted, kept timestamp),
:func:`wait_readable` and :func:`recv_datagrams` (wait, then read without blocking, with the
sources), :func:`pin_peer`, :func:`parse_datagram` (one parse per datagram).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import ipaddress
import os
import select
import socket
import stat
import struct
import sys
import time
from collections.abc import Collection, Iterator, MutableMapping, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.fastcodec import (
    FAST_ENCODE,
    FAST_ODOMETRY,
    MAGIC_V2,
    decode_odometry,
    encode_attitude_target,
)

BUSY_POLL_S = 0.002


def default_busy_poll_s() -> float:
    """How long a lockstep loop spins on its socket before it blocks: BUSY_POLL_S when
    this process may run on two or more CPUs, else 0 (spinning on one CPU would starve
    the peer it waits for).

    In lockstep the two processes answer each other in strict turn; one that blocks in
    select() between turns pays an idle CPU's wake-up (tens of microseconds on a VM) twice a
    tick. Spinning a bounded time, then blocking, keeps both CPUs awake while the exchange
    runs and costs nothing once it stops.
    """
    try:
        ncpu = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        ncpu = os.cpu_count() or 1
    return BUSY_POLL_S if ncpu >= 2 else 0.0


class LinkError(Exception):
    """The link cannot be opened or used; the message names the URL."""


def open_connection(url: str, sysid: int, compid: int, bind: str | None = None) -> Any:
    """A pymavlink connection for ``url`` (``DEVICE,BAUD`` for a serial port), sending as
    ``sysid``/``compid`` in the common dialect, with robust parsing and no reconnecting.

    A ``udpout:`` socket is bound to ``bind`` (``HOST:PORT``) when given; otherwise a UDP
    client (``udpout:``, ``udpbcast:``) that sends to a loopback address is bound to an
    ephemeral port on 127.0.0.1, where the kernel would bind every interface at the first
    send (so any host could talk to it). A UDP server (``udpin:``, ``udp:``) binds without
    the ``SO_REUSEADDR`` pymavlink sets (EADDRINUSE rather than a shared port). Errors are
    pymavlink's / the OS's, unwrapped.
    """
    dev, baud = url.rsplit(",", 1) if "," in url else (url, "115200")
    server = next((dev[len(p):] for p in ("udpin:", "udp:") if dev.startswith(p)), None)
    if server is not None:
        return _exclusive_udp_server(server, sysid, compid)
    conn = mavutil.mavlink_connection(dev, baud=int(baud), source_system=sysid,
                                      source_component=compid, dialect="common",
                                      autoreconnect=False)
    if isinstance(conn, mavutil.mavudp) and not conn.udp_server:
        if bind and not conn.broadcast:
            host, port = bind.rsplit(":", 1)
            conn.port.bind((host, int(port)))
        elif is_loopback(conn.destination_addr[0]):
            with contextlib.suppress(OSError):  # already bound (pymavlink on Windows)
                conn.port.bind(("127.0.0.1", 0))
    conn.mav.robust_parsing = True
    return conn


def _exclusive_udp_server(addr: str, sysid: int, compid: int) -> Any:
    """pymavlink's ``udpin:ADDR`` on a socket bound to ADDR without ``SO_REUSEADDR``: a
    client connection (it binds nothing but on Windows) given a server's socket."""
    conn = mavutil.mavlink_connection("udpout:" + addr, source_system=sysid,
                                      source_component=compid, dialect="common",
                                      autoreconnect=False)
    conn.port.close()
    conn.port = sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(conn.destination_addr)
    except (OSError, OverflowError):
        sock.close()
        raise
    sock.setblocking(False)
    conn.fd, conn.udp_server, conn.mav.robust_parsing = sock.fileno(), True, True
    return conn


def pin_peer(conn: Any, addr: Any) -> None:
    """Make ``addr`` the one destination of the UDP ``conn``: a ``udpin`` sends to it alone
    (read with :func:`recv_datagrams`, pymavlink learns no other), a ``udpbcast`` turns
    unicast to it; a ``udpout`` keeps its destination."""
    if conn.udp_server:
        conn.clients = {addr}
        conn.clients_last_alive = {addr: time.time()}
    elif conn.broadcast:
        conn.last_address = addr


SIGNING_EPOCH_S = 1420070400  # signing timestamps: 10 us units since 2015-01-01 UTC
SIGNING_SAVE_S = 30.0  # a kept timestamp is written at most this often (ArduPilot's), and at exit
_STAMP_MAX = 2**48 - 1


def signing_now() -> int:
    """The wall clock as a MAVLink 2 signing timestamp."""
    return int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


def signing_state_path(key: bytes, role: str) -> Path:
    """The default file of ``role``'s ("app", "sitl") last signing timestamp with ``key``: in
    ``$XDG_STATE_HOME/offboard`` (or ``~/.local/state/offboard``), named by a fingerprint."""
    base = os.environ.get("XDG_STATE_HOME") or os.path.expanduser("~/.local/state")
    fp = hashlib.sha256(b"offboard signing state\0" + key).hexdigest()[:16]
    return Path(base) / "offboard" / f"signing-{role}-{fp}.stamp"


class SigningState:
    """The last signing timestamp used with one key, kept in a file across runs (as ArduPilot
    keeps it; pymavlink keeps none, so a capture replays after a restart). One number; a
    missing file reads 0, a bad one 0 with a warning. Only raised, written atomically (mode
    0600); a failed write is warned about once and the run goes on."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.saved = self._load()
        self._last_save = time.monotonic()
        self._warned = False

    def _load(self) -> int:
        text = ""
        try:
            fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
            try:  # never a FIFO or a device: no hang, no endless read
                if stat.S_ISREG(os.fstat(fd).st_mode):
                    text = os.read(fd, 64).decode("ascii", "replace").strip()
            finally:
                os.close(fd)
        except FileNotFoundError:
            return 0
        except OSError:
            pass
        if not text.isdigit() or int(text) > _STAMP_MAX:
            print(f"warning: signing state {self.path}: not a timestamp; ignored",
                  file=sys.stderr, flush=True)
            return 0
        return int(text)

    def save(self, stamp: int) -> None:
        """Keep ``stamp`` if it is above what is kept."""
        self._last_save = time.monotonic()
        if stamp <= self.saved:
            return
        tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
            with open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as f:
                f.write(f"{min(stamp, _STAMP_MAX)}\n")
            os.replace(tmp, self.path)
            self.saved = stamp
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            if not self._warned:
                self._warned = True
                print(f"warning: signing state {self.path}: cannot be written "
                      f"({exc.strerror or exc})", file=sys.stderr, flush=True)

    def due(self) -> bool:
        """Whether the last save is SIGNING_SAVE_S old (time to :meth:`save` again)."""
        return time.monotonic() - self._last_save >= SIGNING_SAVE_S


def advance_signing_clock(mav: Any) -> None:
    """Raise ``mav``'s outgoing signing timestamp to the wall clock (pymavlink counts frames
    up from its start: a peer's replay floor would find a long-running sender old)."""
    mav.signing.timestamp = max(mav.signing.timestamp, signing_now())


def setup_signing(conn: Any, key: bytes, counters: MutableMapping[str, int],
                  counter: str = "rx_unsigned_rejected", link_id: int | None = None,
                  allow_unsigned: Collection[int] = (), state: SigningState | None = None,
                  replay_floor: bool = False) -> int:
    """Sign every frame ``conn`` sends with ``key``, accept only frames correctly signed
    with it, and guard the replay timestamps (:func:`guard_stream_timestamps`).

    A frame dropped for its signature (unsigned, another key, replayed) counts in
    ``counters[counter]``; the ids in ``allow_unsigned`` may come unsigned. ``link_id``
    None lets pymavlink number the link. Signing starts at max(wall clock, ``state``'s kept
    timestamp + 1); with ``replay_floor`` every stream's first frame must be newer than that
    (pymavlink takes one a minute old): no capture replays at a restarted process.
    """
    def allow(mav: Any, msg_id: int) -> bool:
        if msg_id in allow_unsigned:
            return True
        counters[counter] += 1
        return False

    start = max(signing_now(), state.saved + 1 if state is not None else 0)
    conn.setup_signing(key, sign_outgoing=True, link_id=link_id, allow_unsigned_callback=allow,
                       initial_timestamp=start)
    counters.setdefault("rx_replay_rejected", 0)
    guard_stream_timestamps(conn.mav, floor=start if replay_floor else None, counters=counters)
    return start


def wait_readable(fds: Sequence[int], timeout_s: float) -> None:
    """Wait up to ``timeout_s`` until one of ``fds`` is readable (sleep if there is none)."""
    if timeout_s > 0.0:
        if fds:
            try:
                select.select(fds, [], [], timeout_s)
            except (OSError, ValueError):
                time.sleep(timeout_s)
        else:
            time.sleep(timeout_s)


def recv_datagrams(conn: Any, udp: bool, max_reads: int) -> Iterator[tuple[bytes, Any]]:
    """What is waiting on ``conn``, without blocking: each UDP datagram with its source
    address (read from the socket: pymavlink's ``recv`` would make every sender a
    destination), or each chunk of a stream (up to 4096 bytes) with None, until a read
    returns nothing or fails, at most ``max_reads`` reads."""
    read = conn.port.recvfrom if udp else (lambda n: (conn.recv(n), None))
    for _ in range(max_reads):
        try:
            data, addr = read(65535 if udp else 4096)
        except (OSError, ValueError):
            return
        if not data:
            return
        yield data, addr


def parse_datagram(mav: Any, data: bytes, udp: bool,
                   count_leftover_after_error: bool = False) -> tuple[Sequence[Any], int]:
    """Parse one datagram (or stream chunk) once: ``(messages, frames dropped)``.

    The messages include pymavlink's BAD_DATA ones, for the caller to count. A parser
    exception drops what was read (1). On UDP a datagram is a whole number of frames: a
    partial frame left at its end (truncated, or a length byte that lies) is dropped (1)
    and the parser reset, so it cannot swallow the next datagram. After an exception the
    leftover counts apart only with ``count_leftover_after_error`` (the SITL's rule: 1 or
    2); else the datagram counts once and its leftover goes with it (the app's rule).
    """
    try:
        msgs = mav.parse_buffer(data)
    except Exception:  # pymavlink raises on some malformed input
        if not udp:
            return (), 1
        if not count_leftover_after_error:
            reset_parser(mav)
            return (), 1
        dropped, msgs = 1, None
    else:
        dropped = 0
    if udp and mav.buf_index < len(mav.buf):
        dropped += 1
        reset_parser(mav)
    return msgs or (), dropped


class Link:
    """One MAVLink endpoint with counters, optional tlog and optional signing.

    ``peer``: the (sysid, compid) whose first valid frame pins the UDP peer (compid 0: any;
    None: any sender), ``peer_addr`` once known. ``signing_state``: the file that keeps the
    last signing timestamp (:class:`SigningState`)."""

    def __init__(self, url: str, sysid: int, compid: int, tlog_path: str | None = None,
                 signing_key: bytes | None = None, link_id: int = 0,
                 peer: tuple[int, int] | None = None,
                 signing_state: str | os.PathLike[str] | None = None) -> None:
        self.url = url
        try:
            self.conn = open_connection(url, sysid, compid)
        except (OSError, ValueError) as exc:
            why = getattr(exc, "strerror", None) or exc
            if getattr(exc, "errno", None) == errno.EADDRINUSE:
                why = f"address in use: another process holds port {url.rsplit(':', 1)[-1]}"
            raise LinkError(f"cannot open {url}: {why}") from None
        except Exception as exc:  # pyserial raises its own SerialException
            raise LinkError(f"cannot open {url}: {exc}") from None
        self.mav = self.conn.mav
        self.sysid, self.compid = sysid, compid
        self.counters = {"rx_msgs": 0, "rx_bad": 0, "tx_msgs": 0, "rx_bytes": 0,
                         "rx_unsigned_rejected": 0, "rx_foreign": 0, "tx_no_peer": 0}
        self._tlog = open(tlog_path, "wb") if tlog_path else None  # noqa: SIM115
        self._is_udp = isinstance(self.conn, mavutil.mavudp)
        self.peer = peer
        self.peer_addr: Any = None
        self._routed = not (self._is_udp and self.conn.udp_server)  # udpin: once pinned
        # fast ODOMETRY decoding: UDP (one datagram, whole frames) and no signing to check
        self._fast = FAST_ODOMETRY and self._is_udp and signing_key is None
        self._fast_tx = FAST_ENCODE and signing_key is None
        self._signing_state = (SigningState(signing_state) if signing_key is not None
                               and signing_state is not None else None)
        if signing_key is not None:
            setup_signing(self.conn, signing_key, self.counters, link_id=link_id,
                          state=self._signing_state)

    def fileno(self) -> int | None:
        """The file descriptor to wait on, if the transport has one."""
        return getattr(self.conn, "fd", None)

    def _pin(self, addr: Any, sysid: int, compid: int) -> Any:
        """Pin ``addr`` if a valid frame from it is the peer's; the peer's address or None."""
        p = self.peer
        if p is None or (sysid == p[0] and p[1] in (0, compid)):
            self.peer_addr, self._routed = addr, True
            pin_peer(self.conn, addr)
        return self.peer_addr

    def poll(self, timeout_s: float, until_state: bool = False) -> list[Any]:
        """Wait up to ``timeout_s`` for input; return all messages received, in order.

        With ``until_state`` it returns as soon as it has decoded a state (ODOMETRY) by the
        fast path; what arrived after it stays queued for the next call (lockstep's
        critical path skips the empty read that would end the loop)."""
        if timeout_s > 0.0:
            fd = self.fileno()
            wait_readable(() if fd is None else (fd,), timeout_s)
        out: list[Any] = []
        counters = self.counters
        udp = self._is_udp
        peer_addr = self.peer_addr
        for data, addr in recv_datagrams(self.conn, udp, 2000):
            counters["rx_bytes"] += len(data)
            foreign = peer_addr is not None and addr != peer_addr
            if self._fast and not foreign and data[0] == MAGIC_V2:
                m = decode_odometry(data)  # the state message, every tick: skip pymavlink
                if m is not None:
                    if peer_addr is None:
                        peer_addr = self._pin(addr, m._sys, m._comp)
                    counters["rx_msgs"] += 1
                    if self._tlog is not None:
                        self._tlog.write(_stamp() + data)
                    out.append(m)
                    if until_state:
                        break
                    continue
            msgs, dropped = parse_datagram(self.mav, data, udp)
            if dropped:
                counters["rx_bad"] += dropped
            if foreign:
                counters["rx_foreign"] += 1
                counters["rx_bad"] += sum(1 for m in msgs if m.get_type() == "BAD_DATA")
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    counters["rx_bad"] += 1
                    continue
                if peer_addr is None and udp:
                    peer_addr = self._pin(addr, m.get_srcSystem(), m.get_srcComponent())
                counters["rx_msgs"] += 1
                if self._tlog is not None:
                    self._tlog.write(_stamp() + m.get_msgbuf())
                out.append(m)
        if self._signing_state is not None and self._signing_state.due():
            self._signing_state.save(self.mav.signing.timestamp)
        return out

    def send(self, msg: Any) -> None:
        """Encode and write one message (and log it)."""
        if self.mav.signing.sign_outgoing:
            advance_signing_clock(self.mav)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self._write(buf)

    def _write(self, buf: bytes) -> None:
        if self._routed:
            with contextlib.suppress(OSError):
                self.conn.write(buf)
        else:
            self.counters["tx_no_peer"] += 1
        self.counters["tx_msgs"] += 1
        if self._tlog is not None:
            self._tlog.write(_stamp() + buf)

    def send_attitude_target(self, time_boot_ms: int, target: tuple[int, int], type_mask: int,
                             q: tuple[float, float, float, float],
                             rates_frd_rad_s: tuple[float, float, float],
                             thrust_norm: float) -> None:
        """SET_ATTITUDE_TARGET (the setpoint of every rate-output tick); packed by the fast
        encoder unless signing is on, the same bytes either way."""
        if not self._fast_tx:
            self.send(self.mav.set_attitude_target_encode(
                time_boot_ms, target[0], target[1], type_mask, list(q), *rates_frd_rad_s,
                thrust_norm))
            return
        mav = self.mav
        buf = encode_attitude_target(mav.seq, mav.srcSystem, mav.srcComponent, time_boot_ms,
                                     target[0], target[1], type_mask, q, rates_frd_rad_s[0],
                                     rates_frd_rad_s[1], rates_frd_rad_s[2], thrust_norm)
        mav.seq = (mav.seq + 1) % 256
        self._write(buf)

    def flush_log(self) -> None:
        """Flush the tlog to the OS."""
        if self._tlog is not None:
            self._tlog.flush()

    def close(self) -> None:
        """Keep the signing timestamp; close the tlog and the transport."""
        if self._signing_state is not None:
            self._signing_state.save(self.mav.signing.timestamp)
            self._signing_state = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        with contextlib.suppress(OSError):
            self.conn.close()


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or a name) is on the loopback network."""
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def _stamp() -> bytes:
    return struct.pack(">Q", int(time.time() * 1e6) & ~3)


def reset_parser(mav: Any) -> None:
    """Drop a pymavlink parser's buffered partial frame."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def guard_stream_timestamps(mav: Any, floor: int | None = None,
                            counters: MutableMapping[str, int] | None = None) -> None:
    """Keep a signed stream's replay timestamp only when the frame's signature is good.

    pymavlink's ``check_signature`` stores the timestamp of a stream (link id, sysid,
    compid) before it checks the signature, so one forged frame (any key, the real sender's
    ids, a timestamp near 2**48) makes every later genuine frame of that stream "old" and
    locks the sender out for good. This wraps the parser's check so a failed check leaves
    the stream's timestamp as it was. With ``floor`` a stream's first frame must be newer
    than it; a frame refused for its timestamp counts in ``counters["rx_replay_rejected"]``.
    """
    check = mav.check_signature

    def checked(msgbuf: Any, src_system: int, src_component: int) -> bool:
        stamps = mav.signing.stream_timestamps
        key = (msgbuf[-13], src_system, src_component)
        before = stamps.get(key)
        bar = before if before is not None else floor
        if bar is not None and int.from_bytes(msgbuf[-12:-6], "little") <= bar:
            if counters is not None:
                counters["rx_replay_rejected"] = counters.get("rx_replay_rejected", 0) + 1
            if before is None:
                return False  # older than this process's start: a capture replayed
        ok = bool(check(msgbuf, src_system, src_component))
        if not ok:
            if before is None:
                stamps.pop(key, None)
            else:
                stamps[key] = before
        return ok

    mav.check_signature = checked


__all__ = ["BUSY_POLL_S", "SIGNING_EPOCH_S", "SIGNING_SAVE_S", "Link", "LinkError",
           "SigningState", "advance_signing_clock", "default_busy_poll_s",
           "guard_stream_timestamps", "is_loopback", "mavlink", "open_connection",
           "parse_datagram", "pin_peer", "recv_datagrams", "reset_parser",
           "setup_signing", "signing_now", "signing_state_path", "wait_readable"]
