"""Campaign throughput benchmark (run by hand; not a test).

    python benchmarks/bench_campaign.py [--runs N] [--json] [--profile]

The issue's scenario: the paper's 60 s cargo flight (``configs/missions/paper_cargo.yaml``
against ``configs/plants/paper_cargo.yaml``), controller 250 Hz, physics 1 kHz, the
backstepping law, with a spread of mass, inertia and disturbance so that no two runs are
alike. Measured, each with ``offboard_lab.campaign.run_campaign`` (no report):

* the offline real-time factor of one flight in this process (``sitl.offline.simulate``);
* runs/s with 1 and with 2 local worker processes, and the speed-up;
* the per-run overhead share: everything that is not ``simulate`` (pool start, building
  the configs, the pre-flight check, the row, its write), from the rows' timing columns
  and the campaign's wall time;
* the time 1000 runs take at the 2-worker rate, against the issue's 10 min.

``--profile`` adds the top functions (own time) of one simulated flight.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard_lab.campaign import expand, load_campaign, read_results, run_campaign  # noqa: E402
from offboard_lab.campaign.engines import ResultsStore  # noqa: E402
from offboard_lab.campaign.runner import columns  # noqa: E402
from offboard_lab.campaign.spec import build_configs  # noqa: E402

CAMPAIGN = """\
name: bench_paper_cargo
mission: {root}/configs/missions/paper_cargo.yaml
plant: {root}/configs/plants/paper_cargo.yaml
controllers: [{controllers}]
seeds: {seeds}
overrides:
  mission.controller.rate_hz: 250
parameters:
  - key: plant.mass_kg
    uniform: [0.18, 0.22]
  - key: plant.j_kg_m2
    scale: [0.8, 1.2]
  - key: plant.b_v_m_s2
    scale: [0.5, 1.5]
"""


def _campaign(tmp: Path, runs: int, controllers: str) -> Path:
    n_ctrl = len(controllers.split(","))
    f = tmp / "bench.yaml"
    f.write_text(CAMPAIGN.format(root=ROOT, controllers=controllers,
                                 seeds=max(1, runs // n_ctrl)))
    return f


def realtime_factor(f: Path, repeats: int = 3) -> dict[str, Any]:
    """Offline real-time factor of the first run, in this process."""
    from sitl.offline import simulate

    c = load_campaign(f)
    run = expand(c)[0]
    walls = []
    for _ in range(repeats):
        m, p = build_configs(c, run.overrides)
        t0 = time.perf_counter()
        simulate(m, p)
        walls.append(time.perf_counter() - t0)
    best = min(walls)
    return {"sim_s": m.duration_s, "wall_best_s": best, "wall_median_s": statistics.median(walls),
            "realtime_factor": m.duration_s / best}


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _cpu_ticks() -> tuple[int, int]:
    """(idle, total) jiffies of the machine so far (/proc/stat)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return v[3] + v[4], sum(v)


def campaign_rate(f: Path, jobs: int, out: Path) -> dict[str, Any]:
    cpu0 = _children_cpu_s()  # the workers' CPU time, counted when the pool has joined them
    idle0, all0 = _cpu_ticks()
    t0 = time.perf_counter()
    res = run_campaign(f, out, jobs=jobs, report=False, progress=False)
    wall = time.perf_counter() - t0
    cpu = _children_cpu_s() - cpu0
    idle1, all1 = _cpu_ticks()
    rows = read_results(out / "results.csv")
    n = len(rows)
    part = {k: sum(r[k] or 0.0 for r in rows) for k in
            ("config_wall_s", "preflight_wall_s", "sim_wall_s", "run_wall_s")}
    busy = wall * jobs  # worker-seconds the campaign held
    return {"jobs": jobs, "runs": n, "wall_s": wall, "runs_per_s": n / wall,
            "runs_per_s_per_core": n / wall / jobs, "outcomes": _count(rows),
            "share_simulate": part["sim_wall_s"] / busy,
            "share_preflight": part["preflight_wall_s"] / busy,
            "share_config": part["config_wall_s"] / busy,
            "share_other": 1.0 - part["run_wall_s"] / busy,  # pool start, IPC, writes, idle
            "overhead_share": 1.0 - part["sim_wall_s"] / busy,
            # inside the runs (configs, pre-flight, score, row) and outside them (pool start,
            # IPC, the parent writing rows, the last runs' tail)
            "per_run_overhead_share": 1.0 - part["sim_wall_s"] / part["run_wall_s"],
            "outside_runs_s": busy - part["run_wall_s"],
            "worker_cpu_s_per_run": cpu / n,  # what the runs cost, whatever else runs here
            # the workers' share of the CPUs they could have had, and the machine's idle
            # share: both low means other processes took the cores
            "worker_utilisation": cpu / busy,
            "machine_idle_share": (idle1 - idle0) / max(1, all1 - all0),
            "new": res["new"]}


def _count(rows: list[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in rows:
        out[str(r["outcome"])] = out.get(str(r["outcome"]), 0) + 1
    return out


def write_cost(f: Path, out: Path, n: int = 2000) -> float:
    """Seconds to append and flush one row to results.csv."""
    c = load_campaign(f)
    cols = columns(c)
    row = dict.fromkeys(cols, 0.123456789)
    row["run_id"] = "x"
    out.mkdir(parents=True, exist_ok=True)
    store = ResultsStore(out, c, cols, "offline")
    t0 = time.perf_counter()
    for i in range(n):
        store.append([{**row, "run_id": f"r{i}"}])
    store.close()
    return (time.perf_counter() - t0) / n


def profile(f: Path, top: int = 15) -> list[str]:
    from sitl.offline import simulate

    c = load_campaign(f)
    m, p = build_configs(c, expand(c)[0].overrides)
    pr = cProfile.Profile()
    pr.enable()
    simulate(m, p)
    pr.disable()
    st = pstats.Stats(pr)
    total = sum(v[2] for v in st.stats.values())  # type: ignore[attr-defined]
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]  # type: ignore[attr-defined]
    out = []
    for (file, line, name), (_cc, nc, tt, ct, _) in rows:
        where = f"{Path(file).parent.name}/{Path(file).name}:{line}"
        out.append(f"{100 * tt / total:5.1f} %  own {tt:6.3f} s  cum {ct:6.3f} s  "
                   f"{nc:>8d} calls  {name}  ({where})")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=60, help="runs per measurement (default 60)")
    ap.add_argument("--controllers", default="backstepping",
                    help="comma-separated controller kinds (default backstepping)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        f = _campaign(tmp, a.runs, a.controllers)
        res: dict[str, Any] = {"cores": len(os.sched_getaffinity(0)),
                               "load_avg_1min": os.getloadavg()[0]}
        res["offline"] = realtime_factor(f)
        res["one_worker"] = campaign_rate(f, 1, tmp / "j1")
        res["two_workers"] = campaign_rate(f, 2, tmp / "j2")
        res["speedup_1_to_2"] = (res["two_workers"]["runs_per_s"]
                                 / res["one_worker"]["runs_per_s"])
        res["row_write_s"] = write_cost(f, tmp / "w")
        res["s_per_1000_runs_2_workers"] = 1000.0 / res["two_workers"]["runs_per_s"]
        if a.profile:
            res["profile"] = profile(f)
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    o, w1, w2 = res["offline"], res["one_worker"], res["two_workers"]
    print(f"cores {res['cores']}, load average {res['load_avg_1min']:.2f} at the start")
    print(f"offline: one 60 s flight in {o['wall_best_s']:.3f} s (median "
          f"{o['wall_median_s']:.3f} s): real-time factor {o['realtime_factor']:.1f}")
    for w in (w1, w2):
        print(f"{w['jobs']} worker(s): {w['runs']} runs in {w['wall_s']:.1f} s = "
              f"{w['runs_per_s']:.3f} runs/s ({w['runs_per_s_per_core']:.3f} per core); "
              f"simulate {100 * w['share_simulate']:.1f} %, pre-flight "
              f"{100 * w['share_preflight']:.1f} %, configs {100 * w['share_config']:.2f} %, "
              f"other {100 * w['share_other']:.1f} % -> overhead "
              f"{100 * w['overhead_share']:.1f} % (inside the runs "
              f"{100 * w['per_run_overhead_share']:.1f} %, outside {w['outside_runs_s']:.2f} "
              f"worker-s); worker CPU {w['worker_cpu_s_per_run']:.3f} s "
              f"per run, workers busy {100 * w['worker_utilisation']:.0f} % of their cores, "
              f"machine idle {100 * w['machine_idle_share']:.0f} %; outcomes {w['outcomes']}")
    print(f"speed-up 1 -> 2 workers: {res['speedup_1_to_2']:.2f}x (target >= 1.8x)")
    print(f"one row appended and flushed: {1e6 * res['row_write_s']:.0f} us")
    cpu = w2["worker_cpu_s_per_run"]
    print(f"1000 runs cost {1000 * cpu:.0f} worker CPU-s: {1000 * cpu / 2 / 60:.1f} min on 2 "
          f"idle cores")
    t = res["s_per_1000_runs_2_workers"]
    print(f"1000 runs at the 2-worker rate: {t:.0f} s = {t / 60:.1f} min (target <= 10 min"
          f"{'' if t <= 600 else f': {t / 600:.2f}x over'})")
    for line in res.get("profile", []):
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
