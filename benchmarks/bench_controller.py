"""Controller step cost and offline real-time factor (run by hand; not a test).

    python benchmarks/bench_controller.py [--json]

* ``controller_step_us_median``: median wall time of one ``BacksteppingController.step``
  (torque output, paper gains) over states taken from a real case-i flight.
* ``offline_realtime_factor``: simulated seconds per wall second for the 60 s paper
  case i with the controller at 250 Hz and RK4 physics at 1 kHz.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard.config import load_mission  # noqa: E402
from offboard.control.backstepping import BacksteppingController  # noqa: E402
from offboard.trajectory import from_config  # noqa: E402
from sitl.dynamics import Plant  # noqa: E402
from sitl.offline import simulate  # noqa: E402
from sitl.plantconfig import load_plant  # noqa: E402


def bench_step(n_states: int = 2000, repeats: int = 15) -> dict[str, float]:
    """Median and p90 of one controller step, timed in batches over recorded states."""
    mission = load_mission(ROOT / "configs/missions/paper_case_i.yaml")
    plant_cfg = load_plant(ROOT / "configs/plants/paper.yaml")
    traj = from_config(mission.trajectory)
    ctrl = BacksteppingController(mission.controller)
    plant = Plant(plant_cfg.params, s=plant_cfg.initial_state)
    samples = []
    for _ in range(n_states):
        st = plant.vehicle_state()
        ref = traj.update(st.t_s)
        cmd, _ = ctrl.step(st, ref, 1e-3)
        samples.append((st, ref))
        for _ in range(5):
            plant.step(cmd.thrust_n, cmd.torque_frd_nm, 1e-3)  # type: ignore[union-attr]
    ctrl = BacksteppingController(mission.controller)
    step = ctrl.step
    per_call = []
    batch = 50
    for _ in range(repeats):
        for i in range(0, n_states, batch):
            chunk = samples[i:i + batch]
            t0 = time.perf_counter()
            for st, ref in chunk:
                step(st, ref, 1e-3)
            per_call.append((time.perf_counter() - t0) / len(chunk) * 1e6)
    per_call.sort()
    return {"median": statistics.median(per_call), "p90": per_call[int(0.9 * len(per_call))]}


def bench_offline(repeats: int = 3) -> float:
    """Best-of real-time factor of the 60 s case i at 250 Hz control, 1 kHz physics."""
    mission = load_mission(ROOT / "configs/missions/paper_case_i.yaml")
    mission = replace(mission, rate_hz=250.0)
    plant_cfg = load_plant(ROOT / "configs/plants/paper.yaml")
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        rec = simulate(mission, plant_cfg)
        wall = time.perf_counter() - t0
        best = max(best, rec.summary["duration_s"] / wall)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    step = bench_step()
    rtf = bench_offline()
    out = {"controller_step_us_median": round(step["median"], 3),
           "controller_step_us_p90": round(step["p90"], 3),
           "offline_realtime_factor": round(rtf, 1)}
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:28s} {v}")


if __name__ == "__main__":
    main()
