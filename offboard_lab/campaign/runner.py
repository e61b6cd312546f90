"""One campaign run -> one results row, deterministic from the run.

Offline (default) a run is :func:`sitl.offline.simulate` of the run's mission against its
plant; with ``link`` it is flown through the bundled MAVLink SITL in lockstep, as
``offboard demo`` flies (a SITL child on free loopback ports, the live runner in this
process). Every number of the row comes from the flight's one summary
(:mod:`offboard.summary`: ``summarize`` / ``flight_summary`` and ``score_against_truth``)
and the pre-flight check (:func:`offboard.preflight.check`); nothing is recomputed here.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from offboard.config import ConfigError, Mission
from offboard.preflight import check
from offboard.summary import TRACK, score_against_truth
from offboard_lab.campaign.spec import Campaign, Run, build_configs, run_docs
from sitl.plantconfig import PlantConfig

OUTCOMES = ("completed", "not_flown", "diverged", "failed", "invalid", "error")
"""completed: flown as planned; not_flown: ran its plan but failed the verdict
(``offboard.summary.verdict``); diverged: the offline loop blew up; failed: a link flight
that ended otherwise (safety action, no heartbeat...); invalid: a drawn value the loaders
refuse; error: an exception in the run."""

RESULT_COLUMNS = (
    "outcome", "reason", "preflight", "preflight_reason",
    "ss_mean_err_m", "ss_max_err_m", "end_mean_err_m", "max_err_m", "t_conv_s",
    "max_err_after_steps_m", "max_thrust_n", "thrust_max_n", "thrust_bound_paper_n",
    "thrust_bound_rigorous_n", "thrust_within_rigorous_bound", "thrust_clips",
    "m_hat_final_kg", "m_true_final_kg", "m_hat_rel_err", "m_hat_pinned_share",
    "rate_clip_share", "flown_s",
)
TIMING_COLUMNS = ("config_wall_s", "preflight_wall_s", "sim_wall_s", "run_wall_s")
"""Wall times of the run's parts: measurements of this machine, not results (the same
campaign gives the same rows on any engine except these)."""

_SUMMARY_KEYS = ("ss_mean_err_m", "ss_max_err_m", "end_mean_err_m", "max_err_m", "t_conv_s",
                 "max_thrust_n", "thrust_bound_paper_n", "thrust_bound_rigorous_n",
                 "thrust_within_rigorous_bound", "thrust_clips", "m_hat_pinned_share",
                 "rate_clip_share")
_SCORE_KEYS = ("max_err_after_steps_m", "m_hat_final_kg", "m_true_final_kg", "m_hat_rel_err")


def columns(c: Campaign) -> list[str]:
    """The results columns of campaign ``c``, in order."""
    return ["run_id", "seed", "controller", "vehicle", *c.input_columns, *RESULT_COLUMNS,
            *TIMING_COLUMNS]


def input_text(value: Any) -> Any:
    """A recorded input as a CSV cell: numbers and words as they are, lists as JSON."""
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, separators=(",", ":"))
    return value


def outcome_of(exit_reason: str) -> str:
    """The outcome word of a summary's ``exit_reason``."""
    if exit_reason.startswith("completed"):
        return "completed"
    if exit_reason.startswith("not flown as planned"):
        return "not_flown"
    return "diverged" if "diverged" in exit_reason else "failed"


_PREFLIGHT: dict[str, tuple[str, str]] = {}


def preflight(mission: Mission, plant: PlantConfig) -> tuple[str, str]:
    """(pass | warn | refuse, the reasons): :func:`offboard.preflight.check` with the
    plant's maximum thrust, cached per mission (it depends on nothing else)."""
    tmax = plant.params.thrust_max_n
    key = json.dumps(mission.raw, sort_keys=True, default=str) + repr(tmax)
    hit = _PREFLIGHT.get(key)
    if hit is None:
        rep = check(mission, tmax)
        verdict = "refuse" if not rep.ok else "warn" if rep.warnings else "pass"
        hit = (verdict, "; ".join(rep.reasons or rep.warnings))
        if len(_PREFLIGHT) > 512:
            _PREFLIGHT.clear()
        _PREFLIGHT[key] = hit
    return hit


def offline_score(cols: dict[str, list[float]]) -> dict[str, Any]:
    """:func:`offboard.summary.score_against_truth` of an offline record: every offline row
    is tracking, and the plant's true mass is the record's ``m_true_kg`` column, given at
    its first row and where it changes (the same truth: it is piecewise constant)."""
    t, m = cols["t_s"], cols["m_true_kg"]
    keep = [i for i in range(len(m)) if i == 0 or m[i] != m[i - 1]]
    return score_against_truth({**cols, "phase": [TRACK] * len(t)},
                               {"t_s": [t[i] for i in keep], "mass_kg": [m[i] for i in keep]})


def fly(c: Campaign, run: Run, *, link: bool = False
        ) -> tuple[dict[str, Any], dict[str, list[float]] | None]:
    """Fly one run: its row (:func:`columns`) and its flight's columns (None if it did not
    fly)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": run.run_id, "seed": run.seed, "controller": run.controller,
                           "vehicle": run.vehicle}
    row.update((k, input_text(v)) for k, v in run.inputs)
    cols = None
    try:
        mission, plant = build_configs(c, run.overrides, run.vehicle)
    except ConfigError as exc:
        row.update(outcome="invalid", reason=str(exc))
        return _finish(row, t0), None
    except (IndexError, KeyError, TypeError, ValueError) as exc:
        row.update(outcome="invalid", reason=f"{type(exc).__name__}: {exc}")
        return _finish(row, t0), None
    t1 = time.perf_counter()
    row["config_wall_s"] = t1 - t0
    try:
        row["preflight"], row["preflight_reason"] = preflight(mission, plant)
        t2 = time.perf_counter()
        row["preflight_wall_s"] = t2 - t1
        if row["preflight"] == "refuse":  # as `offboard run` does: not flown
            row.update(outcome="refused", reason=row["preflight_reason"])
            return _finish(row, t0), None
        if link:
            s, sc, cols = _fly_link(c, run, mission, plant)
        else:
            from sitl.offline import simulate

            rec = simulate(mission, plant)
            row["sim_wall_s"] = time.perf_counter() - t2
            s, cols = rec.summary, rec.columns
            sc = offline_score(cols)
        row.setdefault("sim_wall_s", time.perf_counter() - t2)
    except Exception as exc:  # one bad run is a row, not the end of the campaign
        row.update(outcome="error", reason=f"{type(exc).__name__}: {exc}")
        return _finish(row, t0), None
    reason = str(s.get("exit_reason", ""))
    row.update(outcome=outcome_of(reason), reason=reason, thrust_max_n=plant.params.thrust_max_n,
               flown_s=s.get("duration_s"))
    row.update((k, s.get(k)) for k in _SUMMARY_KEYS)
    row.update((k, sc.get(k, s.get(k))) for k in _SCORE_KEYS)
    return _finish(row, t0), cols


def _finish(row: dict[str, Any], t0: float) -> dict[str, Any]:
    row["run_wall_s"] = time.perf_counter() - t0
    return row


def run_row(c: Campaign, run: Run, link: bool = False) -> dict[str, Any]:
    """The results row of one run."""
    return fly(c, run, link=link)[0]


def _fly_link(c: Campaign, run: Run, mission: Mission, plant: PlantConfig
              ) -> tuple[dict[str, Any], dict[str, Any], dict[str, list[float]]]:
    """Fly through the bundled SITL in lockstep over UDP on 127.0.0.1 (``offboard demo``'s
    way): the run's plant is written to a YAML file for the SITL child."""
    import yaml

    from offboard.log import read_csv
    from offboard_lab.demo import fly_against_sitl, score

    work = Path(tempfile.mkdtemp(prefix=f"campaign-{run.run_id}-"))
    try:
        plant_file = work / "plant.yaml"
        plant_file.write_text(yaml.safe_dump(run_docs(c, run.overrides, run.vehicle)["plant"]))
        total = (mission.prime_s + mission.takeoff.hold_s + mission.takeoff.duration_s
                 + mission.duration_s + mission.landing.duration_s + 60.0)
        # a generous lockstep timeout: a loaded machine slows the run, it does not change it
        _, runner = fly_against_sitl(mission, plant_file, work,
                                     autopilot=plant.raw["autopilot"]["dialect"],
                                     max_wall_s=max(120.0, 20.0 * total),
                                     extra=["--lockstep-timeout", "10"])
        if runner.signals:  # interrupted: the campaign stops, not this run alone
            raise KeyboardInterrupt
        s = json.loads((work / "summary.json").read_text())
        sc = score(work)
        cols = read_csv(work / "flight.csv") if (work / "flight.csv").exists() else {}
        if "err_m" not in cols:
            cols = {}
        return s, sc, cols
    finally:
        shutil.rmtree(work, ignore_errors=True)


def is_number(x: Any) -> bool:
    """A finite real number (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
