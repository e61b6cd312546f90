"""The app's memory over a long flight: bounded, not growing with the flight (run by hand).

    python benchmarks/bench_memory.py [--duration S] [--keep DIR]

Flies the demo mission (configs/missions/demo.yaml, rate output at 250 Hz) with
``duration_s`` of tracking (default 600, through a temporary mission YAML) against the
bundled SITL in lockstep: ``offboard sitl --lockstep`` and ``offboard run --lockstep`` as
two child processes on loopback. Every 0.5 s of wall time it samples the app process's
``/proc/PID/status`` (VmRSS, VmHWM; Linux) and the vehicle time of the last row of its
``flight.csv`` (flushed 10 times a second). The app keeps no rows in memory
(:mod:`offboard.runtime.flightlog` streams them to ``flight.csv``; the latency statistics are
bounded :class:`offboard.summary.Quantiles`), so its RSS at 1 minute and at 10 minutes of
flight time should be the same within noise.

Prints one JSON object: ``rss_kb_at_60s``, ``rss_kb_at_600s`` (the first samples at or after
those vehicle times; with a shorter ``--duration``, the last sample), their difference
``growth_kb`` and ``growth_kb_per_min`` between them, the peak ``vm_hwm_kb``, the flight's
exit code and reason, its wall time, and a sample every 30 s of flight time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard_lab.demo import free_udp_port, start_sitl, stop_child  # noqa: E402

SAMPLE_S = 0.5


def proc_status_kb(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM (kB) of process ``pid`` from /proc (empty if it is gone)."""
    out: dict[str, int] = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    k, v = line.split(":", 1)
                    out[k] = int(v.split()[0])
    except OSError:
        pass
    return out


def last_t_s(csv: Path) -> float | None:
    """The vehicle time (first column) of the last whole row of ``flight.csv``."""
    try:
        with open(csv, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read().decode("ascii", "replace")
    except OSError:
        return None
    for line in reversed(tail.split("\n")[:-1]):  # the text after the last newline: partial
        head = line.split(",", 1)[0]
        try:
            return float(head)
        except ValueError:
            continue
    return None


def at(samples: list[tuple[float, int]], t_s: float) -> tuple[float, int] | None:
    """The first sample at or after vehicle time ``t_s`` (else the last one)."""
    for s in samples:
        if s[0] >= t_s:
            return s
    return samples[-1] if samples else None


def run(duration_s: float, keep: Path | None) -> dict[str, Any]:
    out = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="bench_memory_"))
    out.mkdir(parents=True, exist_ok=True)
    d = yaml.safe_load((ROOT / "configs/missions/demo.yaml").read_text())
    d["duration_s"] = float(duration_s)
    mission = out / "mission.yaml"
    mission.write_text(yaml.safe_dump(d))
    app_port, sitl_port = free_udp_port(), free_udp_port()
    sitl = start_sitl(str(ROOT / "configs/plants/demo.yaml"), app_port, sitl_port,
                      lockstep=True, truth=out / "truth.csv", autopilot="px4",
                      duration_s=duration_s + 300)
    samples: list[tuple[float, int]] = []
    hwm = 0
    t0 = time.monotonic()
    try:
        app = subprocess.Popen(
            [sys.executable, "-m", "offboard_lab.cli", "run", str(mission), "--connect",
             f"udpin:127.0.0.1:{app_port}", "--lockstep", "--out", str(out / "run"),
             "--quiet"], cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=open(out / "run.stderr", "wb"))  # noqa: SIM115 - closed with the child
        try:
            while app.poll() is None:
                time.sleep(SAMPLE_S)
                st = proc_status_kb(app.pid)
                t = last_t_s(out / "run" / "flight.csv")
                if "VmRSS" in st and t is not None:
                    samples.append((t, st["VmRSS"]))
                    hwm = max(hwm, st.get("VmHWM", 0))
        finally:
            stop_child(app)
    finally:
        stop_child(sitl)
    wall = time.monotonic() - t0
    err = (out / "run.stderr").read_text(errors="replace")
    summary = json.loads((out / "run" / "summary.json").read_text())
    a, b = at(samples, 60.0), at(samples, 600.0 if duration_s >= 600 else samples[-1][0])
    res: dict[str, Any] = {
        "duration_s": duration_s,
        "exit_code": app.returncode,
        "exit_reason": summary.get("exit_reason"),
        "flight_s": samples[-1][0] if samples else None,
        "wall_s": round(wall, 1),
        "rss_kb_at_60s": a[1] if a else None,
        "rss_kb_at_600s": b[1] if b else None,
        "rss_sampled_at_s": [a[0] if a else None, b[0] if b else None],
        "growth_kb": (b[1] - a[1]) if a and b else None,
        "growth_kb_per_min": (round((b[1] - a[1]) / ((b[0] - a[0]) / 60.0), 1)
                              if a and b and b[0] > a[0] else None),
        "vm_hwm_kb": hwm,
        "tick_latency_p99_ms": summary.get("tick_latency_p99_ms"),
        "setpoints_sent": summary.get("setpoints_sent"),
        "samples_every_30s": [],
    }
    nxt = 0.0
    for t, rss in samples:
        if t >= nxt:
            res["samples_every_30s"].append([round(t, 1), rss])
            nxt = t + 30.0
    if app.returncode != 0:
        res["stderr_tail"] = err[-1000:]
    if keep is None:
        shutil.rmtree(out, ignore_errors=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0,
                    help="seconds of tracking (default 600)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="write the flight here and keep it (default: a temporary directory)")
    a = ap.parse_args()
    if not os.path.exists("/proc/self/status"):
        print("bench_memory: needs Linux /proc", file=sys.stderr)
        return 2
    res = run(a.duration, a.keep)
    print(json.dumps(res, indent=2))
    return 0 if res["exit_code"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
