"""The companion over MAVLink against the SITL, two processes on loopback (run by hand).

    python benchmarks/bench_link.py [--json] [--skip-realtime] [--repeat N]

* ``lockstep_realtime_factor``: the 60 s cargo mission (configs/missions/demo.yaml,
  rate output at 250 Hz) in lockstep: simulated seconds of the whole flight (prime,
  takeoff, 60 s of tracking, descent, landing) per wall second, from the start of the
  SITL process to the disarm; median (and all runs) of ``--repeat`` flights.
  Both processes busy-poll between turns (``--busy-poll-ms``, on with two or more CPUs).
* ``host_sum_range_1000_us``: ``sum(range(1000))`` in microseconds, to tell a slow host
  from a slow commit (this machine's host has measured 12 to 24 us);
  ``host_steal_fraction``: the share of CPU time the hypervisor took during the lockstep
  flights (``/proc/stat``, Linux; None elsewhere). Both processes compute in turn, so steal
  time lands on the critical path: with 0.3 - 0.5 % of steal the flights measured
  11.8 - 13.8x; in a set with about 10 % (over the whole benchmark) 10.0 - 11.7x.
* ``realtime_*``: the same mission in real time, 30 s of tracking at 250 Hz: tick
  latency (state received -> setpoint sent) p50 / p99 / max and missed ticks.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import timeit
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard.config import load_mission  # noqa: E402
from offboard.runtime.runner import Runner, RunOptions  # noqa: E402
from offboard_lab.demo import free_udp_port, start_sitl, stop_child  # noqa: E402


def fly(duration_s: float, lockstep: bool) -> tuple[dict, float]:
    """One flight of the demo mission with ``duration_s`` of tracking."""
    m = load_mission(ROOT / "configs/missions/demo.yaml")
    m = replace(m, duration_s=duration_s)
    out = Path(tempfile.mkdtemp(prefix="bench_link_"))
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(ROOT / "configs/plants/demo.yaml"), app, sitl, lockstep=lockstep,
                       truth=out / "truth.csv", autopilot="px4", duration_s=duration_s + 200)
    try:
        t0 = time.perf_counter()
        Runner(m, RunOptions(url=f"udpin:127.0.0.1:{app}", out_dir=str(out), lockstep=lockstep,
                             status_line=False)).run()
        wall = time.perf_counter() - t0
    finally:
        stop_child(child)
    return json.loads((out / "summary.json").read_text()), wall


def host_reference_us() -> float:
    """``sum(range(1000))`` in microseconds (best of 5): how fast this host is right now."""
    return round(min(timeit.repeat("sum(range(1000))", number=10000, repeat=5)) / 10000 * 1e6,
                 1)


def _cpu_ticks() -> tuple[int, int] | None:
    """(all CPU ticks, steal ticks) from /proc/stat, or None."""
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    return sum(f[:8]), (f[7] if len(f) > 7 else 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--repeat", type=int, default=3, help="lockstep flights (default 3)")
    a = ap.parse_args()
    out: dict = {"host_sum_range_1000_us": host_reference_us()}
    runs = []
    cpu0 = _cpu_ticks()
    for _ in range(max(1, a.repeat)):
        s, wall = fly(60.0, lockstep=True)
        runs.append((s["duration_s"] / wall, s["duration_s"], wall, s["exit_reason"]))
    cpu1 = _cpu_ticks()
    out["host_steal_fraction"] = (
        round((cpu1[1] - cpu0[1]) / max(1, cpu1[0] - cpu0[0]), 3) if cpu0 and cpu1 else None)
    runs.sort()
    med = runs[len(runs) // 2]
    out.update({
        "lockstep_sim_s": med[1],
        "lockstep_wall_s": round(med[2], 2),
        "lockstep_realtime_factor": round(med[0], 2),
        "lockstep_realtime_factor_runs": [round(r[0], 2) for r in runs],
        "lockstep_exit_reason": med[3],
    })
    if not a.skip_realtime:
        r, _ = fly(30.0, lockstep=False)
        out.update({
            "realtime_tick_latency_p50_ms": r["tick_latency_p50_ms"],
            "realtime_tick_latency_p99_ms": r["tick_latency_p99_ms"],
            "realtime_tick_latency_max_ms": r["tick_latency_max_ms"],
            "realtime_missed_ticks": r["missed_ticks"],
            "realtime_states_received": r["states_received"],
            "realtime_exit_reason": r["exit_reason"],
        })
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:34s} {v}")


if __name__ == "__main__":
    main()
