"""What the rate output needs through a PX4-like rate loop with motor lag (run by hand; not a test).

    python benchmarks/sweep_rate_output.py [--quick] [--json] [--out FILE] [--workers N]
                                           [--sections abc]

Offline flights (``sitl.offline.simulate``, RK4 physics at 1 kHz) of the paper's missions:

a. Sampling limit: torque output, ideal actuators, case i, controller at 100/250/500 Hz. The
   smallest stable ``delta`` by bisection, compared with ``0.69 g / f_c``
   (``docs/controller.md``, "Sampled controller, actuators and the rate output").
b. Rate output at 250 Hz through the emulated autopilot's rate loop with a 20 ms motor lag:
   rate-loop gains x ``tau_ff`` x clip x ``delta`` on case i (b1), then steady error on case i
   and the cargo criterion, with and without ``bias_compensation`` (b2).
c. The recommended default set: full 60 s flights of case i, case ii and cargo at 250 Hz, and
   its robustness (motor lag, ``m_hat(0)``, controller rate, ablations), and the ``delta_min``
   of a few rate-loop candidates.

Verdicts (both are reported):

* ``loose``: ``exit_reason == 'completed'`` and ``ss_max_err_m < 0.5`` (last 10 s).
* ``clean``: loose, and no oscillation the position error cannot see. Rate output: the rate
  command changes by less than 0.01 rad/s RMS from tick to tick over the last 10 s and never
  sits on its clip there. Torque output: body rates stay below 20 rad/s over the whole flight.
  A rate command clipped at 2 rad/s can hide a bang-bang limit cycle (rate command on the
  clip, 7-12 Hz) behind a centimetre-level position error; ``loose`` calls that stable.

Cargo criterion (the demo's): clean, max error < 0.1 m in [20, 40) s and in [40, 60] s, and
``|m_hat(60 s) / m_true - 1| < 5 %``.

Wall time on the 2-core machine: about 10 min in full mode (593 s measured, idle machine), about
2 min with ``--quick`` (100-137 s).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard.config import load_mission  # noqa: E402
from offboard.trajectory import from_config  # noqa: E402
from sitl.dynamics import make_state  # noqa: E402
from sitl.offline import simulate  # noqa: E402
from sitl.plantconfig import load_plant  # noqa: E402

MISSION_FILES = {"i": "paper_case_i.yaml", "ii": "paper_case_ii.yaml",
                 "cargo": "paper_cargo.yaml"}
PLANT_FILES = {"i": "paper.yaml", "ii": "paper.yaml", "cargo": "paper_cargo.yaml"}
G = 9.8
CHATTER_MAX = 0.01      # rad/s RMS tick-to-tick change of the rate command
TUMBLE_RATE = 20.0      # rad/s; torque-output flights above it tumbled
CARGO_ERR_MAX = 0.1     # m, after each mass step
CARGO_MHAT_REL = 0.05
LATE_CHECK_CHATTER = 0.2  # b1 cells below it are flown again for 60 s

# The recommended default for the demo (section c), chosen from sections b and c.
RECOMMENDED = {"kp": 40.0, "ki": 100.0, "kd": 0.7, "tau_ff": 0.04, "clip": 2.0, "delta": 0.2,
               "bias": True}
# Rate-loop candidates compared by their delta_min (kp, ki, kd, tau_ff); the first is the
# plant's default rate loop with the feed-forward of docs/controller.md ("Rate output").
CANDIDATES = ((60.0, 100.0, 0.0, 0.03), (40.0, 100.0, 0.5, 0.03), (40.0, 100.0, 0.5, 0.04),
              (40.0, 100.0, 0.7, 0.04), (40.0, 100.0, 0.8, 0.04))


@dataclass(frozen=True)
class Setup:
    """One offline flight. Rate-loop gains apply to roll and pitch (yaw keeps the plant's)."""

    mission: str = "i"             # i | ii | cargo
    rate_hz: float = 250.0
    delta: float = 0.05
    output: str = "rate"
    tau_ff: float = 0.0
    clip: float | None = None
    bias: bool = False
    lag_s: float = 0.02
    kp: float = 60.0
    ki: float = 100.0
    kd: float = 0.0
    m_hat0: float | None = None
    duration_s: float | None = None  # None: the mission's 60 s
    on_path: bool = False          # start at rest on the reference instead of the origin


_CACHE: dict[str, Any] = {}


def _configs(key: str) -> tuple[Any, Any]:
    if key not in _CACHE:
        _CACHE[key] = (load_mission(ROOT / "configs/missions" / MISSION_FILES[key]),
                       load_plant(ROOT / "configs/plants" / PLANT_FILES[key]))
    return _CACHE[key]


def build(s: Setup) -> tuple[Any, Any]:
    """The Mission and PlantConfig of a setup (frozen dataclasses, replaced field by field)."""
    mission, plant = _configs(s.mission)
    c = replace(mission.controller, delta=s.delta, output=s.output, tau_ff_s=s.tau_ff,
                rate_clip_rad_s=s.clip, bias_compensation=s.bias)
    if s.m_hat0 is not None:
        c = replace(c, m_hat0_kg=s.m_hat0)
    mission = replace(mission, rate_hz=s.rate_hz, controller=c)
    rl = plant.rate_loop
    rl = replace(rl, kp=(s.kp, s.kp, rl.kp[2]), ki=(s.ki, s.ki, rl.ki[2]),
                 kd=(s.kd, s.kd, rl.kd[2]))
    plant = replace(plant, params=replace(plant.params, motor_tau_s=s.lag_s), rate_loop=rl)
    if s.on_path:
        ref = from_config(mission.trajectory).update(0.0)
        plant = replace(plant, initial_state=make_state(ref.pos_ned_m, ref.vel_ned_m_s))
    return mission, plant


def _window(c: dict[str, list[float]], key: str, a: float, b: float) -> list[float]:
    return [x for t, x in zip(c["t_s"], c[key]) if a <= t < b]


def fly(s: Setup) -> dict[str, Any]:
    """Fly one setup; return the summary numbers and the oscillation metrics (picklable)."""
    mission, plant = build(s)
    rec = simulate(mission, plant, duration_s=s.duration_s)
    sm, c = rec.summary, rec.columns
    t = c["t_s"]
    t_end = t[-1]
    out: dict[str, Any] = {
        "setup": asdict(s), "exit": sm["exit_reason"], "t_end_s": t_end,
        "ss_max_err_m": sm["ss_max_err_m"], "ss_mean_err_m": sm["ss_mean_err_m"],
        "max_err_m": sm["max_err_m"], "m_hat_end_kg": sm["m_hat_final_kg"],
        "m_true_end_kg": sm["m_true_final_kg"], "max_thrust_n": sm["max_thrust_n"],
        "wall_s": sm["wall_s"],
    }
    finite = [abs(x) for x in c["p_rad_s"] + c["q_rad_s"] if math.isfinite(x)]
    out["w_max_rad_s"] = max(finite) if finite else math.inf
    # oscillation metrics over the steady window (last 10 s of a completed flight)
    a = t_end - 10.0
    if s.output == "rate":
        u, v = _window(c, "wx_cmd_rad_s", a, math.inf), _window(c, "wy_cmd_rad_s", a, math.inf)
    else:
        u, v = _window(c, "p_rad_s", a, math.inf), _window(c, "q_rad_s", a, math.inf)
    if sm["exit_reason"] == "completed" and len(u) > 2:
        d2 = [(u[k + 1] - u[k]) ** 2 + (v[k + 1] - v[k]) ** 2 for k in range(len(u) - 1)]
        out["chatter_rad_s"] = math.sqrt(sum(d2) / len(d2))
        clipped = 0
        if s.output == "rate" and s.clip is not None:
            lim = s.clip - 1e-9
            clipped = sum(1 for x, y in zip(u, v) if abs(x) >= lim or abs(y) >= lim)
        out["clip_frac"] = clipped / len(u)
        mu = sum(u) / len(u)
        crossings = sum(1 for k in range(len(u) - 1) if (u[k] - mu) * (u[k + 1] - mu) < 0)
        out["osc_hz"] = crossings / 2.0 / (t_end - a)
        out["w_rms_rad_s"] = math.sqrt(sum(x * x + y * y for x, y in zip(u, v)) / len(u))
    else:
        out.update(chatter_rad_s=math.inf, clip_frac=1.0, osc_hz=math.nan, w_rms_rad_s=math.inf)
    if s.mission == "cargo" and sm["exit_reason"] == "completed" and t_end >= 59.0:
        out["err_max_20_40_m"] = max(_window(c, "err_m", 20.0, 40.0))
        out["err_max_40_60_m"] = max(_window(c, "err_m", 40.0, math.inf))
        out["err_max_10_20_m"] = max(_window(c, "err_m", 10.0, 20.0))
        out["m_hat_at_20_kg"] = _window(c, "m_hat_kg", 0.0, 20.0)[-1]
        out["m_hat_at_40_kg"] = _window(c, "m_hat_kg", 0.0, 40.0)[-1]
    out["loose"] = loose(out)
    out["clean"] = clean(out)
    if s.mission == "cargo":
        out["cargo_pass"] = cargo_pass(out)
    return out


def loose(r: dict[str, Any]) -> bool:
    """The brief's verdict: completed and steady max error below 0.5 m."""
    return r["exit"] == "completed" and r["ss_max_err_m"] < 0.5


def clean(r: dict[str, Any]) -> bool:
    """Loose and free of the oscillations the position error does not show."""
    if not loose(r):
        return False
    if r["setup"]["output"] == "torque":
        return r["w_max_rad_s"] < TUMBLE_RATE
    return r["chatter_rad_s"] < CHATTER_MAX and r["clip_frac"] == 0.0


def cargo_pass(r: dict[str, Any]) -> bool:
    """The demo's criterion on the cargo flight."""
    if not r.get("clean") or "err_max_20_40_m" not in r:
        return False
    rel = abs(r["m_hat_end_kg"] / r["m_true_end_kg"] - 1.0)
    return (r["err_max_20_40_m"] < CARGO_ERR_MAX and r["err_max_40_60_m"] < CARGO_ERR_MAX
            and rel < CARGO_MHAT_REL)


# ---------------------------------------------------------------------------------------
# tasks (each runs in one worker process)
# ---------------------------------------------------------------------------------------

def bisect_task(args: tuple[Setup, str, float, float, float]) -> dict[str, Any]:
    """Smallest stable delta in [lo, hi] by bisection on the verdict ``kind``."""
    base, kind, lo, hi, rel_tol = args
    ok = clean if kind == "clean" else loose
    pts: list[tuple[float, bool]] = []

    def test(d: float) -> bool:
        r = fly(replace(base, delta=d))
        pts.append((d, ok(r)))
        return pts[-1][1]

    out: dict[str, Any] = {"setup": asdict(base), "kind": kind, "lo": lo, "hi": hi}
    if not test(hi):
        out.update(delta_min=None, note=f"unstable at the top of the bracket {hi:g}")
    elif test(lo):
        out.update(delta_min=lo, note=f"stable at the bottom of the bracket {lo:g}")
    else:
        while hi - lo > rel_tol * hi:
            mid = 0.5 * (lo + hi)
            if test(mid):
                hi = mid
            else:
                lo = mid
        out.update(delta_min=hi, note="")
    out["points"] = pts
    return out


def scan_task(args: tuple[Setup, tuple[float, ...], int]) -> list[dict[str, Any]]:
    """Descending delta scan of one setup; stops after ``stop_after`` non-clean results."""
    base, deltas, stop_after = args
    out, bad = [], 0
    for d in sorted(deltas, reverse=True):
        if stop_after and bad >= stop_after:
            out.append({"setup": asdict(replace(base, delta=d)), "skipped": True})
            continue
        r = fly(replace(base, delta=d))
        out.append(r)
        bad = 0 if r["clean"] else bad + 1
    return out


def fly_task(args: tuple[str, Setup]) -> tuple[str, dict[str, Any]]:
    tag, s = args
    return tag, fly(s)


# ---------------------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------------------

def fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if math.isinf(x) or math.isnan(x):
            return str(x)
        return f"{x:.{nd}f}"
    return str(x)


def table(head: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def cell(r: dict[str, Any]) -> str:
    """C err: clean (err = case-i steady max error); S chat: still ringing at 20 s but clean
    in a 60 s flight; L chat: loose only (limit cycle, chatter in rad/s); X: fails the loose
    verdict; . : not flown (below two failures)."""
    if r.get("skipped"):
        return "."
    if r["clean"]:
        return f"C {r['ss_max_err_m']:.3f}"
    if r["loose"]:
        late = r.get("late")
        tag = "S" if late is not None and late["clean"] else "L"
        return f"{tag} {r['chatter_rad_s']:.2f}"
    return "X"


def cargo_row(tag: str, r: dict[str, Any]) -> list[Any]:
    osc = fmt(r["chatter_rad_s"])
    if not r["clean"] and math.isfinite(r["chatter_rad_s"]):
        osc += f" ({r['osc_hz']:.0f} Hz, rms rate {r['w_rms_rad_s']:.2f})"
    if "err_max_20_40_m" not in r:
        return [tag, r["exit"], "-", "-", "-", "-", osc, "no"]
    rel = 100.0 * (r["m_hat_end_kg"] / r["m_true_end_kg"] - 1.0)
    return [tag, "clean" if r["clean"] else ("LIMIT CYCLE" if r["loose"] else "fail"),
            fmt(r["err_max_10_20_m"]), fmt(r["err_max_20_40_m"]), fmt(r["err_max_40_60_m"]),
            f"{r['m_hat_end_kg']:.4f} ({rel:+.1f}%)", osc,
            "PASS" if r["cargo_pass"] else "no"]


CARGO_HEAD = ["setup", "verdict", "err max 10-20 s", "err max 20-40 s", "err max 40-60 s",
              "m_hat(60 s) kg", "chatter rad/s", "cargo criterion"]


# ---------------------------------------------------------------------------------------
# sections
# ---------------------------------------------------------------------------------------

def section_a(pool: Any, quick: bool, log: list[str]) -> dict[str, Any]:
    rates = (100.0, 250.0, 500.0)
    tol = 0.02 if quick else 0.005
    tasks = []
    for f in rates:
        dm = 0.69 * G / f
        base = Setup(mission="i", rate_hz=f, output="torque", lag_s=0.0, duration_s=20.0)
        tasks.append((base, "loose", 0.5 * dm, 2.0 * dm, tol))
        tasks.append((base, "clean", 0.5 * dm, 2.0 * dm, tol))
        tasks.append((replace(base, on_path=True), "loose", 0.5 * dm, 2.0 * dm, tol))
    bis = list(pool.imap(bisect_task, tasks))
    factors = (0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05) if not quick else (0.8, 0.9, 1.0)
    scan_setups = [("scan", replace(Setup(mission="i", rate_hz=f, output="torque", lag_s=0.0,
                                          duration_s=20.0), delta=k * 0.69 * G / f))
                   for f in rates for k in factors]
    scans = [r for _, r in pool.imap(fly_task, scan_setups)]
    rows = []
    for i, f in enumerate(rates):
        dm = 0.69 * G / f
        b_l, b_c, b_p = bis[3 * i], bis[3 * i + 1], bis[3 * i + 2]
        rows.append([f"{f:g} Hz", f"{dm:.4f}", fmt(b_l["delta_min"], 4), fmt(b_c["delta_min"], 4),
                     fmt(b_p["delta_min"], 4),
                     fmt(b_c["delta_min"] / dm if b_c["delta_min"] else None, 2)])
    log.append("### a. Sampling limit (torque output, ideal actuators, case i, 20 s flights)\n")
    log.append(table(["f_c", "0.69 g/f_c", "delta_min loose (from origin)",
                      "delta_min clean (from origin)", "delta_min loose (start on path)",
                      "clean / formula"], rows))
    srows = []
    for i, f in enumerate(rates):
        row: list[Any] = [f"{f:g} Hz"]
        for j, _k in enumerate(factors):
            r = scans[i * len(factors) + j]
            tag = "C" if r["clean"] else ("L" if r["loose"] else "X")
            row.append(f"{tag} {r['max_err_m']:.1f} m / {r['w_max_rad_s']:.0f}")
        srows.append(row)
    log.append("\nScan around the formula (C clean, L loose only, X fails; then the flight's "
               "max error and max body rate in rad/s):\n")
    log.append(table(["f_c"] + [f"{k:g} x formula" for k in factors], srows))
    return {"bisections": bis, "scan": scans, "factors": factors}


def b1_grid(quick: bool) -> tuple[list[tuple[float, float, float]], tuple[float, ...],
                                  tuple[float | None, ...], tuple[float, ...]]:
    if quick:
        gains = [(20.0, 100.0, 0.0), (60.0, 100.0, 0.0), (40.0, 100.0, 0.5)]
        return gains, (0.0, 0.02, 0.03), (None, 2.0), (0.05, 0.1, 0.2, 0.3, 0.5)
    gains = [(kp, ki, kd) for kd in (0.0, 0.5) for kp in (20.0, 40.0, 60.0)
             for ki in (50.0, 100.0, 200.0)]
    return gains, (0.0, 0.01, 0.02, 0.03, 0.05), (None, 2.0), (0.05, 0.1, 0.15, 0.2, 0.3, 0.5)


def section_b(pool: Any, quick: bool, log: list[str]) -> dict[str, Any]:
    gains, ffs, clips, deltas = b1_grid(quick)
    rows_setup = [Setup(mission="i", kp=kp, ki=ki, kd=kd, tau_ff=ff, clip=cl, lag_s=0.02,
                        duration_s=20.0)
                  for (kp, ki, kd) in gains for ff in ffs for cl in clips]
    scans = list(pool.imap(scan_task, [(s, deltas, 2) for s in rows_setup]))
    # small chatter at 20 s may be a lightly damped transient rather than a limit cycle:
    # fly those cells again for 60 s
    slow = [(f"{i}|{j}", replace(Setup(**r["setup"]), duration_s=60.0))
            for i, sc in enumerate(scans) for j, r in enumerate(sc)
            if not r.get("skipped") and r["loose"] and not r["clean"]
            and r["chatter_rad_s"] < LATE_CHECK_CHATTER]
    for key, late in pool.imap(fly_task, slow):
        i, j = (int(x) for x in key.split("|"))
        scans[i][j]["late"] = late
    log.append("\n### b1. Rate output, 250 Hz, motor lag 20 ms, case i 20 s flights, no bias "
               "compensation\n")
    log.append("Cell: `C err` clean (err = steady max error, m); `L chat` passes the loose "
               "verdict but oscillates (chatter = RMS tick-to-tick change of the rate command, "
               "rad/s, over 10-20 s); `S chat` oscillates at 20 s but is clean when flown for "
               f"60 s (cells with chatter < {LATE_CHECK_CHATTER:g} are re-flown); `X` fails; "
               "`.` not flown (two failures above it).\n")
    trows, by_key = [], {}
    for s, sc in zip(rows_setup, scans):
        by_d = {r["setup"]["delta"]: r for r in sc}
        by_key[(s.kp, s.ki, s.kd, s.tau_ff, s.clip)] = by_d
        trows.append([f"{s.kp:g}/{s.ki:g}/{s.kd:g}", f"{s.tau_ff:g}",
                      "none" if s.clip is None else f"{s.clip:g}"]
                     + [cell(by_d[d]) for d in deltas])
    log.append(table(["kp/ki/kd", "tau_ff s", "clip rad/s"] + [f"delta {d:g}" for d in deltas],
                     trows))

    def smallest_clean(key: tuple[Any, ...]) -> float | None:
        ok = [d for d, r in by_key[key].items() if not r.get("skipped") and r["clean"]]
        # the stable set must be an interval up to the largest delta
        best = None
        for d in sorted(deltas, reverse=True):
            if d in ok:
                best = d
            else:
                break
        return best

    srows = []
    for (kp, ki, kd) in gains:
        for cl in clips:
            srows.append([f"{kp:g}/{ki:g}/{kd:g}", "none" if cl is None else f"{cl:g}"]
                         + [fmt(smallest_clean((kp, ki, kd, ff, cl)), 2) for ff in ffs])
    log.append("\nSmallest clean delta of the grid (C cells only, i.e. settled within the 20 s "
               "flight; every larger grid delta also C; - none):\n")
    log.append(table(["kp/ki/kd", "clip"] + [f"tau_ff {ff:g}" for ff in ffs], srows))

    # b2: steady error and cargo for a representative subset, clip 2 rad/s
    sub = [g for g in gains if g[1] == 100.0]
    b2_deltas = (0.1, 0.2, 0.3) if quick else (0.1, 0.15, 0.2, 0.3, 0.5)
    b2_setups: list[tuple[str, Setup]] = []
    picks = []
    for (kp, ki, kd) in sub:
        cands = [(smallest_clean((kp, ki, kd, ff, 2.0)), ff) for ff in ffs]
        cands = [(d, ff) for d, ff in cands if d is not None]
        if not cands:
            continue
        dmin, ff = min(cands)
        picks.append((kp, ki, kd, ff, dmin))
        for d in b2_deltas:
            if d < dmin or by_key[(kp, ki, kd, ff, 2.0)].get(d) is None:
                continue
            base = Setup(kp=kp, ki=ki, kd=kd, tau_ff=ff, clip=2.0, delta=d, lag_s=0.02)
            tag = f"{kp:g}/{ki:g}/{kd:g} ff {ff:g} d {d:g}"
            for bias in (False, True):
                b2_setups.append((f"{tag}|i|{bias}", replace(base, bias=bias, duration_s=30.0)))
                b2_setups.append((f"{tag}|cargo|{bias}", replace(base, mission="cargo",
                                                                   bias=bias)))
    # traps: rate-loop defaults (kp 60, ki 100, kd 0) with the clip, in a limit cycle
    for ff, d in ((0.0, 0.05), (0.02, 0.1)):
        base = Setup(kp=60.0, ki=100.0, kd=0.0, tau_ff=ff, clip=2.0, delta=d, lag_s=0.02)
        tag = f"TRAP 60/100/0 ff {ff:g} d {d:g}"
        for bias in (False, True):
            b2_setups.append((f"{tag}|cargo|{bias}", replace(base, mission="cargo", bias=bias)))
    res = dict(pool.imap(fly_task, b2_setups))
    rows_i, rows_c = [], []
    seen = []
    for key in res:
        tag = key.split("|")[0]
        if tag not in seen:
            seen.append(tag)
    for tag in seen:
        ri0, ri1 = res.get(f"{tag}|i|False"), res.get(f"{tag}|i|True")
        if ri0 and ri1:
            d = ri0["setup"]["delta"]
            c_d = math.atanh(d / 0.75) / 5.0 + 0.5 * d
            rows_i.append([tag, fmt(c_d), fmt(ri0["ss_max_err_m"]), fmt(ri1["ss_max_err_m"]),
                           fmt(ri1["m_hat_end_kg"]), "clean" if ri1["clean"] else "NOT clean"])
        for bias in (False, True):
            rc = res.get(f"{tag}|cargo|{bias}")
            if rc:
                rows_c.append(cargo_row(f"{tag}, bias {'on' if bias else 'off'}", rc))
    log.append("\n### b2. Steady error, case i 30 s, clip 2 rad/s (per gain set the tau_ff with "
               "the smallest clean delta)\n")
    log.append(table(["setup", "c(delta) formula m", "ss max err, no bias", "ss max err, bias",
                      "m_hat(30 s), bias", "verdict (bias)"], rows_i))
    log.append("\n### b2. Cargo, 60 s, clip 2 rad/s\n")
    log.append(table(CARGO_HEAD, rows_c))
    return {"b1": scans, "b2": res, "picks": picks}


def section_c(pool: Any, quick: bool, log: list[str]) -> dict[str, Any]:
    R = RECOMMENDED
    base = Setup(kp=R["kp"], ki=R["ki"], kd=R["kd"], tau_ff=R["tau_ff"], clip=R["clip"],
                 delta=R["delta"], bias=R["bias"], lag_s=0.02, rate_hz=250.0)
    fl: list[tuple[str, Setup]] = []
    for m in ("i", "ii", "cargo"):
        fl.append((f"main|{m}", replace(base, mission=m)))
    fl.append(("nobias|cargo", replace(base, mission="cargo", bias=False)))
    lags = (0.01, 0.03) if quick else (0.0, 0.01, 0.03, 0.04)
    for lag in lags:
        ms = ("cargo",) if quick or lag in (0.0, 0.04) else ("i", "ii", "cargo")
        for m in ms:
            fl.append((f"lag {lag * 1000:g} ms|{m}", replace(base, mission=m, lag_s=lag)))
    for m0 in (0.10, 0.15, 0.30):
        fl.append((f"m_hat0 {m0:g}|cargo", replace(base, mission="cargo", m_hat0=m0)))
    if not quick:
        fl.append(("nobias|i", replace(base, bias=False)))
        for f in (100.0, 500.0):
            for m in ("i", "ii", "cargo"):
                fl.append((f"{f:g} Hz|{m}", replace(base, mission=m, rate_hz=f)))
        fl.append(("no clip|cargo", replace(base, mission="cargo", clip=None)))
        fl.append(("tau_ff 0|cargo", replace(base, mission="cargo", tau_ff=0.0)))
        fl.append(("kd 0|cargo", replace(base, mission="cargo", kd=0.0)))
        fl.append(("kd 0, kp 60|cargo", replace(base, mission="cargo", kd=0.0, kp=60.0)))
        # the emulated rate loop's unfiltered D term with ideal actuators (see the docs)
        fl.append(("kd 1, lag 0 ms|i", replace(base, kd=1.0, lag_s=0.0, duration_s=20.0)))
        fl.append(("kd 0.9, lag 0 ms|i", replace(base, kd=0.9, lag_s=0.0, duration_s=20.0)))
    res = dict(pool.imap(fly_task, fl))
    # delta_min of rate-loop candidates (clean verdict, case i 20 s); bias on keeps the 0.5 m
    # steady-error test about stability, not about the offset
    short = replace(base, duration_s=20.0)
    if quick:
        cands = [CANDIDATES[0], (R["kp"], R["ki"], R["kd"], R["tau_ff"])]
        conds = ((250.0, 0.02), (250.0, 0.03))
    else:
        cands = list(CANDIDATES)
        conds = ((250.0, 0.0), (250.0, 0.01), (250.0, 0.02), (250.0, 0.03), (250.0, 0.04),
                 (100.0, 0.02), (500.0, 0.02))
    bt = [(replace(short, kp=kp, ki=ki, kd=kd, tau_ff=ff, rate_hz=f, lag_s=lag), "clean",
           0.02, 0.5, 0.03) for (kp, ki, kd, ff) in cands for (f, lag) in conds]
    bis = list(pool.imap(bisect_task, bt))

    log.append("\n### c. Recommended set: kp/ki/kd = {kp:g}/{ki:g}/{kd:g}, tau_ff = {tau_ff:g} s, "
               "clip = {clip:g} rad/s, delta = {delta:g}, bias_compensation = {bias}\n"
               .format(**R))
    rows = []
    for tag, r in res.items():
        name, m = tag.split("|")
        extra = ""
        if m == "cargo" and "err_max_20_40_m" in r:
            extra = (f"20-40 s {r['err_max_20_40_m']:.3f}, 40-60 s {r['err_max_40_60_m']:.3f}, "
                     f"m_hat {r['m_hat_at_20_kg']:.3f}/{r['m_hat_at_40_kg']:.3f}/"
                     f"{r['m_hat_end_kg']:.4f} ({100 * (r['m_hat_end_kg'] / 0.3 - 1):+.1f}%), "
                     f"{'PASS' if r['cargo_pass'] else 'FAIL'}")
        verdict = "clean" if r["clean"] else ("LIMIT CYCLE" if r["loose"] else "fail")
        rows.append([name, m, verdict, fmt(r["ss_mean_err_m"]), fmt(r["ss_max_err_m"]),
                     fmt(r["max_err_m"]), fmt(r["w_max_rad_s"], 1), fmt(r["max_thrust_n"], 2),
                     fmt(r["chatter_rad_s"], 4), extra])
    log.append(table(["variant", "mission", "verdict", "ss mean err m", "ss max err m",
                      "max err m", "max body rate rad/s", "max thrust N", "chatter",
                      "cargo: err max per phase, m_hat at 20/40/60 s"], rows))
    brows = []
    for i, (kp, ki, kd, ff) in enumerate(cands):
        row: list[Any] = [f"{kp:g}/{ki:g}/{kd:g}", f"{ff:g}"]
        for j in range(len(conds)):
            b = bis[i * len(conds) + j]
            dmin = b["delta_min"]
            if dmin is None:
                row.append("> 0.5")
            else:
                below = "<= " if b["note"].startswith("stable at the bottom") else ""
                row.append(f"{below}{dmin:.3f} (x{R['delta'] / dmin:.1f})")
        brows.append(row)
    log.append("\ndelta_min of rate-loop candidates, clip 2 rad/s (clean verdict, case i 20 s, "
               f"bisection in [0.02, 0.5] to 3%; in brackets the margin of delta = "
               f"{R['delta']:g}):\n")
    log.append(table(["kp/ki/kd", "tau_ff"] + [f"{f:g} Hz, lag {lag * 1000:g} ms"
                                               for f, lag in conds], brows))
    return {"flights": res, "delta_min": bis, "recommended": R}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small grids (about 2-3 min)")
    ap.add_argument("--json", action="store_true", help="print one JSON object, no tables")
    ap.add_argument("--out", type=Path, help="also write the JSON results to this file")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--sections", default="abc", help="any of a, b, c (default abc)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    log: list[str] = []
    out: dict[str, Any] = {"quick": a.quick, "recommended": RECOMMENDED,
                           "criteria": {"chatter_max_rad_s": CHATTER_MAX,
                                        "tumble_rate_rad_s": TUMBLE_RATE,
                                        "cargo_err_max_m": CARGO_ERR_MAX,
                                        "cargo_m_hat_rel": CARGO_MHAT_REL}}
    with get_context("fork").Pool(a.workers) as pool:
        for sec, fn in (("a", section_a), ("b", section_b), ("c", section_c)):
            if sec in a.sections:
                ts = time.perf_counter()
                out[sec] = fn(pool, a.quick, log)
                out[f"wall_{sec}_s"] = round(time.perf_counter() - ts, 1)
                if not a.json:
                    print("\n".join(log), flush=True)
                    print(f"\n(section {sec}: {out[f'wall_{sec}_s']} s wall)\n", flush=True)
                    log.clear()
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(out, default=str)
    if a.out:
        a.out.write_text(text)
    if a.json:
        print(text)
    else:
        print(f"total wall {out['wall_s']} s")


if __name__ == "__main__":
    main()
