"""Fly every zoo vehicle with gains: auto, offline, in rate and torque output; print the
README's table (steady mean error, clip share after convergence, m_hat after the +30 %
step, pre-flight verdict).

    python benchmarks/zoo_table.py

Offline (sitl.offline.simulate) from the path's start: the plants' ground is off and their
after-take-off events count from t = 0.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from offboard.config import load_mission
from offboard.geometry import euler_to_rot
from offboard.preflight import check
from offboard.trajectory import from_config
from sitl.dynamics import make_state
from sitl.offline import simulate
from sitl.plantconfig import load_plant

ROOT = Path(__file__).resolve().parent.parent / "configs"
ZOO = ("paper", "crazyflie", "racer250", "f450", "heavy_lift")


def fly(name: str, output: str) -> dict[str, object]:
    import yaml

    doc = yaml.safe_load((ROOT / "missions" / f"{name}.yaml").read_text())
    doc["controller"]["output"] = output
    tmp = Path(f"/tmp/zoo_{name}_{output}.yaml")
    tmp.write_text(yaml.safe_dump(doc))
    m = load_mission(tmp)
    pre = check(m, n_samples=500)
    row: dict[str, object] = {"vehicle": name, "output": output, "delta": m.controller.delta,
                              "preflight": "ok" if pre.ok else "REFUSED: " + pre.reasons[0]}
    if not pre.ok:
        return row
    pc = load_plant(ROOT / "plants" / f"{name}.yaml")
    r0 = from_config(m.trajectory).update(0.0)
    s0 = make_state(r0.pos_ned_m, r0.vel_ned_m_s, euler_to_rot(0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    pc = replace(pc, params=replace(pc.params, ground=False), initial_state=s0)
    s = simulate(m, pc).summary
    row.update(exit=s["exit_reason"], ss_mean_err_m=s["ss_mean_err_m"],
               clip=s.get("rate_clip_share"), m_hat=s["m_hat_final_kg"],
               m_true=s["m_true_final_kg"], tilt_rms_deg=s["tilt_rms_deg"])
    return row


def main() -> int:
    print("| vehicle | output | delta m/s | pre-flight | steady mean error | clip share | "
          "m_hat / truth after +30 % | tilt RMS | verdict |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ZOO:
        for out in ("rate", "torque"):
            r = fly(name, out)
            if "exit" not in r:
                print(f"| {name} | {out} | {r['delta']:.3g} | {r['preflight']} | - | - | - | - "
                      f"| refused |")
                continue
            clip = "-" if r["clip"] is None else f"{100 * r['clip']:.2f} %"
            err = abs(r["m_hat"] / r["m_true"] - 1)  # type: ignore[operator]
            print(f"| {name} | {out} | {r['delta']:.3g} | ok | {r['ss_mean_err_m']:.4f} m | "
                  f"{clip} | {r['m_hat']:.4g} / {r['m_true']:.4g} kg ({100 * err:.1f} %) | "
                  f"{r['tilt_rms_deg']:.2f} deg | {r['exit']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
