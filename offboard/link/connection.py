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
forged frame cannot lock a sender out (see :func:`guard_stream_timestamps`).

The transport's parts are functions that the bundled SITL's server uses as well:
:func:`open_connection` (URL, robust parsing, loopback binding), :func:`setup_signing`
(signing, the replay guard, rejections counted), :func:`wait_readable` and
:func:`read_datagrams` (wait, then read without blocking), :func:`parse_datagram` (one
parse per datagram, a partial frame dropped).
"""

from __future__ import annotations

import contextlib
import os
import select
import struct
import time
from collections.abc import Collection, Iterator, MutableMapping, Sequence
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

    In lockstep the two processes answer each other in strict turn; a process that
    blocks in select() between turns pays the wake-up of an idle CPU (tens of
    microseconds on a VM) twice a tick. Spinning for a bounded time, then blocking,
    keeps both CPUs awake while the exchange runs and costs nothing once it stops.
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
    send (so any host could talk to it). Errors are pymavlink's / the OS's, unwrapped.
    """
    dev, baud = url.rsplit(",", 1) if "," in url else (url, "115200")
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


def setup_signing(conn: Any, key: bytes, counters: MutableMapping[str, int],
                  counter: str = "rx_unsigned_rejected", link_id: int | None = None,
                  allow_unsigned: Collection[int] = ()) -> None:
    """Sign every frame ``conn`` sends with ``key``, accept only frames correctly signed
    with it, and guard the replay timestamps (:func:`guard_stream_timestamps`).

    A frame dropped for its signature (unsigned, or signed with another key) counts in
    ``counters[counter]``; the message ids in ``allow_unsigned`` may come unsigned.
    ``link_id`` None lets pymavlink number the link.
    """
    def allow(mav: Any, msg_id: int) -> bool:
        if msg_id in allow_unsigned:
            return True
        counters[counter] += 1
        return False

    conn.setup_signing(key, sign_outgoing=True, link_id=link_id, allow_unsigned_callback=allow)
    guard_stream_timestamps(conn.mav)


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


def read_datagrams(conn: Any, udp: bool, max_reads: int) -> Iterator[bytes]:
    """What is waiting on ``conn``, without blocking: each UDP datagram, or each chunk of a
    stream (up to 4096 bytes), until a read returns nothing or fails, at most
    ``max_reads`` reads."""
    recv = conn.recv
    for _ in range(max_reads):
        try:
            data = recv() if udp else recv(4096)
        except (OSError, ValueError):
            return
        if not data:
            return
        yield data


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
    """One MAVLink endpoint with counters, optional tlog and optional signing."""

    def __init__(self, url: str, sysid: int, compid: int, tlog_path: str | None = None,
                 signing_key: bytes | None = None, link_id: int = 0) -> None:
        self.url = url
        try:
            self.conn = open_connection(url, sysid, compid)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {url}: {getattr(exc, 'strerror', None) or exc}") from None
        except Exception as exc:  # pyserial raises its own SerialException
            raise LinkError(f"cannot open {url}: {exc}") from None
        self.mav = self.conn.mav
        self.sysid = sysid
        self.compid = compid
        self.counters = {"rx_msgs": 0, "rx_bad": 0, "tx_msgs": 0, "rx_bytes": 0,
                         "rx_unsigned_rejected": 0}
        self._tlog = open(tlog_path, "wb") if tlog_path else None  # noqa: SIM115
        self._is_udp = isinstance(self.conn, mavutil.mavudp)
        # fast ODOMETRY decoding: UDP (one datagram, whole frames) and no signing to check
        self._fast = FAST_ODOMETRY and self._is_udp and signing_key is None
        self._fast_tx = FAST_ENCODE and signing_key is None
        if signing_key is not None:
            setup_signing(self.conn, signing_key, self.counters, link_id=link_id)

    def fileno(self) -> int | None:
        """The file descriptor to wait on, if the transport has one."""
        return getattr(self.conn, "fd", None)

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
        for data in read_datagrams(self.conn, udp, 2000):
            counters["rx_bytes"] += len(data)
            if self._fast and data[0] == MAGIC_V2:
                m = decode_odometry(data)  # the state message, every tick: skip pymavlink
                if m is not None:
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
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    counters["rx_bad"] += 1
                    continue
                counters["rx_msgs"] += 1
                if self._tlog is not None:
                    self._tlog.write(_stamp() + m.get_msgbuf())
                out.append(m)
        return out

    def send(self, msg: Any) -> None:
        """Encode and write one message (and log it)."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        with contextlib.suppress(OSError):
            self.conn.write(buf)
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
        with contextlib.suppress(OSError):
            self.conn.write(buf)
        self.counters["tx_msgs"] += 1
        if self._tlog is not None:
            self._tlog.write(_stamp() + buf)

    def flush_log(self) -> None:
        """Flush the tlog to the OS."""
        if self._tlog is not None:
            self._tlog.flush()

    def close(self) -> None:
        """Close the tlog and the transport."""
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        with contextlib.suppress(OSError):
            self.conn.close()


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or a name) is on the loopback network."""
    import ipaddress
    import socket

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


def guard_stream_timestamps(mav: Any) -> None:
    """Keep a signed stream's replay timestamp only when the frame's signature is good.

    pymavlink's ``check_signature`` stores the timestamp of a stream (link id, sysid,
    compid) before it checks the signature, so one forged frame (any key, the real
    sender's ids, a timestamp near 2**48) makes every later genuine frame of that
    stream "old" and locks the sender out for good. This wraps the parser's check so
    a failed check leaves the stream's timestamp as it was.
    """
    check = mav.check_signature

    def checked(msgbuf: Any, src_system: int, src_component: int) -> bool:
        stamps = mav.signing.stream_timestamps
        key = (msgbuf[-13], src_system, src_component)
        before = stamps.get(key)
        ok = bool(check(msgbuf, src_system, src_component))
        if not ok:
            if before is None:
                stamps.pop(key, None)
            else:
                stamps[key] = before
        return ok

    mav.check_signature = checked


__all__ = ["BUSY_POLL_S", "Link", "LinkError", "default_busy_poll_s", "guard_stream_timestamps",
           "is_loopback", "mavlink", "open_connection", "parse_datagram", "read_datagrams",
           "reset_parser", "setup_signing", "wait_readable"]
