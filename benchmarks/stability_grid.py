"""Validate the pre-flight stability check against simulation on a grid of cases.

For each (vehicle, actuator lag, rate loop, latency, delta, output) case the linearised
loop (offboard.design.linear, at the true mass, hover and the path's peak acceleration)
predicts stable / unstable; the offline simulator (sitl.offline, RK4 at 1 kHz, the
emulated autopilot's rate loop, the lag actuators, a command delay) flies a 1 m circle at
0.4 m/s for ``--duration`` s. "Flew" means: completed, steady max error under 0.2 m, tilt
RMS under 10 deg, the rate command at the clip less than 1 % of the time (a limit cycle
the clip hides does not count as flying).

    python benchmarks/stability_grid.py --out docs/stability-grid.md [--quick]

Prints and writes the agreement table. By hand, not in the suite (the test suite runs a
small grid: tests/test_design.py).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

VEHICLES = {  # name: (mass kg, inertia kg m^2, the autopilot's rate loops tried)
    "paper 0.2 kg": (0.2, (6.5e-4, 6.5e-4, 1.3e-3)),
    "crazyflie 30 g": (0.030, (1.43e-5, 1.43e-5, 2.89e-5)),
    "f450 1.5 kg": (1.5, (0.03, 0.03, 0.05)),
}
LAGS = (0.005, 0.02, 0.05, 0.072)
RATE_LOOPS = {"P 200": (200.0, 0.0, 0.0), "PID 40/100/0.7": (40.0, 100.0, 0.7),
              "P 25": (25.0, 0.0, 0.0)}
LATENCIES = (0.0, 0.02)
DELTAS = (0.1, 0.3, 0.8, 1.6)
RATE_HZ = 250.0


def cases(quick: bool) -> list[dict[str, Any]]:
    out = []
    lags = (0.02, 0.072) if quick else LAGS
    rls = dict(list(RATE_LOOPS.items())[:2]) if quick else RATE_LOOPS
    deltas = (0.3, 1.6) if quick else DELTAS
    for (vn, (m, j)), lag, (rn, pid), lat, d in itertools.product(
            VEHICLES.items(), lags, rls.items(), LATENCIES, deltas):
        out.append({"vehicle": vn, "mass_kg": m, "j": j, "lag_s": lag, "rate_loop": rn,
                    "pid": pid, "latency_s": lat, "delta": d, "output": "rate"})
    # torque output: no rate loop
    for (vn, (m, j)), lag, lat, d in itertools.product(VEHICLES.items(), lags, LATENCIES,
                                                       deltas):
        out.append({"vehicle": vn, "mass_kg": m, "j": j, "lag_s": lag, "rate_loop": "-",
                    "pid": (200.0, 0.0, 0.0), "latency_s": lat, "delta": d,
                    "output": "torque"})
    return out


def _params(c: dict[str, Any]) -> Any:
    from offboard.control.backstepping import ControllerParams
    from offboard.design.gains import InnerLoop, gains_for_delta

    m = c["mass_kg"]
    base = ControllerParams(output=c["output"], m_min_kg=0.5 * m, m_max_kg=1.5 * m,
                            m_hat0_kg=m, j_nominal_kg_m2=c["j"], j_hat0_kg_m2=c["j"],
                            yaw_mode="hold", eps_delta=0.03 / (1.5 * m))
    inner = InnerLoop(RATE_HZ, c["lag_s"], c["pid"], c["latency_s"])
    p = gains_for_delta(base, c["delta"], inner, m, 0.5, c["j"], 10.0, None, None, 9.8)[0]
    return replace(p, tau_ff_s=0.0)


def predict(c: dict[str, Any]) -> bool:
    from offboard.design.linear import LoopModel, linearize

    p = _params(c)
    for acc in ((0.0, 0.0, 0.0), (0.16, 0.0, 0.0)):
        lm = LoopModel(mass_kg=c["mass_kg"], j_kg_m2=c["j"], rate_hz=RATE_HZ,
                       actuator_tau_s=c["lag_s"], rate_kp=c["pid"][0], rate_ki=c["pid"][1],
                       rate_kd=c["pid"][2], latency_s=c["latency_s"], acc_ned_m_s2=acc)
        if not linearize(p, lm).stable:
            return False
    return True


def simulate(c: dict[str, Any], duration_s: float) -> dict[str, Any]:
    from offboard.config import load_mission
    from offboard.geometry import euler_to_rot
    from offboard.trajectory import from_config
    from sitl.dynamics import make_state
    from sitl.offline import simulate as sim
    from sitl.plantconfig import load_plant
    from sitl.rate_loop import RateLoopParams

    root = Path(__file__).resolve().parent.parent / "configs"
    p = _params(c)
    traj = {"type": "circle", "center_ned_m": (0.0, 0.0, -1.0), "radius_m": 1.0,
            "omega_rad_s": 0.4, "phase_rad": 0.0}
    mis = replace(load_mission(root / "missions" / "demo.yaml"), controller=p,
                  trajectory=traj, duration_s=duration_s, rate_hz=RATE_HZ)
    pc = load_plant(root / "plants" / "demo.yaml")
    r0 = from_config(traj).update(0.0)
    pp = replace(pc.params, mass_kg=c["mass_kg"], j_kg_m2=c["j"], b_v_m_s2=(0.0, 0.0, 0.0),
                 motor_tau_s=c["lag_s"], thrust_max_n=math.inf, thrust_min_n=0.0,
                 torque_max_nm=(math.inf,) * 3, ground=False, events=())
    kp, ki, kd = c["pid"]
    rl = RateLoopParams(kp=(kp, kp, kp), ki=(ki, ki, ki), kd=(kd, kd, 0.0),
                        ff=(0.0, 0.0, 0.0), int_lim=(10.0, 10.0, 5.0), j_ap_kg_m2=c["j"])
    s0 = make_state(r0.pos_ned_m, r0.vel_ned_m_s, euler_to_rot(0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    ctrl = _Delayed(p, int(round(c["latency_s"] * RATE_HZ)))
    try:
        s = sim(mis, replace(pc, params=pp, initial_state=s0, rate_loop=rl),
                controller=ctrl).summary  # type: ignore[arg-type]
    except (ZeroDivisionError, OverflowError, ValueError):  # the plant itself blew up
        return {"flew": False, "exit": "diverged", "ss_max_err_m": None,
                "tilt_rms_deg": None, "clip": 0.0}
    clip = s.get("rate_clip_share") or 0.0
    flew = (s["exit_reason"] == "completed" and (s.get("ss_max_err_m") or 1e9) < 0.2
            and (s.get("tilt_rms_deg") or 1e9) < 10.0 and clip < 0.01)
    return {"flew": flew, "exit": s["exit_reason"], "ss_max_err_m": s.get("ss_max_err_m"),
            "tilt_rms_deg": s.get("tilt_rms_deg"), "clip": clip}


class _Delayed:
    """The controller behind a link: its command reaches the autopilot ``n`` ticks late
    (before the autopilot's rate loop, as a link delays a setpoint)."""

    def __init__(self, p: Any, n: int) -> None:
        from collections import deque

        from offboard.control.backstepping import BacksteppingController

        self.inner = BacksteppingController(p)
        self.params = p
        self.n = n
        self.queue: Any = deque()

    def step(self, st: Any, ref: Any, dt: float, adapt: bool = True) -> Any:
        cmd, status = self.inner.step(st, ref, dt, adapt)
        if self.n == 0:
            return cmd, status
        if not self.queue:
            self.queue.extend([cmd] * self.n)
        self.queue.append(cmd)
        return self.queue.popleft(), status


def run_case(args: tuple[dict[str, Any], float]) -> dict[str, Any]:
    c, dur = args
    t = time.perf_counter()
    pred = predict(c)
    t_pred = time.perf_counter() - t
    out = simulate(c, dur)
    return {**c, "predicted_stable": pred, **out, "t_predict_s": t_pred}


def table(rows: list[dict[str, Any]]) -> str:
    n = len(rows)
    agree = sum(r["predicted_stable"] == r["flew"] for r in rows)
    ps_fail = [r for r in rows if r["predicted_stable"] and not r["flew"]]
    pu_fly = [r for r in rows if not r["predicted_stable"] and r["flew"]]
    div_after_pass = [r for r in ps_fail if r["exit"] == "diverged"]
    lines = [f"{n} cases: predicted verdict agrees with the simulation in {agree} "
             f"({100.0 * agree / n:.1f} %).", "",
             "| | flew | did not fly |", "|---|---|---|",
             f"| predicted stable | {sum(r['predicted_stable'] and r['flew'] for r in rows)} | "
             f"{len(ps_fail)} (diverged: {len(div_after_pass)}) |",
             f"| predicted unstable | {len(pu_fly)} | "
             f"{sum((not r['predicted_stable']) and (not r['flew']) for r in rows)} |", ""]
    if ps_fail or pu_fly:
        lines += ["Disagreements:", "",
                  "| vehicle | output | lag s | rate loop | latency s | delta | predicted | "
                  "exit | ss max m | tilt rms deg | clip |", "|" + "---|" * 11]
        for r in ps_fail + pu_fly:
            lines.append(
                f"| {r['vehicle']} | {r['output']} | {r['lag_s']:g} | {r['rate_loop']} | "
                f"{r['latency_s']:g} | {r['delta']:g} | "
                f"{'stable' if r['predicted_stable'] else 'unstable'} | {r['exit']} | "
                f"{_f(r['ss_max_err_m'])} | {_f(r['tilt_rms_deg'])} | {r['clip']:.3f} |")
    return "\n".join(lines)


def _f(x: Any) -> str:
    return "-" if x is None else f"{x:.3g}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    cs = cases(a.quick)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(run_case, [(c, a.duration) for c in cs], chunksize=4))
    text = table(rows)
    wall = time.perf_counter() - t0
    text += (f"\n\nGrid: vehicles {', '.join(VEHICLES)}; lags {LAGS} s; rate loops "
             f"{', '.join(RATE_LOOPS)} (rate output); latency {LATENCIES} s (whole ticks of "
             f"setpoint delay); delta {DELTAS} "
             f"m/s; {RATE_HZ:g} Hz; {a.duration:g} s flights; wall {wall:.0f} s with "
             f"{a.jobs} workers; mean prediction time "
             f"{sum(r['t_predict_s'] for r in rows) / len(rows):.3f} s per case.")
    print(text)
    if a.out:
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
