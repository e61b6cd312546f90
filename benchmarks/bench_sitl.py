"""SITL link benchmarks (run by hand; not a test).

    python benchmarks/bench_sitl.py [--json] [--exchanges N] [--jitter-s S]

Both start ``offboard sitl`` as a separate process on free loopback UDP ports.

* **Lockstep throughput**: ``--lockstep`` with the state period set to 1 ms
  (ODOMETRY at 1 kHz, physics 1 kHz, so one physics step per exchange) against a
  trivial hovering companion that answers every ODOMETRY with a SET_ATTITUDE_TARGET
  (``time_boot_ms`` = the state's time). Reported: plant-controller exchanges per
  wall second, for two companions: ``pymavlink`` (parses every message the SITL
  sends, as a real client would) and ``raw`` (recognises ODOMETRY by its header
  without parsing anything: what is left is the SITL's own cost, packing the
  answer, and the loopback round trip).
* **Real-time jitter**: ``--speed 1``, ODOMETRY at 250 Hz for ``--jitter-s`` s.
  Reported: p50 / p99 / max of the deviation of the wall-clock inter-arrival time
  from 4 ms, and of the sim-timestamp steps (``time_usec`` differences, which
  should all be 4000 us).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

ROOT = Path(__file__).resolve().parent.parent
PLANT = ROOT / "configs" / "plants" / "demo.yaml"
HOVER = 0.2 * (9.8 + 0.3) / 8.0  # the demo plant's hover thrust, normalized
ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _start_sitl(client_port: int, sitl_port: int, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "offboard_lab.cli", "sitl", "--plant", str(PLANT), "--quiet",
           "--connect", f"udpout:127.0.0.1:{client_port}", "--bind", f"127.0.0.1:{sitl_port}",
           *args]
    return subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def _send(sock: socket.socket, mav: Any, addr: Any, msg: Any) -> None:
    sock.sendto(msg.pack(mav), addr)
    mav.seq = (mav.seq + 1) % 256


ARM_AT_US = 1_100_000


def bench_lockstep(exchanges: int, client: str) -> dict[str, Any]:
    """Exchanges per second in lockstep at a 1 kHz state period."""
    client_port, sitl_port = _free_ports(2)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{client_port}", source_system=245,
                                      source_component=191, dialect="common")
    mav = conn.mav
    sock: socket.socket = conn.port
    sock.setblocking(True)
    duration = exchanges / 1000.0 + 0.001
    proc = _start_sitl(client_port, sitl_port, "--lockstep", "--lockstep-timeout", "30",
                       "--duration", f"{duration:g}")
    addr = None
    answered = -1
    z_min = 0.0
    n = 0
    t_first = t_last = 0.0
    try:
        deadline = time.monotonic() + 60 + exchanges / 500
        sock.settimeout(1.0)
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                data, addr = sock.recvfrom(65536)
            except TimeoutError:
                continue
            if client == "raw":
                # MAVLink 2 header: magic, len, incompat, compat, seq, sys, comp, msgid(3)
                if len(data) < 20 or data[0] != 0xFD or (data[7] | data[8] << 8 |
                                                         data[9] << 16) != ODOMETRY:
                    continue
                # payload: time_usec, x, y, z, q[4], vx, vy, vz, ... (MAVLink wire order)
                t_us, z = struct.unpack_from("<Q8xf", data, 10)
                (vz,) = struct.unpack_from("<f", data, 10 + 8 + 4 * 9)
            else:
                odo = None
                for m in mav.parse_buffer(data) or ():
                    if m.get_type() == "ODOMETRY":
                        odo = m
                if odo is None:
                    continue
                t_us, z, vz = odo.time_usec, odo.z, odo.vz
            if t_us <= answered and t_us != 0:
                continue
            if t_us == 0 and answered < 0:
                _send(sock, mav, addr, mav.command_long_encode(
                    1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ODOMETRY, 1000, 0, 0, 0, 0, 0))
                t_first = time.perf_counter()
            if t_us == ARM_AT_US:  # after > 1 s of setpoints: OFFBOARD, arm, take off
                for cmd, p1, p2 in ((mavlink.MAV_CMD_DO_SET_MODE, 1, 6),
                                    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)):
                    _send(sock, mav, addr, mav.command_long_encode(1, 1, cmd, 0, p1, p2, 0, 0, 0,
                                                                   0, 0))
            answered = t_us
            z_min = min(z_min, z)
            # hold 1 m up with a PD loop on the (body-frame, near level) odometry
            thrust = HOVER + 0.2 * (4.0 * (z + 1.0) + 3.0 * vz) / 8.0
            _send(sock, mav, addr, mav.set_attitude_target_encode(
                t_us // 1000, 1, 1, 128 | 4, [1, 0, 0, 0], 0.0, 0.0, 0.0,
                min(max(thrust, 0.0), 1.0)))
            n += 1
            t_last = time.perf_counter()
    finally:
        _stop(proc)
        conn.close()
    wall = t_last - t_first
    return {"client": client, "exchanges": n - 1, "wall_s": wall,
            "exchanges_per_s": (n - 1) / wall if wall > 0 else 0.0,
            "sim_s": answered / 1e6, "realtime_factor": answered / 1e6 / wall if wall else 0.0,
            "z_min_m": z_min}


def bench_jitter(seconds: float, rate_hz: float = 250.0) -> dict[str, Any]:
    """Real-time ODOMETRY at ``rate_hz``: wall inter-arrival and sim-step statistics."""
    client_port, sitl_port = _free_ports(2)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{client_port}", source_system=245,
                                      source_component=191, dialect="common")
    mav = conn.mav
    sock: socket.socket = conn.port
    settle = 1.0
    proc = _start_sitl(client_port, sitl_port, "--speed", "1",
                       "--duration", f"{seconds + settle + 3:g}")
    period_us = int(round(1e6 / rate_hz))
    arrivals: list[tuple[float, int]] = []
    set_at: int | None = None
    try:
        deadline = time.monotonic() + seconds + settle + 20
        while time.monotonic() < deadline and proc.poll() is None:
            r, _, _ = select.select([sock], [], [], 0.5)
            if not r:
                continue
            while True:
                try:
                    data, addr = sock.recvfrom(65536)
                except BlockingIOError:
                    break
                now = time.perf_counter()
                for m in mav.parse_buffer(data) or ():
                    if m.get_type() != "ODOMETRY":
                        continue
                    if set_at is None:
                        set_at = m.time_usec
                        sock.sendto(mav.command_long_encode(
                            1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ODOMETRY, period_us,
                            0, 0, 0, 0, 0).pack(mav), addr)
                        mav.seq = (mav.seq + 1) % 256
                    elif m.time_usec >= set_at + settle * 1e6:
                        arrivals.append((now, m.time_usec))
            if arrivals and arrivals[-1][1] - arrivals[0][1] >= seconds * 1e6:
                break
    finally:
        _stop(proc)
        conn.close()
    walls = [(b[0] - a[0]) * 1e6 for a, b in zip(arrivals, arrivals[1:])]
    sims = [b[1] - a[1] for a, b in zip(arrivals, arrivals[1:])]
    dev = [abs(w - period_us) for w in walls]
    sdev = [abs(s - period_us) for s in sims]
    return {
        "rate_hz": rate_hz, "messages": len(arrivals), "seconds": seconds,
        "wall_interarrival_us": {"mean": statistics.fmean(walls), "p50": _pct(walls, 0.5),
                                 "p99": _pct(walls, 0.99), "max": max(walls)},
        "wall_deviation_us": {"p50": _pct(dev, 0.5), "p99": _pct(dev, 0.99), "max": max(dev)},
        "sim_step_us": {"p50": _pct(sims, 0.5), "p99": _pct(sims, 0.99), "max": max(sims),
                        "min": min(sims)},
        "sim_step_deviation_us": {"p50": _pct(sdev, 0.5), "p99": _pct(sdev, 0.99),
                                  "max": max(sdev)},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--exchanges", type=int, default=10000, help="lockstep exchanges per run")
    ap.add_argument("--jitter-s", type=float, default=10.0, help="seconds of 250 Hz ODOMETRY")
    ap.add_argument("--skip-jitter", action="store_true")
    a = ap.parse_args()
    out: dict[str, Any] = {
        "lockstep_pymavlink": bench_lockstep(a.exchanges, "pymavlink"),
        "lockstep_raw": bench_lockstep(a.exchanges, "raw"),
    }
    if not a.skip_jitter:
        out["realtime_jitter"] = bench_jitter(a.jitter_s)
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    for k in ("lockstep_pymavlink", "lockstep_raw"):
        r = out[k]
        print(f"{k:20s} {r['exchanges_per_s']:8.0f} exchanges/s  ({r['exchanges']} in "
              f"{r['wall_s']:.2f} s, {r['realtime_factor']:.2f}x real time)")
    if "realtime_jitter" in out:
        j = out["realtime_jitter"]
        w, s = j["wall_deviation_us"], j["sim_step_us"]
        print(f"realtime 250 Hz      wall deviation p50 {w['p50']:.0f} us  p99 {w['p99']:.0f} us"
              f"  max {w['max']:.0f} us;  sim step p50 {s['p50']} us  p99 {s['p99']} us  "
              f"max {s['max']} us  ({j['messages']} msgs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
