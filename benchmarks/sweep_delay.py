"""Rate output over a delayed link, offline (run by hand): the numbers of docs/faults.md, "Delay".

    python benchmarks/sweep_delay.py [--duration S] [--workers N] SETUP_JSON ...

Each SETUP_JSON is a dict of :func:`fly` keywords, for example
``'{"horizon_s": 0.05}'`` or ``'{"delay_ms": 0, "jitter_ms": 0}'``. The flight: the demo
mission's controller on the paper's cargo plant (mass 0.2 -> 0.25 -> 0.30 kg at 20 / 40 s)
with the demo's rate loop (40/100/0.7) and 20 ms motor lag, started on the path, 250 Hz.
The link: a state published at ``t`` reaches the controller after ``d_up`` and its setpoint
acts from ``t + d_up + d_down``, each ``delay_ms +- jitter_ms`` (uniform, seeded) and kept
in order as ``offboard netem`` keeps it. With ``horizon_s`` > 0 the controller is evaluated
at the state :class:`offboard.control.predictor.LatencyPredictor` predicts that far ahead.
Printed per setup: steady error (mean / max over the last 10 s), worst error after each
mass step, max tilt after 3 s, rate-command chatter (rms tick-to-tick change, last 10 s)
and the final m_hat.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard.config import load_mission  # noqa: E402
from offboard.control.backstepping import BacksteppingController  # noqa: E402
from offboard.control.predictor import LatencyPredictor  # noqa: E402
from offboard.trajectory import from_config  # noqa: E402
from sitl.dynamics import Plant, make_state  # noqa: E402
from sitl.plantconfig import load_plant  # noqa: E402
from sitl.rate_loop import RateLoop  # noqa: E402


def fly(delta: float = 0.2, tau_ff: float = 0.04, clip: float | None = 2.0,
        delay_ms: float = 20.0, jitter_ms: float = 10.0, seed: int = 3,
        duration: float = 60.0, horizon_s: float = 0.0, lag_s: float = 0.02,
        rate_hz: float = 250.0) -> dict[str, Any]:
    """One offline flight over the delayed link; its metrics."""
    m0 = load_mission(ROOT / "configs/missions/demo.yaml")
    p0 = load_plant(ROOT / "configs/plants/paper_cargo.yaml")
    demo = load_plant(ROOT / "configs/plants/demo.yaml")
    c = replace(m0.controller, delta=delta, tau_ff_s=tau_ff, rate_clip_rad_s=clip)
    mission = replace(m0, controller=c, rate_hz=rate_hz)
    traj = from_config(mission.trajectory)
    ref0 = traj.update(0.0)
    plant_cfg = replace(p0, params=replace(p0.params, motor_tau_s=lag_s),
                        rate_loop=demo.rate_loop,
                        initial_state=make_state(ref0.pos_ned_m, ref0.vel_ned_m_s))
    ctrl = BacksteppingController(mission.controller)
    plant = Plant(plant_cfg.params, s=plant_cfg.initial_state)
    rate = RateLoop(plant_cfg.rate_loop)
    pred = LatencyPredictor(c.g_m_s2, rate_tau_s=tau_ff)
    rng = random.Random(seed)
    dt_p = 1.0 / plant_cfg.physics_rate_hz
    period = 1.0 / rate_hz
    n_p = int(round(period / dt_p))
    states: list[tuple[float, Any]] = []  # (arrival time at the app, state)
    cmds: list[tuple[float, Any]] = []  # (time it acts, setpoint)
    last_up = last_dn = -1.0
    cur = None
    errs: list[tuple[float, float]] = []
    chatter: list[tuple[float, float]] = []
    tilts: list[float] = []
    prev_w = None
    m_hat = math.nan

    def link_delay() -> float:
        return max(0.0, (delay_ms + rng.uniform(-jitter_ms, jitter_ms)) * 1e-3)

    for i in range(int(round(duration / dt_p))):
        t = plant.t_s
        if i % n_p == 0:
            last_up = max(t + link_delay(), last_up)  # order kept
            states.append((last_up, plant.vehicle_state()))
        while states and states[0][0] <= t + 1e-12:
            _, st = states.pop(0)
            ref = traj.update(st.t_s)
            if horizon_s > 0.0:
                e = ctrl.est
                mh = min(max(1.0 / e[0], c.m_min_kg), c.m_max_kg)
                sp = pred.predict(st, horizon_s, mh, (e[1], e[2], e[3]))
                cmd, status = ctrl.step(sp, traj.update(sp.t_s), period)
            else:
                cmd, status = ctrl.step(st, ref, period)
            pred.record(st.t_s, cmd.thrust_n, cmd.omega_frd_rad_s)
            last_dn = max(t + link_delay(), last_dn)
            cmds.append((last_dn, cmd))
            p, q = st.pos_ned_m, ref.pos_ned_m
            err = math.dist(p, q)
            errs.append((st.t_s, err))
            m_hat = status.m_hat_kg
            w = cmd.omega_frd_rad_s
            if prev_w is not None:
                chatter.append((st.t_s, sum((x - y) ** 2 for x, y in zip(w, prev_w))))
            prev_w = w
            if not math.isfinite(err) or err > 50.0:
                return {"diverged_at_s": st.t_s}
        while cmds and cmds[0][0] <= t + 1e-12:
            cur = cmds.pop(0)[1]
        s = plant.s
        if t >= 3.0:
            tilts.append(math.degrees(math.acos(max(-1.0, min(1.0, s[14])))))
        thrust, w_sp = (0.2 * c.g_m_s2, (0.0, 0.0, 0.0)) if cur is None else cur
        plant.step(thrust, rate.update((s[15], s[16], s[17]), w_sp, dt_p), dt_p)

    def worst(a: float, b: float) -> float | None:
        e = [x for tt, x in errs if a <= tt < b]
        return max(e) if e else None

    tail = [x for tt, x in errs if tt >= duration - 10.0]
    ch = [x for tt, x in chatter if tt >= duration - 10.0]
    return {"ss_mean_m": sum(tail) / len(tail), "ss_max_m": max(tail),
            "after_0.25kg_m": worst(21.0, 40.0), "after_0.30kg_m": worst(41.0, 60.0),
            "max_tilt_deg": max(tilts), "chatter_rad_s": math.sqrt(sum(ch) / len(ch)),
            "m_hat_kg": m_hat}


def _job(kw: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    return kw, fly(**kw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("setups", nargs="*", default=['{"horizon_s": 0.0}', '{"horizon_s": 0.05}'])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    jobs = []
    for text in a.setups:
        kw = json.loads(text)
        kw.setdefault("duration", a.duration)
        jobs.append(kw)
    with Pool(max(1, a.workers)) as pool:
        for kw, r in pool.imap(_job, jobs):
            print(json.dumps({"setup": kw, **{k: (round(v, 4) if isinstance(v, float) else v)
                                              for k, v in r.items()}}), flush=True)


if __name__ == "__main__":
    main()
