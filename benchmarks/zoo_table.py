"""Fly every zoo vehicle with gains: auto, offline and through the MAVLink SITL in lockstep,
in rate and torque output; print the README's table (steady mean error, clip share after
convergence, m_hat after the +30 % step, pre-flight verdict).

    python benchmarks/zoo_table.py [--offline-only]

Offline (sitl.offline.simulate) from the path's start: the plants' ground is off and their
after-take-off events count from t = 0. Lockstep: the whole flight (take-off from the
ground, the step 25 s after lift-off, landing) against ``offboard sitl``, scored against
the SITL's truth log.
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


def plant_file(name: str) -> Path:
    """The zoo vehicle's plant. ``paper``'s own (``plants/paper.yaml``) is the paper's
    reproduction plant (no actuator limits, no cargo, offline only): the zoo flies it as
    ``plants/paper_sitl.yaml`` (the same vehicle with actuator limits, for the SITL) with
    the mission's 8 N, a hover throttle that matches, and the zoo's +30 % mass step 25 s
    after lift-off."""
    if name != "paper":
        return ROOT / "plants" / f"{name}.yaml"
    import yaml

    d = yaml.safe_load((ROOT / "plants" / "paper_sitl.yaml").read_text())
    d["events"] = [{"after_takeoff_s": 25.0, "mass_kg": 1.3 * d["mass_kg"]}]
    d["actuators"]["thrust_max_n"] = 8.0  # what the zoo's paper mission states
    d["autopilot"]["hover_mass_kg"] = d["mass_kg"]  # MPC_THR_HOVER as PX4 would learn it
    f = Path("/tmp/zoo_paper_plant.yaml")
    f.write_text(yaml.safe_dump(d))
    return f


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
    pc = load_plant(plant_file(name))
    r0 = from_config(m.trajectory).update(0.0)
    s0 = make_state(r0.pos_ned_m, r0.vel_ned_m_s, euler_to_rot(0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    pc = replace(pc, params=replace(pc.params, ground=False), initial_state=s0)
    s = simulate(m, pc).summary
    row.update(exit=s["exit_reason"], ss_mean_err_m=s["ss_mean_err_m"],
               clip=s.get("rate_clip_share"), m_hat=s["m_hat_final_kg"],
               m_true=s["m_true_final_kg"], tilt_rms_deg=s["tilt_rms_deg"])
    return row


def fly_lockstep(name: str, output: str, out_dir: Path) -> dict[str, object]:
    """The whole flight through the MAVLink SITL in lockstep: the summary's verdict and
    steady error, the clip share, m_hat against the truth log."""
    import json

    import yaml

    from offboard_lab.demo import fly_against_sitl, score

    doc = yaml.safe_load((ROOT / "missions" / f"{name}.yaml").read_text())
    doc["controller"]["output"] = output
    out_dir.mkdir(parents=True, exist_ok=True)
    mf = out_dir / "mission.yaml"
    mf.write_text(yaml.safe_dump(doc))
    code, _ = fly_against_sitl(load_mission(mf), plant_file(name), out_dir, autopilot="px4",
                               max_wall_s=240.0)
    s = json.loads((out_dir / "summary.json").read_text())
    sc = score(out_dir)
    return {"code": code, "exit": s["exit_reason"].split(":")[0],
            "ss_mean_err_m": s.get("ss_mean_err_m"), "clip": s.get("rate_clip_share"),
            "m_hat_rel_err": sc.get("m_hat_rel_err")}


def main() -> int:
    import tempfile

    lockstep = "--offline-only" not in sys.argv[1:]
    print("| vehicle | output | delta m/s | pre-flight | steady mean error | clip share | "
          "m_hat / truth after +30 % | tilt RMS | verdict | lockstep SITL: error, clip, "
          "m_hat error, verdict |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    tmp = Path(tempfile.mkdtemp(prefix="zoo_"))
    for name in ZOO:
        for out in ("rate", "torque"):
            r = fly(name, out)
            if "exit" not in r:
                print(f"| {name} | {out} | {r['delta']:.3g} | {r['preflight']} | - | - | - | - "
                      f"| refused | - |")
                continue
            clip = "-" if r["clip"] is None else f"{100 * r['clip']:.2f} %"
            err = abs(r["m_hat"] / r["m_true"] - 1)  # type: ignore[operator]
            ls = "not flown"
            if lockstep:
                k = fly_lockstep(name, out, tmp / f"{name}_{out}")
                kc = "-" if k["clip"] is None else f"{100 * k['clip']:.2f} %"  # type: ignore[operator]
                me = k["m_hat_rel_err"]
                mt = "-" if me is None else f"{100 * abs(me):.1f} %"  # type: ignore[arg-type]
                e = k["ss_mean_err_m"]
                et = "-" if e is None else f"{e:.4f} m"
                ls = f"{et}, {kc}, {mt}, {k['exit']}"
            print(f"| {name} | {out} | {r['delta']:.3g} | ok | {r['ss_mean_err_m']:.4f} m | "
                  f"{clip} | {r['m_hat']:.4g} / {r['m_true']:.4g} kg ({100 * err:.1f} %) | "
                  f"{r['tilt_rms_deg']:.2f} deg | {r['exit']} | {ls} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
