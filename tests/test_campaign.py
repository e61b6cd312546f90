"""``offboard campaign``: the campaign file's validation (one line, exit 2), the expansion
into runs, a small campaign on local processes (rows, REPORT.md, figures), resume after a
partial or interrupted run, the same rows on Ray as locally, and a tiny campaign flown
through the MAVLink SITL (``--link``)."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from offboard_lab.campaign import expand, load_campaign, read_results, run_campaign
from offboard_lab.campaign.runner import TIMING_COLUMNS
from offboard_lab.cli import main

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGNS = ROOT / "configs" / "campaigns"

# 4 runs of a 6 s mission: the paper's cargo scenario (its mass steps come later) at 250 Hz
SMALL = """\
name: small
mission: missions/paper_cargo.yaml
plant: plants/paper_cargo.yaml
controllers: [backstepping, nonadaptive]
seeds: 2
overrides:
  mission.duration_s: 6
  mission.controller.rate_hz: 250
parameters:
  - key: plant.mass_kg
    uniform: [0.18, 0.22]
  - key: plant.j_kg_m2
    scale: [0.8, 1.2]
"""


def write(tmp: Path, text: str, name: str = "c.yaml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def timeless(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(({k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows),
                  key=lambda r: str(r["run_id"]))


# ------------------------------------------------------------------ validation
BAD = [
    ("seeds: 0", "seeds", "[1, 100000]"),
    ("sedes: 3", "sedes", "did you mean 'seeds'"),
    ("controllers: [backstepping, pid]", "controllers[1]", "kind"),
    ("controllers: backstepping", "controllers", "non-empty list"),
    ("parameters: [{key: mass_kg, uniform: [1, 2]}]", "parameters[0].key", "mission. or plant."),
    ("parameters: [{key: plant.mas_kg, uniform: [0.1, 0.2]}]", "parameters[0].key",
     "did you mean 'mass_kg'"),
    ("parameters: [{key: plant.mass_kg, grid: [0.2, -1.0]}]", "parameters[0].grid",
     "mass_kg"),
    ("parameters: [{key: plant.mass_kg, uniform: [0.3, 0.2]}]", "parameters[0].uniform",
     "lo <= hi"),
    ("parameters: [{key: plant.mass_kg, uniform: [0.1, 0.2], grid: [0.2]}]", "parameters[0]",
     "exactly one of"),
    ("parameters: [{key: 'plant.events[5].mass_kg', grid: [0.3]}]", "parameters[0].key",
     "out of range"),
    ("parameters: [{key: plant.actuators.thrust_max_n, scale: [0.9, 1.1]}]",
     "parameters[0].key", "numeric base"),
    ("parameters: [{keys: [plant.mass_kg, plant.g_m_s2], grid: [0.2]}]", "parameters[0].grid",
     "one entry per key"),
    ("overrides: {mission.controller.delta: 100}", "overrides", "delta"),
]


@pytest.mark.parametrize(("line", "key", "why"), BAD)
def test_a_bad_campaign_is_one_line_and_exit_2(tmp_path: Path, line: str, key: str, why: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    base = "mission: missions/paper_cargo.yaml\nplant: plants/paper_cargo.yaml\n"
    f = write(tmp_path, base + line + "\n")
    assert main(["campaign", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert str(f) in err and f"{key} = " in err and why in err, err
    assert not (tmp_path / "out" / "results.csv").exists()


def test_a_missing_mission_and_a_bad_option(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    f = write(tmp_path, "mission: nowhere.yaml\nplant: plants/paper_cargo.yaml\n")
    assert main(["campaign", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mission = 'nowhere.yaml': file not found" in err
    assert main(["campaign", str(f), "--out", str(tmp_path / "o"), "--jobs", "0"]) == 2
    assert main(["campaign", str(f), "--out", str(tmp_path / "o"), "--address", "auto"]) == 2
    assert "--engine ray" in capsys.readouterr().err


# ------------------------------------------------------------------ expansion
def test_expansion_is_deterministic(tmp_path: Path) -> None:
    text = SMALL.replace("seeds: 2", "seeds: 3") + (
        "  - key: plant.actuators.motor_tau_s\n    grid: [0.0, 0.01]\n"
        "  - key: mission.controller.delta\n    normal: [0.06, 0.005]\n"
        "  - key: plant.b_v_m_s2\n    uniform: [-0.2, 0.2]\n"
        "  - key: plant.rate_loop.kp\n    choice: [[60, 60, 30], [40, 40, 30]]\n")
    f = write(tmp_path, text)
    a, b = expand(load_campaign(f)), expand(load_campaign(f))
    assert a == b and len(a) == 2 * 3 * 2 and len({r.run_id for r in a}) == len(a)
    by_seed: dict[int, set[str]] = {}
    for r in a:  # a seed draws the same vehicle for every controller and grid point
        inputs = dict(r.inputs)
        drawn = {k: v for k, v in inputs.items() if k != "plant.actuators.motor_tau_s"}
        by_seed.setdefault(r.seed, set()).add(json.dumps(drawn))
        ov = dict(r.overrides)
        assert ov["plant.noise.seed"] == r.seed
        assert 0.18 <= inputs["plant.mass_kg"] <= 0.22 and len(inputs["plant.b_v_m_s2"]) == 3
        assert ov["plant.j_kg_m2"][0] == pytest.approx(6.5e-4 * inputs["plant.j_kg_m2"])
    assert all(len(v) == 1 for v in by_seed.values()) and len(
        set.union(*by_seed.values())) == 3


@pytest.mark.parametrize("name", ["paper_cargo_sweep", "latency_sweep",
                                  pytest.param("zoo_spread", marks=pytest.mark.slow)])
def test_shipped_campaigns_load(name: str) -> None:
    """Every shipped campaign goes through the loaders (the zoo's missions design their
    gains at load, ``gains: auto``: seconds each)."""
    c = load_campaign(CAMPAIGNS / f"{name}.yaml")
    runs = expand(c)
    assert c.n_runs() == len(runs) > 0 and len({r.run_id for r in runs}) == len(runs)
    assert {r.controller for r in runs} == {"backstepping", "nonadaptive", "se3", "cascade"}


def test_a_campaign_of_several_vehicles(tmp_path: Path) -> None:
    f = write(tmp_path, SMALL.replace(
        "mission: missions/paper_cargo.yaml\nplant: plants/paper_cargo.yaml\n",
        "vehicles:\n  - {name: light, mission: missions/paper_cargo.yaml, plant: "
        "plants/paper_cargo.yaml}\n  - {name: big, mission: missions/paper_cargo.yaml, "
        "plant: plants/paper.yaml}\n").replace("uniform: [0.18, 0.22]", "scale: [0.9, 1.1]"))
    c = load_campaign(f)
    runs = expand(c)
    assert len(runs) == 2 * 2 * 2 and runs[0].run_id.startswith("light-")
    light = {r.seed: dict(r.overrides) for r in runs if r.vehicle == "light"}
    big = {r.seed: dict(r.overrides) for r in runs if r.vehicle == "big"}
    for s in light:  # one factor per seed, applied to each vehicle's own base
        assert light[s]["plant.mass_kg"] / 0.2 == pytest.approx(
            big[s]["plant.mass_kg"] / c.vehicle("big").bases["plant.mass_kg"])


# ------------------------------------------------------------------ local engine
@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("small")
    f = write(d, SMALL)
    assert main(["campaign", str(f), "--out", str(d / "out"), "--jobs", "2", "--worst",
                 "2"]) == 0
    return d / "out"


def test_small_campaign_rows_report_and_plots(small: Path) -> None:
    rows = read_results(small / "results.csv")
    assert len(rows) == 4 and {r["controller"] for r in rows} == {"backstepping",
                                                                  "nonadaptive"}
    for r in rows:
        assert r["outcome"] in ("completed", "not_flown", "diverged"), r
        assert r["preflight"] in ("pass", "warn", "refuse")
        assert r["flown_s"] == pytest.approx(6.0) and r["thrust_max_n"] == float("inf")
        assert r["max_thrust_n"] > 0 and r["thrust_bound_rigorous_n"] > 0
        assert 0.18 <= r["plant.mass_kg"] <= 0.22 and r["m_true_final_kg"] == r["plant.mass_kg"]
    report = (small / "REPORT.md").read_text()
    assert "| backstepping | 2 |" in report and "err p99" in report
    for png in ("errors.png", "success.png", "worst_errors.png", "worst_1_top.png"):
        assert (small / png).stat().st_size > 1000, png


def test_results_round_trip_through_pandas(small: Path) -> None:
    if importlib.util.find_spec("pandas") is None:
        pytest.skip("pandas is not installed (it is in the test extra: pip install "
                    "'.[test]'); results.csv is plain CSV")
    import pandas as pd

    df = pd.read_csv(small / "results.csv")
    mine = read_results(small / "results.csv")
    assert list(df.columns) == list(mine[0]) and len(df) == len(mine)
    assert df["ss_mean_err_m"].dtype.kind == "f" and df["seed"].dtype.kind == "i"
    assert df["thrust_within_rigorous_bound"].dtype == bool
    for rec, r in zip(df.to_dict("records"), mine):
        assert rec["run_id"] == r["run_id"] and rec["ss_mean_err_m"] == r["ss_mean_err_m"]


def test_resume_after_a_partial_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = write(tmp_path, SMALL)
    out = tmp_path / "out"
    first = run_campaign(f, out, jobs=1, max_runs=3, report=False, progress=False)
    assert first["done"] == 3
    with open(out / "results.csv", "a") as fh:  # a row cut short by a kill
        fh.write("backstepping-g0-s1,1,backst")
    second = run_campaign(f, out, jobs=2, worst=0, progress=False)
    rows = read_results(out / "results.csv")
    assert second["new"] == 1 and len(rows) == 4 and len({r["run_id"] for r in rows}) == 4
    assert (out / "REPORT.md").exists()
    assert run_campaign(f, out, jobs=1, report=False, progress=False)["new"] == 0
    f.write_text(SMALL.replace("seeds: 2", "seeds: 3"))  # another campaign: refused
    capsys.readouterr()
    assert main(["campaign", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "another campaign" in err, err


@pytest.mark.slow
def test_ctrl_c_keeps_finished_runs_and_the_rerun_resumes(tmp_path: Path) -> None:
    f = write(tmp_path, SMALL.replace("seeds: 2", "seeds: 12"))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "offboard_lab.cli", "campaign", str(f), "--out", str(out),
           "--jobs", "1", "--no-report"]
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if (out / "results.csv").exists() and len(
                    (out / "results.csv").read_text().splitlines()) >= 3:
                break
            time.sleep(0.05)
        os.kill(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert "interrupted" in err and "resumes" in err
    kept = read_results(out / "results.csv")
    assert 2 <= len(kept) < 24
    res = run_campaign(f, out, jobs=2, report=False, progress=False)
    assert res["new"] == 24 - len(kept) and len(read_results(out / "results.csv")) == 24


# ------------------------------------------------------------------ Ray
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_the_same_rows_on_ray_as_locally(small: Path, tmp_path: Path) -> None:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install '.[ray]')")
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        f = small.parent / "c.yaml"
        res = run_campaign(f, tmp_path / "ray", engine="ray", report=False, progress=False)
    finally:
        ray.shutdown()
    assert res["new"] == 4
    assert timeless(read_results(tmp_path / "ray" / "results.csv")) == timeless(
        read_results(small / "results.csv"))


# ------------------------------------------------------------------ --link
LINK = """\
name: tiny_link
mission: missions/demo.yaml
plant: plants/demo.yaml
controllers: [backstepping]
overrides:
  mission.duration_s: 4
  mission.takeoff: {hold_s: 0.5, duration_s: 3.0}
  mission.landing.duration_s: 3.0
parameters:
  - key: plant.mass_kg
    grid: [0.2]
"""


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_tiny_campaign_through_the_mavlink_sitl(tmp_path: Path) -> None:
    f = write(tmp_path, LINK)
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--link", "--jobs", "1",
                 "--worst", "0"]) == 0
    (r,) = read_results(out / "results.csv")
    assert r["outcome"] == "completed", r["reason"]
    assert r["m_true_final_kg"] == pytest.approx(0.2) and r["max_thrust_n"] > 1.0
    assert json.loads((out / "campaign.json").read_text())["mode"] == "link"
    with open(out / "results.csv") as fh:
        assert next(csv.reader(fh))[0] == "run_id"


def test_a_refused_run_is_not_flown(tmp_path: Path) -> None:
    """A run the pre-flight check refuses is recorded as refused and not flown, as
    `offboard run` would not fly it (it used to be flown offline and counted)."""
    f = write(tmp_path, """\
name: refused
mission: missions/paper_cargo.yaml
plant: plants/paper_cargo.yaml
controllers: [backstepping]
seeds: 1
overrides:
  mission.duration_s: 6
  mission.controller.rate_hz: 250
  mission.controller.delta: 0.01
""")
    res = run_campaign(f, tmp_path / "out", report=False, progress=False)
    assert res["new"] == 1
    rows = read_results(tmp_path / "out" / "results.csv")
    r = rows[0]
    assert r["preflight"] == "refuse" and r["outcome"] == "refused"
    assert "sampling limit" in r["reason"] and not r.get("flown_s")
