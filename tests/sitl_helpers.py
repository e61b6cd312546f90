"""Two-process SITL tests: start ``offboard sitl`` as a child process, talk MAVLink to it.

* :func:`free_udp_ports` picks free loopback ports by binding to port 0.
* :class:`SitlProcess` starts ``python -m offboard_lab.cli sitl`` with
  ``--connect udpout:127.0.0.1:<client> --bind 127.0.0.1:<sitl> --duration D`` (so a
  stray SITL stops by itself) and stops it by its PID (terminate, then kill).
* :class:`MavClient` is the companion end: a pymavlink ``udpin`` connection that
  reads every datagram once, parses it once and files each message by type
  (:attr:`MavClient.by_type`), stamped with the wall time of arrival and the newest sim
  time seen so far (from ODOMETRY / HIGHRES_IMU ``time_usec`` and the ``time_boot_ms``
  of the other streams). Waits look in that record; nothing is thrown away.
  On every new ODOMETRY it answers with the setpoint of :attr:`MavClient.setpoint`
  (a callable) if one is set, else, in lockstep, with a TIMESYNC token, so a
  lockstep SITL keeps stepping while a test waits. Against ArduCopter (no ODOMETRY) the
  state is the LOCAL_POSITION_NED + ATTITUDE_QUATERNION pair of one ``time_boot_ms``,
  filed as a :class:`PairState` under ``"STATE"`` (:attr:`MavClient.state_type`) and
  answered the same way; :func:`sitl_pool` asks for the pair.
* :func:`sitl_pool` is the body of the ``sitl`` fixture of the test modules.

Every wait takes an explicit wall-clock timeout.
"""

from __future__ import annotations

import bisect
import contextlib
import math
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

ROOT = Path(__file__).resolve().parent.parent
DEMO_PLANT = ROOT / "configs" / "plants" / "demo.yaml"
SITL_SYS, SITL_COMP = 1, 1
CLIENT_SYS, CLIENT_COMP = 245, 191

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
FORCE_MAGIC = 21196
# SET_ATTITUDE_TARGET type_mask bits
ROLL_RATE_IGN, PITCH_RATE_IGN, YAW_RATE_IGN, THRUST_IGN, ATT_IGN = 1, 2, 4, 64, 128
RATES_IGN = ROLL_RATE_IGN | PITCH_RATE_IGN | YAW_RATE_IGN
# PX4 custom modes (main, sub)
POSCTL, OFFBOARD, LOITER, LAND = (3, 0), (6, 0), (4, 3), (4, 6)
LEVEL_Q = (1.0, 0.0, 0.0, 0.0)

_STAMP_US = {"ODOMETRY": "time_usec", "HIGHRES_IMU": "time_usec"}
_STAMP_MS = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE_TARGET",
             "SYSTEM_TIME")


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct free UDP ports on 127.0.0.1 (bound to port 0, then released)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 mode."""
    return (main << 16) | (sub << 24)


def px4_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def euler_from_q(q: Any) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a (w, x, y, z) quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def q_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of ZYX Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@dataclass
class Rx:
    """One received message: arrival order, wall time, sim time (us) known then."""

    seq: int
    wall: float
    sim_us: int | None
    msg: Any

    @property
    def sim_s(self) -> float:
        return math.nan if self.sim_us is None else self.sim_us * 1e-6


@dataclass
class PairState:
    """ArduCopter's state (LOCAL_POSITION_NED + ATTITUDE_QUATERNION of one time_boot_ms)
    with ODOMETRY's field names, so a setpoint function reads either. The velocity is NED
    (ODOMETRY's is body FRD)."""

    time_usec: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    q: tuple[float, float, float, float]
    rollspeed: float
    pitchspeed: float
    yawspeed: float

    def get_type(self) -> str:
        return "STATE"


# A setpoint source: ODOMETRY message -> (type_mask, q, (p, q, r), thrust) or None.
Setpoint = tuple[int, tuple[float, float, float, float], tuple[float, float, float], float]
SetpointFn = Callable[[Any], "Setpoint | None"]


class MavClient:
    """The companion end of the link (pymavlink ``udpin``), see the module docstring."""

    def __init__(self, port: int, *, lockstep: bool = False, sysid: int = CLIENT_SYS,
                 compid: int = CLIENT_COMP) -> None:
        self.port = port
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        self.mav = self.conn.mav
        self.mav.robust_parsing = True
        self.sock: socket.socket = self.conn.port
        # a loaded 2-core machine may leave this process off the CPU for 100 ms: room for
        # that much telemetry (SO_RCVBUFFORCE where allowed, else up to rmem_max)
        for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            if opt is not None:
                with contextlib.suppress(OSError):
                    self.sock.setsockopt(socket.SOL_SOCKET, opt, 4 << 20)
                    break
        self.lockstep = lockstep
        self.rx: list[Rx] = []
        self.by_type: dict[str, list[Rx]] = {}
        self.sim_us: int | None = None
        self.setpoint: SetpointFn | None = None
        self.on_odometry: Callable[[Any], None] | None = None  # runs before the answer
        self.answered_us = -1
        self.datagrams = 0
        self.bad = 0
        self._hb_wall = 0.0
        self.process: SitlProcess | None = None  # for diagnostics
        self.state_type = "ODOMETRY"  # "STATE" against ArduCopter (pair_states)
        self._pair: dict[str, Any] = {}

    def pair_states(self) -> None:
        """Take the state from LOCAL_POSITION_NED + ATTITUDE_QUATERNION (ArduCopter)."""
        self.state_type = "STATE"

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()

    # ------------------------------------------------------------------ receiving
    def pump(self, timeout: float = 0.0) -> int:
        """Wait up to ``timeout`` s for a datagram, then read and dispatch all waiting."""
        n = 0
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not r:
            self._tick()
            return 0
        while True:
            try:
                data = self.conn.recv()
            except OSError:
                break
            if not data:
                break
            self.datagrams += 1
            msgs = self.mav.parse_buffer(data) or []
            if self.mav.buf_len():  # a datagram is a whole number of frames
                self.mav.buf = bytearray()
                self.mav.buf_index = 0
                self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            for m in msgs:
                self._file(m)
                n += 1
        self._tick()
        return n

    def _tick(self) -> None:
        now = time.monotonic()
        if now - self._hb_wall >= 1.0 and self.conn.clients:
            self._hb_wall = now
            self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def _file(self, m: Any) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            self.bad += 1
        if t in _STAMP_US:
            self._stamp(int(getattr(m, _STAMP_US[t])))
        elif t in _STAMP_MS:
            self._stamp(int(m.time_boot_ms) * 1000)
        rx = Rx(len(self.rx), time.monotonic(), self.sim_us, m)
        self.rx.append(rx)
        self.by_type.setdefault(t, []).append(rx)
        if t == "ODOMETRY" and self.state_type == "ODOMETRY":
            self._answer(m)
        elif self.state_type == "STATE" and t in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
            self._pair[t] = m
            a, p = self._pair.get("ATTITUDE_QUATERNION"), self._pair.get("LOCAL_POSITION_NED")
            if a is not None and p is not None and a.time_boot_ms == p.time_boot_ms:
                self._pair = {}
                st = PairState(a.time_boot_ms * 1000, p.x, p.y, p.z, p.vx, p.vy, p.vz,
                               (a.q1, a.q2, a.q3, a.q4), a.rollspeed, a.pitchspeed,
                               a.yawspeed)
                srx = Rx(len(self.rx), time.monotonic(), self.sim_us, st)
                self.rx.append(srx)
                self.by_type.setdefault("STATE", []).append(srx)
                self._answer(st)

    def _stamp(self, us: int) -> None:
        if self.sim_us is None or us > self.sim_us:
            self.sim_us = us

    def _answer(self, odo: Any) -> None:
        t_us = int(odo.time_usec)
        if t_us <= self.answered_us and t_us != 0:
            return
        self.answered_us = t_us
        if self.on_odometry is not None:
            self.on_odometry(odo)
        sp = self.setpoint(odo) if self.setpoint is not None else None
        if sp is not None:
            mask, q, rates, thrust = sp
            self.send(self.mav.set_attitude_target_encode(
                t_us // 1000, SITL_SYS, SITL_COMP, mask, list(q), *rates, thrust))
        elif self.lockstep:
            self.send(self.mav.timesync_encode(0, t_us * 1000))

    # ------------------------------------------------------------------ waiting
    @property
    def mark(self) -> int:
        """A cursor: waits with ``since=mark`` only see messages received after now."""
        return len(self.rx)

    def _find(self, mtype: str, pred: Callable[[Any], bool] | None, since: int) -> Rx | None:
        lst = self.by_type.get(mtype, [])
        i = bisect.bisect_left(lst, since, key=lambda r: r.seq)
        for r in lst[i:]:
            if pred is None or pred(r.msg):
                return r
        return None

    def wait(self, mtype: str, pred: Callable[[Any], bool] | None = None, *,
             timeout: float = 10.0, since: int | None = None) -> Rx:
        """The first ``mtype`` message (received at or after ``since``) matching ``pred``."""
        start = self.mark if since is None else since
        deadline = time.monotonic() + timeout
        while True:
            r = self._find(mtype, pred, start)
            if r is not None:
                return r
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out after {timeout} s waiting for {mtype}"
                                     f"{self.diagnostics()}")
            self.pump(min(left, 0.05))

    def wait_until(self, cond: Callable[[], bool], *, timeout: float, what: str = "") -> None:
        """Pump until ``cond()`` holds."""
        deadline = time.monotonic() + timeout
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out after {timeout} s waiting for "
                                     f"{what or cond}{self.diagnostics()}")
            self.pump(min(left, 0.05))

    def run_sim(self, dt_s: float, *, timeout: float = 20.0) -> None:
        """Pump until sim time has advanced by ``dt_s`` from the newest stamp."""
        self.wait_until(lambda: self.sim_us is not None, timeout=timeout, what="sim time")
        end = self.sim_us + int(round(dt_s * 1e6))  # type: ignore[operator]
        self.wait_until(lambda: self.sim_us >= end, timeout=timeout,  # type: ignore[operator]
                        what=f"sim time {end / 1e6:.3f} s")

    def collect(self, mtype: str, since: int = 0, until: int | None = None) -> list[Rx]:
        """Every ``mtype`` message received in ``[since, until)`` (arrival order)."""
        return [r for r in self.by_type.get(mtype, []) if r.seq >= since
                and (until is None or r.seq < until)]

    def latest(self, mtype: str, timeout: float = 10.0) -> Any:
        """The newest ``mtype`` message (waits for one if none yet)."""
        lst = self.by_type.get(mtype)
        if not lst:
            return self.wait(mtype, timeout=timeout, since=0).msg
        return lst[-1].msg

    def diagnostics(self) -> str:
        tail = [r.msg.get_type() for r in self.rx[-12:]]
        hb = self.by_type.get("HEARTBEAT")
        s = f"\n  sim time {self.sim_us} us; {len(self.rx)} msgs; last: {tail}"
        if hb:
            m = hb[-1].msg
            s += f"\n  last heartbeat: base_mode {m.base_mode} custom_mode {m.custom_mode:#x}" \
                 f" status {m.system_status}"
        st = self.by_type.get("STATUSTEXT")
        if st:
            s += "\n  statustext: " + "; ".join(r.msg.text for r in st[-6:])
        if self.process is not None:
            s += self.process.diagnostics()
        return s

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def send_raw(self, data: bytes) -> None:
        """One datagram of raw bytes to the SITL."""
        self.conn.write(data)

    def command(self, cmd: int, *params: float, use_int: bool = False, timeout: float = 10.0,
                target: tuple[int, int] = (SITL_SYS, SITL_COMP)) -> int:
        """Send COMMAND_LONG (or COMMAND_INT) and return the MAV_RESULT of its ACK."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        mark = self.mark
        if use_int:
            self.send(self.mav.command_int_encode(target[0], target[1], mavlink.MAV_FRAME_GLOBAL,
                                                  cmd, 0, 0, p[0], p[1], p[2], p[3],
                                                  int(p[4]), int(p[5]), p[6]))
        else:
            self.send(self.mav.command_long_encode(target[0], target[1], cmd, 0, *p))
        ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, since=mark, timeout=timeout)
        assert ack.msg.target_system == self.mav.srcSystem
        return int(ack.msg.result)

    def arm(self, arm: bool = True, force: bool = False, **kw: Any) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0,
                            FORCE_MAGIC if force else 0.0, **kw)

    def set_mode(self, main: int, sub: int = 0, base_mode: int = 1, **kw: Any) -> int:
        """DO_SET_MODE with a custom mode: PX4 (main, sub) or an ArduCopter mode number."""
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, base_mode, main, sub, **kw)

    def set_interval(self, msg_id: int, interval_us: float, **kw: Any) -> int:
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, **kw)

    def param_set(self, name: str, value: float, timeout: float = 5.0) -> Any:
        """PARAM_SET; returns the PARAM_VALUE echo."""
        mark = self.mark
        self.send(self.mav.param_set_encode(SITL_SYS, SITL_COMP, name.encode(), float(value),
                                            mavlink.MAV_PARAM_TYPE_REAL32))
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, since=mark,
                         timeout=timeout).msg

    def heartbeat_now(self) -> Any:
        """The next HEARTBEAT."""
        return self.wait("HEARTBEAT", lambda m: True).msg

    def mode_now(self) -> tuple[int, int]:
        return px4_mode(self.heartbeat_now().custom_mode)

    def odometry(self) -> Any:
        """The newest state: ODOMETRY, or against ArduCopter the paired state."""
        return self.latest(self.state_type)

    def request_state(self, hz: float = 50.0) -> None:
        """ArduCopter streams nothing until asked: the state pair (and EXTENDED_SYS_STATE,
        SYSTEM_TIME) at ``hz``."""
        self.pair_states()
        iv = 1e6 / hz
        for mid in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            assert self.set_interval(mid, iv) == ACCEPTED
        for mid in (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME):
            assert self.set_interval(mid, 200000) == ACCEPTED
        self.wait("STATE", since=0, timeout=10)

    def prime(self, sp: Setpoint, sim_s: float = 1.3, timeout: float = 20.0) -> None:
        """Stream ``sp`` on every ODOMETRY for ``sim_s`` of sim time."""
        self.setpoint = lambda _odo: sp
        self.run_sim(sim_s, timeout=timeout)

    def takeoff_offboard(self, thrust: float = 0.4, climb_s: float = 1.5,
                         timeout: float = 20.0, prime_s: float = 1.3) -> None:
        """PX4: prime rate setpoints, OFFBOARD, arm, climb with ``thrust`` for ``climb_s``."""
        sp: Setpoint = (ATT_IGN | YAW_RATE_IGN, LEVEL_Q, (0.0, 0.0, 0.0), thrust)
        self.prime(sp, sim_s=prime_s, timeout=timeout)
        assert self.set_mode(*OFFBOARD) == ACCEPTED
        assert self.arm() == ACCEPTED
        self.run_sim(climb_s, timeout=timeout)


def write_plant(path: Path, *, version: str | None = None, params: dict | None = None,
                ardupilot: dict | None = None, events: list | None = None,
                **autopilot: Any) -> Path:
    """The demo plant with its autopilot (version, parameters, ArduCopter switches, other
    ``autopilot.*`` keys) or events changed, written to ``path``; returns it."""
    import yaml

    d = yaml.safe_load(DEMO_PLANT.read_text())
    ap = d.setdefault("autopilot", {})
    if version is not None:
        ap["version"] = version
    if params is not None:
        ap.setdefault("params", {}).update(params)
    if ardupilot is not None:
        ap.setdefault("ardupilot", {}).update(ardupilot)
    ap.update(autopilot)
    if events is not None:
        d["events"] = events
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def rate_sp(p: float, q: float, r: float, thrust: float, mask: int = ATT_IGN) -> Setpoint:
    return (mask, LEVEL_Q, (p, q, r), thrust)


def att_sp(q: tuple[float, float, float, float], thrust: float, mask: int = RATES_IGN
           ) -> Setpoint:
    return (mask, q, (0.0, 0.0, 0.0), thrust)


# The demo plant as the companion may know it: for hover thrust in tests.
DEMO_MASS_KG, DEMO_G, DEMO_BZ, DEMO_THRUST_MAX_N = 0.2, 9.8, 0.3, 8.0
DEMO_HOVER = DEMO_MASS_KG * (DEMO_G + DEMO_BZ) / DEMO_THRUST_MAX_N  # normalized, ~0.2525


def hover_sp(z_ref: float, mask: int = ATT_IGN | YAW_RATE_IGN, kp: float = 4.0,
             kd: float = 3.0) -> SetpointFn:
    """PX4 rate-path setpoints (zero rates) with a PD altitude loop to ``z_ref`` (NED)."""

    def fn(odo: Any) -> Setpoint:
        acc = kp * (odo.z - z_ref) + kd * odo.vz  # upward acceleration demand
        thrust = DEMO_MASS_KG * (DEMO_G + DEMO_BZ + acc) / DEMO_THRUST_MAX_N
        return (mask, LEVEL_Q, (0.0, 0.0, 0.0), min(max(thrust, 0.0), 1.0))

    return fn


class SitlProcess:
    """``offboard sitl`` as a child process with a :class:`MavClient` on free ports."""

    def __init__(self, workdir: Path, *, autopilot: str | None = None, speed: float | None = None,
                 lockstep: bool = False, lockstep_timeout: float = 30.0, duration: float = 60.0,
                 log: Path | None = None, plant: Path = DEMO_PLANT,
                 extra: tuple[str, ...] = (), mavsdk_port: int | None = None) -> None:
        """``mavsdk_port``: talk to another client listening there instead of a MavClient."""
        self._client: MavClient | None = None
        if mavsdk_port is None:
            (client_port,) = free_udp_ports(1)
            self._client = MavClient(client_port, lockstep=lockstep)  # listening first
            self._client.process = self
        else:
            client_port = mavsdk_port
        (self.sitl_port,) = [p for p in free_udp_ports(2) if p != client_port][:1]
        args = [sys.executable, "-m", "offboard_lab.cli", "sitl", "--plant", str(plant),
                "--connect", f"udpout:127.0.0.1:{client_port}",
                "--bind", f"127.0.0.1:{self.sitl_port}", "--duration", f"{duration:g}"]
        if autopilot:
            args += ["--autopilot", autopilot]
        if lockstep:
            args += ["--lockstep", "--lockstep-timeout", f"{lockstep_timeout:g}"]
        elif speed is not None:
            args += ["--speed", f"{speed:g}"]
        if log is not None:
            args += ["--log", str(log)]
        args += list(extra)
        self.args = args
        workdir.mkdir(parents=True, exist_ok=True)
        self.stderr_path = workdir / f"sitl-{self.sitl_port}.stderr"
        self._stderr = open(self.stderr_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(args, cwd=ROOT, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=self._stderr)

    @property
    def client(self) -> MavClient:
        assert self._client is not None, "this SITL talks to another client"
        return self._client

    def diagnostics(self) -> str:
        rc = self.proc.poll()
        with contextlib.suppress(OSError):
            self._stderr.flush()
        try:
            err = self.stderr_path.read_text()[-1500:]
        except OSError:
            err = ""
        return f"\n  sitl pid {self.proc.pid} rc {rc}; stderr:\n{err}"

    def wait_exit(self, timeout: float) -> int:
        """Wait for the SITL to end by itself (``--duration``), pumping the client."""
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None:
            if time.monotonic() > deadline:
                raise AssertionError(f"SITL still running after {timeout} s"
                                     f"{self.diagnostics()}")
            self.client.pump(0.02)
        return int(self.proc.returncode)

    def stop(self, timeout: float = 5.0) -> None:
        """Terminate by PID, kill after ``timeout``; close the client."""
        try:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout)
        finally:
            if self._client is not None:
                self._client.close()
            self._stderr.close()


@contextlib.contextmanager
def sitl_pool(workdir: Path) -> Iterator[Callable[..., SitlProcess]]:
    """Yield ``start(**kw) -> SitlProcess`` (first HEARTBEAT received); stop them all after."""
    procs: list[SitlProcess] = []

    def start(*, wait_heartbeat: bool = True, state_hz: float | None = 50.0,
              **kw: Any) -> SitlProcess:
        """``state_hz``: against ArduCopter, ask for the state at this rate (None: not)."""
        p = SitlProcess(workdir, **kw)
        procs.append(p)
        if wait_heartbeat:
            p.client.wait("HEARTBEAT", timeout=15.0, since=0)
            if kw.get("autopilot") == "ardupilot" and state_hz is not None:
                p.client.request_state(state_hz)
        return p

    try:
        yield start
    finally:
        for p in procs:
            p.stop()
