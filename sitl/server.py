"""The MAVLink face of the plant: telemetry out, commands and setpoints in.

Transport as PX4 SITL does it: by default the SITL sends from 127.0.0.1:14580 to
127.0.0.1:14540 (the companion's port); any pymavlink URL works instead
(``udpin:``, ``udpout:``, ``tcpin:``, a serial device). An optional second
stream (``--gcs``) serves a ground station, typically ``udpout:127.0.0.1:14550``.
MAVLink 2, sysid 1, compid 1. Every timestamp comes from sim time.

Sockets stay on loopback unless told otherwise: a ``udpout:`` link to a loopback
address with no ``bind`` (the ``--gcs`` stream, ``--bind none``) is bound to an
ephemeral port on 127.0.0.1 rather than left for the kernel to bind on every
interface at the first send. A ``udpin:`` socket is bound exclusively (no
``SO_REUSEADDR``) and has one peer: the address of the first datagram carrying a valid
frame from another system than this autopilot (pymavlink's ``udpin`` would send to every
address it ever heard from, junk included); it sends to nothing else.

Time:

* **Real time** (``speed`` x): the plant steps as the wall clock passes.
* **Lockstep**: the plant advances one controller period (the interval the companion
  asked for the state: ODOMETRY on PX4; on ArduCopter, which has no ODOMETRY, the
  LOCAL_POSITION_NED + ATTITUDE_QUATERNION pair of one time_boot_ms at the
  ATTITUDE_QUATERNION interval, sitl.streams) only after it has received the companion's
  answer to the last state it published: a setpoint (SET_ATTITUDE_TARGET with
  ``time_boot_ms`` of that state, or SET_ACTUATOR_CONTROL_TARGET with its
  ``time_usec``) or, when the companion has no setpoint to send yet, a TIMESYNC
  request whose ``ts1`` is exactly that state's time in ns. No other stamp answers,
  older or newer: the round-trip probes of a companion out of lockstep (``ts1`` its own
  clock) advance nothing, and the SITL says so once (STATUSTEXT and stderr: "answer each
  state (run --lockstep)"). Until the first answer the
  sim clock stays at 0 (the state is re-published every 0.5 s of wall time, and at once
  when a state stream is enabled), so
  a lockstep run is deterministic. If the wall-clock timeout passes first, the
  missing answer counts as setpoint loss in sim time: the SITL falls back to
  real-time pacing until answers resume.

Reading: every datagram is parsed once with ``parse_buffer`` and each message
is dispatched by type; bad CRCs, malformed frames, unknown messages and NaN
fields are counted (``counters``) and ignored. On UDP a datagram is a whole
number of frames: a partial frame left at its end (truncated, or a length byte
that lies) is counted and dropped, so it cannot swallow the next datagram.
SYS_STATUS.errors_comm carries the sum of those counts.

Signing (``signing_key``): every frame sent is signed, and only correctly signed
MAVLink 2 frames are accepted (RADIO_STATUS may come unsigned, as ArduPilot allows).
An unsigned or wrongly signed frame is dropped and counted in
``rx_unsigned_rejected``, which errors_comm includes; SYS_STATUS.errors_count1
carries it alone and errors_count2 pymavlink's count of bad signatures, and so does
the summary line on exit. A forged frame cannot lock a genuine sender out (see
:func:`offboard.link.connection.guard_stream_timestamps`). Replays: the signing
timestamp is kept per key in a small file (``signing_state``; by default
:func:`offboard.link.connection.signing_state_path` of the key), written at most every
30 s and on exit, as ArduPilot keeps it; at start the SITL signs from max(wall clock, kept
+ 1) and refuses the first frame of any stream that is not newer than that (pymavlink
takes one up to a minute old), so a capture replayed at a restarted SITL is dropped and
counted (``rx_replay_rejected`` too).

Hot path: the two messages of every lockstep exchange, ODOMETRY out and
SET_ATTITUDE_TARGET in, go through the app's hand-rolled codecs
(:func:`offboard.link.fastcodec.encode_odometry`,
:func:`offboard.link.fastcodec.decode_attitude_target`) that produce and accept
exactly what pymavlink does, at a fraction of its per-message cost; anything they
do not recognise (and everything when signing is on) takes pymavlink's path.

Transport, signing and the per-datagram parse are the app's
(:mod:`offboard.link.connection`); every MAVLink number and mode is
:mod:`offboard.link.protocol`'s. This module is the SITL's MAVLink face, one file:
transport loop, dispatch, commands, telemetry and lockstep pacing share the server's
state and clock and are cohesive.

Commands: a parameter a command does not use may be NaN (MAVSDK sends them so);
a NaN or infinite parameter a command needs gets MAV_RESULT_DENIED. NAV_TAKEOFF and
NAV_RETURN_TO_LAUNCH go to the dialect (PX4: AUTO.TAKEOFF, AUTO.RTL).

Telemetry by dialect (sitl.streams): PX4's defaults, with HOME_POSITION,
GLOBAL_POSITION_INT and GPS_RAW_INT around the home location and SYS_STATUS with the
pre-arm bit (what MAVSDK's health wants); ArduCopter streams nothing but HEARTBEAT until
asked, has no ODOMETRY, and takes intervals in whole milliseconds. STATUSTEXT goes out in
50-character chunks; with ``statustext_gcs_only`` (PX4) only to links that heartbeat as a
GCS. The default sends to every link: the app heartbeats as ONBOARD_CONTROLLER and would
otherwise hear no text.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import random
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard.geometry import rot_to_euler, rot_to_quat
from offboard.link import protocol as proto
from offboard.link.connection import (
    SigningState,
    advance_signing_clock,
    default_busy_poll_s,
    open_connection,
    parse_datagram,
    pin_peer,
    recv_datagrams,
    setup_signing,
    signing_state_path,
    wait_readable,
)
from offboard.link.fastcodec import (
    FAST_CODECS,
    FRAME_OVERHEAD,
    ODOMETRY_CHILD_FRAME,
    ODOMETRY_ESTIMATOR,
    ODOMETRY_FRAME,
    ODOMETRY_QUALITY,
    SET_ATTITUDE_TARGET_ID,
    decode_attitude_target,
    encode_odometry,
)
from offboard.link.protocol import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
)
from offboard.log import CsvLogWriter
from sitl import streams
from sitl.autopilot import AutopilotConfig, make_autopilot
from sitl.dynamics import OMEGA, POS, ROT, VEL, Plant

SYSID, COMPID = 1, 1
AUTOPILOT_UID = 0x5317  # AUTOPILOT_VERSION.uid of this SITL
EPOCH_US = 1_767_225_600_000_000  # 2026-01-01T00:00:00Z: SYSTEM_TIME is this plus sim time

# Telemetry rates (Hz) by dialect: sitl.streams (PX4's defaults here; ArduCopter sends
# nothing but HEARTBEAT until asked). SET_MESSAGE_INTERVAL changes them.
DEFAULT_RATES_HZ: dict[str, float] = {k: v for k, v in streams.PX4_RATES_HZ.items() if v}
MSG_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_RATES_HZ}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}
# With a signing key only RADIO_STATUS may come unsigned (as ArduPilot allows).
UNSIGNED_OK = frozenset({proto.MSG_RADIO_STATUS})
# Reads per connection per poll, at most (a flood cannot starve the physics).
MAX_READS_PER_POLL = 1000
# Lockstep: the longest a poll blocks, and the wall time after which a frozen state is
# re-published until the first answer.
LOCKSTEP_POLL_MAX_S = 0.5
REPUBLISH_S = 0.5
# Real time: the longest a poll blocks, and the most physics steps per catch-up.
REALTIME_POLL_MAX_S = 0.01
# Said once (STATUSTEXT, at most 50 characters) to a companion whose TIMESYNC probes
# answer no state: it is not in lockstep.
LOCKSTEP_HINT = "lockstep SITL: answer each state (run --lockstep)"
MAX_CATCHUP_STEPS = 200
TRUTH_FLUSH_S = 0.1  # the truth log reaches the OS this often (wall time)
# What SYS_STATUS reports present, enabled and healthy.
SENSORS = (proto.MAV_SYS_STATUS_SENSOR_3D_GYRO | proto.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | proto.MAV_SYS_STATUS_SENSOR_3D_MAG | proto.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | proto.MAV_SYS_STATUS_SENSOR_GPS | proto.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | proto.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
# ... and, in health only, the pre-arm checks passed (PX4 main; MAVSDK's is_armable)
PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
BATTERY_MV, BATTERY_REMAINING_PCT = 16000, 100  # SYS_STATUS: a full 4S battery
# HIGHRES_IMU's constant fields: magnetic field (gauss), pressure (hPa), temperature (C),
# and what it flags as updated (accelerometer, gyro, absolute pressure).
IMU_MAG_GAUSS = (0.2, 0.0, 0.4)
IMU_PRESSURE_HPA = 1013.25
IMU_TEMPERATURE_C = 20.0
IMU_FIELDS = proto.HIGHRES_IMU_UPDATED_ACCEL_GYRO | proto.HIGHRES_IMU_UPDATED_ABS_PRESSURE
IMU_GRAVITY_M_S2 = 9.8  # the specific force an accelerometer at rest reads
_SAT_ID_LO = SET_ATTITUDE_TARGET_ID & 0xFF  # the fast path's first look: the id's low byte
TRUTH_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "qw", "qx", "qy",
                 "qz", "p_rad_s", "q_rad_s", "r_rad_s", "mass_kg", "j1_kg_m2", "j2_kg_m2",
                 "j3_kg_m2", "bx_m_s2", "by_m_s2", "bz_m_s2", "thrust_n", "tau_x_nm", "tau_y_nm",
                 "tau_z_nm", "armed", "custom_mode", "on_ground")


@dataclass(frozen=True)
class Noise:
    """Seeded Gaussian sensor noise (standard deviations) on published state."""

    seed: int = 0
    pos_m: float = 0.0
    vel_m_s: float = 0.0
    att_rad: float = 0.0
    rate_rad_s: float = 0.0
    # a constant offset of the published velocity from the rate of the published position:
    # an estimator that holds its position to GNSS but not its velocity (ArduCopter's EKF3 on
    # its SITL: about 2.3 cm/s, docs/real-sitl.md)
    vel_bias_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @functools.cached_property
    def active(self) -> bool:
        """Whether any noise is configured (read for every published state: computed once)."""
        return any(x != 0.0 for x in (self.pos_m, self.vel_m_s, self.att_rad, self.rate_rad_s,
                                      *self.vel_bias_ned_m_s))


@dataclass
class ServerOptions:
    """How the server runs."""

    url: str = "udpout:127.0.0.1:14540"
    bind: str | None = "127.0.0.1:14580"
    gcs_url: str | None = None
    lockstep: bool = False
    lockstep_timeout_s: float = 0.5
    speed: float = 1.0
    duration_s: float | None = None
    truth_log: str | None = None
    truth_rate_hz: float = 100.0
    physics_rate_hz: float = 1000.0
    noise: Noise = field(default_factory=Noise)
    signing_key: bytes | None = None
    # where the last signing timestamp is kept across runs: None = the key's default
    # (offboard.link.connection.signing_state_path(key, "sitl")), "" = not kept
    signing_state: str | None = None
    quiet: bool = False
    busy_poll_s: float | None = None  # lockstep: spin this long before blocking; None: auto


class SitlServer:
    """An emulated autopilot on MAVLink around :class:`sitl.dynamics.Plant`."""

    def __init__(self, plant: Plant, ap_cfg: AutopilotConfig, opts: ServerOptions) -> None:
        self.plant = plant
        self.ap = make_autopilot(plant, ap_cfg)
        self.opts = opts
        self.dt_us = max(1, int(round(1e6 / opts.physics_rate_hz)))
        self.t_us = 0
        self.rng = random.Random(opts.noise.seed)
        self.counters: dict[str, int] = {
            "rx_msgs": 0, "rx_bad_crc": 0, "rx_bad_frame": 0, "rx_unknown_msg": 0,
            "rx_nonfinite": 0, "rx_ignored": 0, "rx_unsigned_rejected": 0, "tx_msgs": 0,
            "lockstep_timeouts": 0, "overruns": 0, "commands": 0, "rx_handler_errors": 0,
        }
        self._handler_errors: set[str] = set()
        dialect = ap_cfg.dialect
        self.intervals_us: dict[str, int | None] = {
            k: None if v is None else int(round(1e6 / v))
            for k, v in streams.default_rates(dialect).items()
        }
        self.next_due_us: dict[str, int] = dict.fromkeys(self.intervals_us, 0)
        # the state published in lockstep: its first stream is the clock (sitl.streams)
        self.state_streams = streams.STATE_STREAMS[dialect]
        self._once = list(streams.SENT_ONCE[dialect])  # sent with the first telemetry
        self._gcs_links: dict[int, float] = {}  # PX4 text gating: link -> last GCS heartbeat
        self._texts: list[tuple[float, int, str]] = []  # (sim time, severity, text) to send
        self._text_id = 0
        self._state_dirty = False  # lockstep: a state stream was (re)enabled, publish again
        self._other_due_us = 0  # earliest due time of the streams other than the state
        self.conns: list[Any] = []
        self.signing_state: SigningState | None = None
        if opts.signing_key and opts.signing_state != "":
            self.signing_state = SigningState(opts.signing_state
                                              or signing_state_path(opts.signing_key, "sitl"))
        self.main = self._open(opts.url, opts.bind)
        if opts.gcs_url:
            self._open(opts.gcs_url, None)
        self.mav = self.main.mav
        self._fds = [c.fd for c in self.conns if getattr(c, "fd", None) is not None]
        # Hand-rolled codecs for the two hot messages (byte for byte what pymavlink does);
        # signing needs pymavlink's own path.
        self._fast = FAST_CODECS and not opts.signing_key
        self.truth: CsvLogWriter | None = None
        if opts.truth_log:
            Path(opts.truth_log).parent.mkdir(parents=True, exist_ok=True)
            self.truth = CsvLogWriter(opts.truth_log, TRUTH_COLUMNS)
        self._truth_every = max(1, int(round(opts.physics_rate_hz / opts.truth_rate_hz)))
        self._truth_k = 0
        self._truth_rows: list[tuple[Any, ...]] = []
        self._last_flush_wall = time.monotonic()
        self._token_us: int | None = None  # newest answered state time
        self._published_us: int | None = None
        self._engaged = False
        self._told_lockstep = False  # the STATUSTEXT for a companion not in lockstep, once
        self._degraded = False
        self._stop = False
        self.companion: tuple[int, int] | None = None

    # ------------------------------------------------------------------ transport
    def _open(self, url: str, bind: str | None) -> Any:
        # A udpout left unbound would be bound to every interface at the first send, and
        # every datagram read is obeyed: open_connection binds it to loopback.
        # A udpin has no peer until a companion's valid frame names one (pin_peer in poll):
        # a datagram's sender never becomes a destination by itself.
        conn = open_connection(url, SYSID, COMPID, bind)
        if self.opts.signing_key:
            # every stream's first frame must be newer than this start, itself above the
            # timestamp kept from the last run: a capture replayed after a restart is refused
            setup_signing(conn, self.opts.signing_key, self.counters,
                          allow_unsigned=UNSIGNED_OK, state=self.signing_state,
                          replay_floor=True)
        self.conns.append(conn)
        return conn

    def signing_stamp(self) -> int:
        """The highest signing timestamp sent or accepted on any link (what is kept)."""
        return max(int(c.mav.signing.timestamp) for c in self.conns)

    def bad_signatures(self) -> int:
        """Frames whose signature failed the check (pymavlink's count, every link)."""
        return sum(int(c.mav.signing.badsig_count) for c in self.conns)

    def comm_errors(self) -> int:
        """Every frame dropped on input: SYS_STATUS.errors_comm."""
        c = self.counters
        return (c["rx_bad_crc"] + c["rx_bad_frame"] + c["rx_unknown_msg"] + c["rx_nonfinite"]
                + c["rx_unsigned_rejected"])

    def send(self, msg: Any) -> None:
        """Pack once, write to every connection."""
        if self.opts.signing_key:
            advance_signing_clock(self.mav)
        self.send_frame(msg.pack(self.mav))

    def send_frame(self, buf: bytes) -> None:
        """Write one packed frame (sequence number ``mav.seq``) to every connection."""
        self.mav.seq = (self.mav.seq + 1) % 256
        for c in self.conns:
            try:  # noqa: SIM105 - contextlib.suppress costs ~1 us a message
                c.write(buf)
            except OSError:
                pass
        self.counters["tx_msgs"] += 1

    def poll(self, timeout_s: float, answer_to: int | None = None) -> None:
        """Wait up to ``timeout_s`` for input, then read and dispatch everything available;
        with ``answer_to`` (a published state time, us) stop as soon as it is answered."""
        if timeout_s > 0:
            wait_readable(self._fds, timeout_s)
        fast = self._fast
        counters = self.counters
        if self.signing_state is not None and self.signing_state.due():
            self.signing_state.save(self.signing_stamp())
        for c in self.conns:
            udp = isinstance(c, mavutil.mavudp)
            mav = c.mav
            unpinned = udp and c.udp_server and not c.clients  # a udpin without its peer
            for data, addr in recv_datagrams(c, udp, MAX_READS_PER_POLL):
                if fast and udp and len(data) > FRAME_OVERHEAD and data[7] == _SAT_ID_LO:
                    sp = decode_attitude_target(data)
                    if sp is not None:
                        if unpinned and (data[5], data[6]) != (SYSID, COMPID):
                            pin_peer(c, addr)
                            unpinned = False
                        counters["rx_msgs"] += 1
                        self._attitude_target(*sp)
                        if answer_to is not None and self._answered(answer_to):
                            return
                        continue
                # a parser exception and the partial frame it left count apart (1 or 2)
                msgs, dropped = parse_datagram(mav, data, udp, count_leftover_after_error=True)
                if dropped:
                    counters["rx_bad_frame"] += dropped
                if unpinned:  # the first companion (not this autopilot) with a valid frame
                    for m in msgs:
                        if m.get_type() != "BAD_DATA" and (
                                m.get_srcSystem(), m.get_srcComponent()) != (SYSID, COMPID):
                            pin_peer(c, addr)
                            unpinned = False
                            break
                for m in msgs:
                    self._dispatch(m, c)
                if answer_to is not None and self._answered(answer_to):
                    return

    def _answered(self, pub_us: int) -> bool:
        return self._token_us is not None and self._token_us >= pub_us

    # ------------------------------------------------------------------ dispatch
    def _dispatch(self, m: Any, conn: Any) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            if "CRC" in reason or "crc" in reason:
                self.counters["rx_bad_crc"] += 1
            elif "signature" in reason:
                pass  # counted in rx_unsigned_rejected by _allow_unsigned
            elif "unknown" in reason.lower():
                self.counters["rx_unknown_msg"] += 1
            else:
                self.counters["rx_bad_frame"] += 1
            return
        self.counters["rx_msgs"] += 1
        h = self._handlers.get(t)
        if h is None:
            if t.startswith("UNKNOWN"):
                self.counters["rx_unknown_msg"] += 1
            else:
                self.counters["rx_ignored"] += 1
            return
        self._rx_conn = conn
        try:
            h(self, m)
        except (ValueError, TypeError, OverflowError, IndexError):
            self.counters["rx_bad_frame"] += 1
        except Exception as exc:  # a bug in a handler must not take the SITL down
            self.counters["rx_handler_errors"] += 1
            key = f"{t}: {type(exc).__name__}"
            if key not in self._handler_errors:
                self._handler_errors.add(key)
                print(f"offboard sitl: error handling {t}: {exc!r}", file=sys.stderr, flush=True)

    def _for_us(self, m: Any) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, SYSID) and tc in (0, COMPID)

    def _now_s(self) -> float:
        return self.t_us * 1e-6

    def _on_heartbeat(self, m: Any) -> None:
        if m.get_srcSystem() != SYSID or m.get_srcComponent() != COMPID:
            self.companion = (m.get_srcSystem(), m.get_srcComponent())
            self.ap.on_heartbeat(self._now_s(), m.get_srcSystem(), m.type)
            if m.type == streams.MAV_TYPE_GCS:  # PX4: this link now gets STATUSTEXT
                self._gcs_links[id(self._rx_conn)] = self._now_s()

    def _on_command(self, m: Any) -> None:
        if not self._for_us(m):
            self.counters["rx_ignored"] += 1
            return
        self.counters["commands"] += 1
        if m.get_type() == "COMMAND_INT":
            p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        else:
            p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        try:
            result = self.command(m.command, p)
        except (ValueError, OverflowError):  # int() of a NaN or infinite parameter
            result = MAV_RESULT_DENIED
        self.send(self.mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(),
                                              m.get_srcComponent()))

    def command(self, cmd: int, p: tuple[float, ...]) -> int:
        """Execute one MAV_CMD; returns its MAV_RESULT."""
        t = self._now_s()
        ap = self.ap
        # An unused parameter may be NaN (MAVSDK sends NaN for every one it does not set).
        if cmd == proto.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]):
                return MAV_RESULT_DENIED
            return ap.arm(t, p[0] > 0.5, p[1] == proto.ARM_FORCE_MAGIC)
        if cmd == proto.MAV_CMD_DO_SET_MODE:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])) or not (
                    int(p[0]) & proto.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return MAV_RESULT_DENIED
            sub = int(p[2]) if math.isfinite(p[2]) else 0
            return ap.set_mode(t, (int(p[1]), sub), "commanded")
        if cmd == proto.MAV_CMD_NAV_LAND:
            return ap.land(t)
        if cmd == proto.MAV_CMD_NAV_LOITER_UNLIM:
            return ap.set_mode(t, proto.hold_mode_of(ap.cfg.dialect)[1], "commanded")
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:  # param7: altitude AMSL, NaN: the default
            r = ap.takeoff(t, p[6])
            return MAV_RESULT_UNSUPPORTED if r is None else r
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            r = ap.return_to_launch(t)
            return MAV_RESULT_UNSUPPORTED if r is None else r
        if cmd == proto.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_interval(int(p[0]), p[1])
        if cmd == proto.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            name = MSG_NAMES.get(mid)
            if name is not None and name not in self.intervals_us:
                # ArduCopter's handle_command_get_message_interval: no ap_message
                self.send(self.mav.message_interval_encode(mid, 0))  # "not available"
                return proto.MAV_RESULT_FAILED
            if name is None:
                return MAV_RESULT_DENIED
            iv = self.intervals_us[name]
            self.send(self.mav.message_interval_encode(mid, -1 if iv is None else iv))
            return MAV_RESULT_ACCEPTED
        if cmd == proto.MAV_CMD_REQUEST_MESSAGE:
            return self.request_message(int(p[0]))
        if cmd == proto.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self.request_message(proto.MSG_AUTOPILOT_VERSION)
        return MAV_RESULT_UNSUPPORTED

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default, else any interval
        no shorter than the physics step (rounded to whole steps)."""
        name = MSG_NAMES.get(msg_id)
        if self.ap.cfg.dialect == "ardupilot":
            return self._set_interval_ardupilot(msg_id, name, interval_us)
        if name is None or not math.isfinite(interval_us):
            return MAV_RESULT_DENIED
        if interval_us < 0:
            self.intervals_us[name] = None
            self._other_due_us = 0
            return MAV_RESULT_ACCEPTED
        if interval_us == 0:
            iv = int(round(1e6 / DEFAULT_RATES_HZ[name]))
        else:
            if interval_us < self.dt_us:
                return MAV_RESULT_DENIED
            iv = int(round(interval_us / self.dt_us)) * self.dt_us
        self.intervals_us[name] = iv
        self.next_due_us[name] = self.t_us
        self._other_due_us = 0
        self._state_dirty = self._state_dirty or name in self.state_streams
        return MAV_RESULT_ACCEPTED

    def _set_interval_ardupilot(self, msg_id: int, name: str | None, interval_us: float) -> int:
        """GCS_MAVLINK::set_message_interval: no ap_message (ODOMETRY) DENIED with a text
        (SITL builds); whole milliseconds; -1 off, 0 the default (off: nothing streams by
        default); faster than 3 ms DENIED with a text (4.7+, cap_message_interval at a
        400 Hz loop) or capped to 3 ms (4.5). Streams of one interval are sent in the same
        physics steps (due times on whole multiples of it)."""
        if name is None or name not in self.intervals_us:
            self.ap.say(proto.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")
            return MAV_RESULT_DENIED
        if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
            return MAV_RESULT_DENIED
        if interval_us <= 0:
            self.intervals_us[name] = None if name != "HEARTBEAT" else 1_000_000
            self._other_due_us = 0
            return MAV_RESULT_ACCEPTED
        ms = max(1, min(60000, int(interval_us) // 1000))
        if ms < streams.ARDUPILOT_MIN_INTERVAL_MS:
            if self.ap.version_at_least(4, 7, 0):
                self.ap.say(proto.MAV_SEVERITY_INFO, f"Requested rate for message ID "
                             f"{msg_id} too fast. Increase SCHED_LOOP_RATE")
                return MAV_RESULT_DENIED
            ms = streams.ARDUPILOT_MIN_INTERVAL_MS
        iv = max(self.dt_us, int(round(ms * 1000 / self.dt_us)) * self.dt_us)
        self.intervals_us[name] = iv
        self.next_due_us[name] = (self.t_us // iv + 1) * iv  # the next whole multiple
        self._other_due_us = 0
        self._state_dirty = self._state_dirty or name in self.state_streams
        return MAV_RESULT_ACCEPTED

    def request_message(self, msg_id: int) -> int:
        """MAV_CMD_REQUEST_MESSAGE: send the message once."""
        if msg_id == proto.MSG_AUTOPILOT_VERSION:
            self.send_autopilot_version()
            return MAV_RESULT_ACCEPTED
        name = MSG_NAMES.get(msg_id)
        if name is not None and name not in self.intervals_us:
            return proto.MAV_RESULT_FAILED  # ArduCopter: no ap_message (ODOMETRY)
        if name is None:
            return MAV_RESULT_DENIED
        self._send_stream(name)
        return MAV_RESULT_ACCEPTED

    def _token(self, stamp_us: int, ms: bool = False) -> bool:
        """Lockstep: whether ``stamp_us`` answers the state last published (its time exactly;
        with ``ms``, in whole milliseconds, as SET_ATTITUDE_TARGET carries it), and if so
        note it answered. Any other stamp, older or newer, advances nothing: a stamp from
        the future (a round-trip probe's clock) would let the SITL run ahead unheard."""
        pub = self._published_us
        if pub is None or stamp_us != (pub // 1000 * 1000 if ms else pub):
            return False
        self._token_us = pub
        return True

    def _not_an_answer(self, ts1_ns: int) -> None:
        """A TIMESYNC request that answers no state: a companion that is not in lockstep
        (its round-trip probe, ts1 its own clock). Counted; said once in a STATUSTEXT."""
        self.counters["lockstep_non_answers"] = self.counters.get("lockstep_non_answers", 0) + 1
        pub = self._published_us or 0
        if self._told_lockstep or (ts1_ns % 1000 == 0 and ts1_ns <= pub * 1000):
            return  # a late answer to an earlier state is no probe
        self._told_lockstep = True
        text = LOCKSTEP_HINT
        self.send(self.mav.statustext_encode(proto.MAV_SEVERITY_ERROR, text.encode()))
        if not self.opts.quiet:
            print(f"offboard sitl: {text} (TIMESYNC probes, not answers)", file=sys.stderr,
                  flush=True)

    def _on_attitude_target(self, m: Any) -> None:
        self._attitude_target(m.time_boot_ms, tuple(m.q),
                              (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate), m.thrust,
                              m.target_system, m.target_component, m.type_mask)

    def _attitude_target(self, time_boot_ms: int, q: tuple[float, ...],
                         rates: tuple[float, float, float], thrust: float, target_system: int,
                         target_component: int, type_mask: int) -> None:
        if target_system not in (0, SYSID) or target_component not in (0, COMPID):
            self.counters["rx_ignored"] += 1
            return
        isfinite = math.isfinite
        if not (isfinite(thrust) and isfinite(rates[0]) and isfinite(rates[1])
                and isfinite(rates[2]) and all(isfinite(x) for x in q)):
            self.counters["rx_nonfinite"] += 1
            return
        self.ap.handle_attitude_target(self._now_s(), type_mask, q, rates, thrust)
        self._token(time_boot_ms * 1000, ms=True)

    def _on_actuator_target(self, m: Any) -> None:
        if not self._for_us(m):
            self.counters["rx_ignored"] += 1
            return
        if not all(math.isfinite(x) for x in m.controls):
            self.counters["rx_nonfinite"] += 1
            return
        self.ap.handle_actuator_target(self._now_s(), m.group_mlx, tuple(m.controls))
        self._token(m.time_usec)

    def _on_timesync(self, m: Any) -> None:
        if m.tc1 == 0:
            now_ns = self.t_us * 1000
            self.send(self.mav.timesync_encode(now_ns, m.ts1))
            if not (m.ts1 % 1000 == 0 and self._token(m.ts1 // 1000)) and self.opts.lockstep:
                self._not_an_answer(m.ts1)

    def _on_param_request_list(self, m: Any) -> None:
        if self._for_us(m):
            for i, (name, value, is_int) in enumerate(self.ap.param_list()):
                self._send_param(name, value, is_int, i)

    def _on_param_request_read(self, m: Any) -> None:
        if not self._for_us(m):
            return
        plist = self.ap.param_list()
        pid = _param_id(m.param_id)
        for i, (name, value, is_int) in enumerate(plist):
            if (m.param_index >= 0 and i == m.param_index) or (m.param_index < 0 and name == pid):
                self._send_param(name, value, is_int, i)
                return
        # a name it does not have: PARAM_ERROR MAV_PARAM_ERROR_DOES_NOT_EXIST at once, as both
        # autopilots do (PX4 MavlinkParametersManager, ArduPilot GCS_MAVLINK::send_param_error)
        src = m.get_srcSystem(), m.get_srcComponent()
        self.send(self.mav.param_error_encode(src[0], src[1], pid.encode()[:16],
                                              m.param_index, 1))

    def _on_param_set(self, m: Any) -> None:
        if not self._for_us(m):
            return
        name = _param_id(m.param_id)
        value = float(m.param_value)
        if self._bytewise and any(n == name and i for n, _, i in self.ap.param_list()):
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        self.ap.param_set(name, value)
        for i, (n, value, is_int) in enumerate(self.ap.param_list()):
            if n == name:
                self._send_param(n, value, is_int, i)  # echo: new value, or old if refused
                return

    @property
    def _bytewise(self) -> bool:
        """PX4 carries INT32 parameters bytewise in PARAM_VALUE's float (its
        MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE; verified: COM_OBL_RC_ACT 5 reads
        7.0e-45); ArduPilot casts them (PARAM_ENCODE_C_CAST)."""
        return self.ap.cfg.dialect == "px4"

    def _send_param(self, name: str, value: float, is_int: bool, index: int) -> None:
        ptype = proto.MAV_PARAM_TYPE_INT32 if is_int else proto.MAV_PARAM_TYPE_REAL32
        count = len(self.ap.params)
        v = float(value)
        if is_int and self._bytewise:
            v = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        self.send(self.mav.param_value_encode(name.encode(), v, ptype, count, index))

    _handlers: ClassVar[dict[str, Any]] = {
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_ATTITUDE_TARGET": _on_attitude_target,
        "SET_ACTUATOR_CONTROL_TARGET": _on_actuator_target,
        "TIMESYNC": _on_timesync,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
    }

    # ------------------------------------------------------------------ telemetry
    def _state(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...],
                              tuple[float, ...]]:
        s = self.plant.s
        pos, vel, rot, om = s[POS], s[VEL], s[ROT], s[OMEGA]
        nz = self.opts.noise
        if nz.active:
            g = self.rng.gauss
            pos = tuple(x + g(0.0, nz.pos_m) for x in pos)
            vel = tuple(x + b + g(0.0, nz.vel_m_s) for x, b in zip(vel, nz.vel_bias_ned_m_s))
            om = tuple(x + g(0.0, nz.rate_rad_s) for x in om)
            if nz.att_rad > 0:
                from offboard.geometry import euler_to_rot

                dr = euler_to_rot(g(0.0, nz.att_rad), g(0.0, nz.att_rad), g(0.0, nz.att_rad))
                rot = _matmul(rot, dr)
        return pos, vel, rot, om

    def _send_stream(self, name: str) -> None:
        t_ms = self.t_us // 1000
        ap = self.ap
        if name == "HEARTBEAT":
            self.send_heartbeat()
            return
        if name == "SYS_STATUS":
            sensors = SENSORS
            self.send(self.mav.sys_status_encode(
                sensors, sensors, sensors | PREARM_CHECK, 0, BATTERY_MV, -1,
                BATTERY_REMAINING_PCT, 0,
                min(self.comm_errors(), 65535),
                min(self.counters["rx_unsigned_rejected"], 65535),
                min(self.bad_signatures(), 65535), 0, 0))
            return
        if name == "EXTENDED_SYS_STATE":
            self.send(self.mav.extended_sys_state_encode(0, ap.landed_state()))
            return
        if name == "SYSTEM_TIME":
            self.send(self.mav.system_time_encode(EPOCH_US + self.t_us, t_ms))
            return
        if name == "ATTITUDE_TARGET":
            q, rates, thrust_n = ap.attitude_target()
            u, _ = ap.cfg.thrust_curve.to_normalized(thrust_n)
            self.send(self.mav.attitude_target_encode(t_ms, 0, list(q), *rates, u))
            return
        pos, vel, rot, om = self._state()
        if name in ("HOME_POSITION", "GLOBAL_POSITION_INT", "GPS_RAW_INT"):
            self._send_geodetic(name, t_ms, pos, vel, rot)
            return
        if name == self.state_streams[0]:
            self._published_us = self.t_us  # the lockstep state: this stamp answers it
        if name == "ODOMETRY":
            q = rot_to_quat(rot)  # type: ignore[arg-type]
            # velocity in the child frame (body FRD), as MAVLink specifies and PX4 sends
            vb = (rot[0] * vel[0] + rot[3] * vel[1] + rot[6] * vel[2],
                  rot[1] * vel[0] + rot[4] * vel[1] + rot[7] * vel[2],
                  rot[2] * vel[0] + rot[5] * vel[1] + rot[8] * vel[2])
            if self._fast:
                self.send_frame(encode_odometry(self.mav.seq, SYSID, COMPID, self.t_us, pos, q,
                                                vb, om))
            else:
                nan21 = [math.nan] * 21
                self.send(self.mav.odometry_encode(
                    self.t_us, ODOMETRY_FRAME, ODOMETRY_CHILD_FRAME,
                    pos[0], pos[1], pos[2], list(q), vb[0], vb[1], vb[2], om[0], om[1], om[2],
                    nan21, nan21, 0, ODOMETRY_ESTIMATOR, ODOMETRY_QUALITY))
        elif name == "LOCAL_POSITION_NED":
            self.send(self.mav.local_position_ned_encode(t_ms, *pos, *vel))
        elif name == "ATTITUDE":
            r, p, y = rot_to_euler(rot)  # type: ignore[arg-type]
            self.send(self.mav.attitude_encode(t_ms, r, p, y, *om))
        elif name == "ATTITUDE_QUATERNION":
            q = rot_to_quat(rot)  # type: ignore[arg-type]
            self.send(self.mav.attitude_quaternion_encode(t_ms, *q, *om, [0.0, 0.0, 0.0, 0.0]))
        elif name == "HIGHRES_IMU":
            thrust, _ = ap.actuator_output()
            b = self.plant.disturbance()
            m = self.plant.mass_kg
            on_g = self.plant.on_ground
            # specific force in body: R^T (v' - g u3) = -T/m u3 + R^T b (on the ground: -g u3)
            if on_g:
                g = IMU_GRAVITY_M_S2
                f = (-rot[6] * g, -rot[7] * g, -rot[8] * g)
            else:
                f = (rot[0] * b[0] + rot[3] * b[1] + rot[6] * b[2],
                     rot[1] * b[0] + rot[4] * b[1] + rot[7] * b[2],
                     rot[2] * b[0] + rot[5] * b[1] + rot[8] * b[2] - thrust / m)
            self.send(self.mav.highres_imu_encode(self.t_us, *f, *om, *IMU_MAG_GAUSS,
                                                  IMU_PRESSURE_HPA, 0.0, -pos[2],
                                                  IMU_TEMPERATURE_C, IMU_FIELDS))

    def _send_geodetic(self, name: str, t_ms: int, pos: tuple[float, ...],
                       vel: tuple[float, ...], rot: tuple[float, ...]) -> None:
        """HOME_POSITION (home where last armed), GLOBAL_POSITION_INT and GPS_RAW_INT (a 3D
        fix) from NED around the home location (sitl.streams), as MAVSDK's health wants."""
        home = streams.home_lla(self.ap.cfg)
        if name == "HOME_POSITION":
            hn = self.ap.home_ned
            lat, lon, alt = streams.ned_to_lla(home, hn)
            self.send(self.mav.home_position_encode(
                int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                hn[0], hn[1], hn[2], [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.t_us))
            return
        lat, lon, alt = streams.ned_to_lla(home, pos)
        if name == "GLOBAL_POSITION_INT":
            up = self.ap.home_ned[2] - pos[2]
            hdg = int(round(math.degrees(math.atan2(rot[3], rot[0])) * 100)) % 36000
            self.send(self.mav.global_position_int_encode(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round(up * 1000)), *(max(-32767, min(32767, int(round(v * 100))))
                                         for v in vel), hdg))
            return
        speed = math.hypot(vel[0], vel[1])
        cog = int(round(math.degrees(math.atan2(vel[1], vel[0])) * 100)) % 36000 \
            if speed > 0.1 else 65535
        self.send(self.mav.gps_raw_int_encode(
            self.t_us, streams.GPS_FIX_3D, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(alt * 1000)), streams.GPS_EPH_CM, streams.GPS_EPH_CM,
            int(round(speed * 100)), cog, streams.GPS_SATELLITES))

    def send_heartbeat(self) -> None:
        """HEARTBEAT: QUADROTOR, the dialect's autopilot id and custom mode."""
        ap = self.ap
        self.send(self.mav.heartbeat_encode(proto.MAV_TYPE_QUADROTOR, ap.autopilot_id,
                                            ap.base_mode(), ap.custom_mode(), ap.system_status()))

    def send_autopilot_version(self) -> None:
        """AUTOPILOT_VERSION with MAVLink 2, SET_ATTITUDE_TARGET and SET_ACTUATOR_TARGET."""
        caps = (proto.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | proto.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | proto.MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET
                | proto.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | proto.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | (mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self._bytewise
                   else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST))
        self.send(self.mav.autopilot_version_encode(
            caps, self.ap.version_int(), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, AUTOPILOT_UID))

    def _telemetry_due(self, include_state: bool = True) -> None:
        """Send every stream that is due (the lockstep state only with ``include_state``),
        and the autopilot's texts."""
        t = self.t_us
        clock = self.state_streams[0]
        if t < self._other_due_us and not self.ap.messages and not self._texts:
            if not include_state:  # the common case: nothing due
                return
            if self.intervals_us[clock] is None or self.next_due_us[clock] > t:
                return
        if self._once:  # ArduCopter: HOME_POSITION once, unasked
            for name in self._once:
                self._send_stream(name)
            self._once = []
        nxt = 1 << 62
        for name, iv in self.intervals_us.items():
            if iv is None:
                continue
            st = name in self.state_streams
            if st and not include_state:
                continue
            if self.next_due_us[name] <= t:
                self._send_stream(name)
                nd = self.next_due_us[name] + iv
                self.next_due_us[name] = nd if nd > t else t + iv
            if not st and self.next_due_us[name] < nxt:
                nxt = self.next_due_us[name]
        self._other_due_us = nxt
        if self.ap.messages or self._texts:
            self._send_texts()

    def _publish_state(self) -> None:
        """Lockstep: the state now, companions first and the clock stream last
        (sitl.streams.STATE_STREAMS), whatever their own due times."""
        for name in reversed(self.state_streams):
            if self.intervals_us[name] is not None:
                self._send_stream(name)
        self._state_dirty = False

    def _send_texts(self) -> None:
        """STATUSTEXT in 50-character chunks (id, chunk_seq). With
        ``statustext_gcs_only`` (PX4's MavlinkStreamStatustext: only to a link that sent a
        GCS HEARTBEAT within 2.5 s) texts wait for such a link, at most 5 s."""
        now = self._now_s()
        while self.ap.messages:
            sev, text = self.ap.messages.pop(0)
            self._texts.append((now, sev, text))
        conns: list[Any] | None = None
        if self.ap.cfg.statustext_gcs_only:
            conns = [c for c in self.conns if now - self._gcs_links.get(id(c), -1e9)
                     <= streams.GCS_HEARTBEAT_TIMEOUT_S]
            self._texts = [x for x in self._texts if now - x[0] < streams.TEXT_STALE_S]
            if not conns:
                return
        for _, sev, text in self._texts:
            self._text_id = self._text_id % 65535 + 1
            for i, chunk in enumerate(streams.text_chunks(text)):
                self._send_to(self.mav.statustext_encode(sev, chunk, self._text_id, i), conns)
        self._texts = []

    def _send_to(self, msg: Any, conns: list[Any] | None) -> None:
        """``send`` to some links only (None: every link)."""
        if conns is None:
            self.send(msg)
            return
        if self.opts.signing_key:
            advance_signing_clock(self.mav)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        for c in conns:
            with contextlib.suppress(OSError):
                c.write(buf)
        self.counters["tx_msgs"] += 1

    # ------------------------------------------------------------------ stepping
    def physics_step(self) -> None:
        """One physics step of the autopilot and plant, and the truth log's row (formatted
        later by :meth:`_drain_truth`, off the lockstep's critical path)."""
        self.ap.step(self.t_us * 1e-6, self.dt_us * 1e-6)
        self.t_us += self.dt_us
        if self.truth is not None:
            self._truth_k += 1
            if self._truth_k >= self._truth_every:
                self._truth_k = 0
                self._truth_rows.append(self._truth_row())

    def _truth_row(self) -> tuple[Any, ...]:
        s = self.plant.s
        q = rot_to_quat(s[ROT])  # type: ignore[arg-type]
        thrust, tau = self.ap.actuator_output()
        b = self.plant.disturbance()
        return (self.t_us * 1e-6, *s[POS], *s[VEL], *q, *s[OMEGA], self.plant.mass_kg,
                *self.plant.j_kg_m2, *b, thrust, *tau, int(self.ap.armed),
                self.ap.custom_mode(), int(self.plant.on_ground))

    def _drain_truth(self) -> None:
        """Write the pending truth rows; flush them to the OS every TRUTH_FLUSH_S of wall
        time."""
        if self.truth is None:
            return
        rows = self._truth_rows
        if rows:
            for row in rows:
                self.truth.write(row)
            rows.clear()
        now = time.monotonic()
        if now - self._last_flush_wall >= TRUTH_FLUSH_S:
            self.truth.flush()
            self._last_flush_wall = now

    def _done(self) -> bool:
        d = self.opts.duration_s
        return self._stop or (d is not None and self.t_us >= int(d * 1e6))

    def stop(self, *_: Any) -> None:
        """Ask the loop to finish (signal handler)."""
        self._stop = True

    def run(self) -> None:
        """Serve until the duration passes or a signal stops it."""
        try:
            if self.opts.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime(self.opts.speed)
        finally:
            self.close()

    def _run_realtime(self, speed: float, until_token: bool = False) -> None:
        wall0 = time.monotonic()
        t0 = self.t_us
        while not self._done():
            target = t0 + int((time.monotonic() - wall0) * speed * 1e6)
            n = 0
            while self.t_us + self.dt_us <= target and n < MAX_CATCHUP_STEPS:
                self.physics_step()
                self._telemetry_due()
                n += 1
            if n == MAX_CATCHUP_STEPS:
                self.counters["overruns"] += 1
            self._drain_truth()
            if until_token and self._published_us is not None \
                    and self._answered(self._published_us):
                return
            wait = (self.t_us + self.dt_us - target) / (speed * 1e6)
            self.poll(max(0.0, min(wait, REALTIME_POLL_MAX_S)))

    def _period_us(self) -> int:
        """The lockstep period: the interval of the state's clock stream (sitl.streams)."""
        iv = self.intervals_us.get(self.state_streams[0])
        return iv if iv else int(round(1e6 / DEFAULT_RATES_HZ["ODOMETRY"]))

    def _run_lockstep(self) -> None:
        timeout = self.opts.lockstep_timeout_s
        spin_s = default_busy_poll_s() if self.opts.busy_poll_s is None \
            else max(0.0, self.opts.busy_poll_s)
        self._telemetry_due()  # publish the state at t = 0
        last_pub_wall = time.monotonic()
        while not self._done():
            pub = self._published_us
            if pub is not None and self._answered(pub):
                self._engaged = True
                end = self.t_us + self._period_us()
                while self.t_us < end:
                    self.physics_step()
                    if self.t_us < end:
                        self._telemetry_due(include_state=False)
                self._publish_state()  # the state of the new period, then what else is due
                self._telemetry_due(include_state=False)
                last_pub_wall = time.monotonic()
                self._drain_truth()  # while the companion computes its answer
                continue
            wait_start = time.monotonic()
            if spin_s and self._engaged and self._spin_for_answer(pub, spin_s):
                continue
            self.poll(min(timeout, LOCKSTEP_POLL_MAX_S))
            if pub is not None and self._answered(pub):
                continue
            waited = time.monotonic() - wait_start
            if not self._engaged:
                # re-publish the frozen state, at once when a state stream was just enabled
                if self._state_dirty or time.monotonic() - last_pub_wall >= REPUBLISH_S:
                    self.send_heartbeat()
                    self._publish_state()
                    last_pub_wall = time.monotonic()
                continue
            if waited >= timeout or time.monotonic() - last_pub_wall >= timeout:
                self.counters["lockstep_timeouts"] += 1
                self._run_realtime(1.0, until_token=True)

    def _spin_for_answer(self, pub: int | None, spin_s: float) -> bool:
        """Poll without blocking for up to ``spin_s`` until the state ``pub`` is answered
        (see :func:`offboard.link.connection.default_busy_poll_s`)."""
        if pub is None:
            return False
        until = time.perf_counter() + spin_s
        while time.perf_counter() < until and not self._stop:
            self.poll(0.0, answer_to=pub)
            if self._answered(pub):
                return True
        return False

    def close(self) -> None:
        """Flush the truth log, keep the signing timestamp and close the sockets."""
        if self.truth is not None:
            self._drain_truth()
            self.truth.close()
        if self.signing_state is not None:
            self.signing_state.save(self.signing_stamp())
        for c in self.conns:
            with contextlib.suppress(OSError):
                c.close()


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def _matmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(sum(a[3 * i + k] * b[3 * k + j] for k in range(3)) for i in range(3)
                 for j in range(3))


def serve(server: SitlServer) -> None:
    """Run with SIGINT / SIGTERM ending the loop cleanly (the truth log is closed)."""
    signal.signal(signal.SIGTERM, server.stop)
    signal.signal(signal.SIGINT, server.stop)
    # A signal also wakes a poll() blocked in select (lockstep waits up to 0.5 s there).
    wake_r, wake_w = socket.socketpair()
    wake_r.setblocking(False)
    wake_w.setblocking(False)
    signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
    server._fds.append(wake_r.fileno())
    if not server.opts.quiet:
        mode = "lockstep" if server.opts.lockstep else f"real time x{server.opts.speed:g}"
        print(f"offboard sitl: {server.ap.cfg.dialect} on {server.opts.url}"
              f"{' from ' + server.opts.bind if server.opts.bind else ''}, {mode}",
              file=sys.stderr, flush=True)
    try:
        server.run()
    finally:
        signal.set_wakeup_fd(-1)
        wake_r.close()
        wake_w.close()
    if not server.opts.quiet:
        c = server.counters
        print(f"offboard sitl: stopped at t = {server.t_us / 1e6:.3f} s; rx {c['rx_msgs']} "
              f"(bad crc {c['rx_bad_crc']}, bad frame {c['rx_bad_frame']}, unknown "
              f"{c['rx_unknown_msg']}, nan {c['rx_nonfinite']}, unsigned rejected "
              f"{c['rx_unsigned_rejected']}, bad signature {server.bad_signatures()}), "
              f"tx {c['tx_msgs']}",
              file=sys.stderr, flush=True)
