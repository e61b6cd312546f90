"""The pre-flight check: the refusals with their numbers, and the paper's case i passing."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.config import load_mission
from offboard.preflight import SAMPLING_MARGIN, PreflightReport, check

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
CASE_I = CONFIGS / "missions" / "paper_case_i.yaml"
G = 9.8
N = 600  # samples: enough for these smooth paths, and fast


def _mission(tmp_path: Path, edits: dict[str, Any], src: Path = CASE_I) -> Any:
    d = yaml.safe_load(src.read_text())
    for k, v in edits.items():
        node = d
        *path, last = k.split(".")
        for p in path:
            node = node.setdefault(p, {})
        node[last] = v
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    return load_mission(f)


@pytest.fixture(scope="module")
def case_i() -> PreflightReport:
    # the paper's plant has no thrust limit (offline: the plant's maximum is used)
    return check(load_mission(CASE_I), math.inf)  # default sampling: the README's numbers


def test_paper_case_i_passes_at_1khz(case_i: PreflightReport) -> None:
    r = case_i
    assert r.ok and r.reasons == []
    assert r.rate_hz == 1000.0
    assert r.thrust_bound_paper_n == pytest.approx(5.044, abs=1e-3)  # README: (28) = 5.044 N
    # rigorous: (max|g u3 - a| + sqrt3 (bbar + eps_b + (k2 + 1) sigma_max)) / (1/m_max - eps)
    expect = (r.gravity_minus_acc_two_m_s2 + math.sqrt(3) * (1.0 + 0.05 + 4 * 1.5)) / (
        1 / 0.3 - 0.1)
    assert r.thrust_bound_rigorous_n == pytest.approx(expect, rel=1e-12)
    assert 6.7 < r.thrust_bound_rigorous_n < 6.9
    assert r.gravity_minus_acc_inf_m_s2 == pytest.approx(9.8 + 0.2**2 * 2 * math.sin(
        math.pi / 20), abs=1e-5)  # ay wy^2 sin(tilt) on z
    assert r.delta_min_m_s == pytest.approx(0.69 * G / 1000)
    assert r.delta_margin == pytest.approx(0.05 / (0.69 * G / 1000))
    assert r.max_vel_m_s == pytest.approx(math.hypot(0.6, 0.4), rel=1e-3)
    assert r.plan_thrust_bound_rigorous_n >= r.thrust_bound_rigorous_n
    assert r.plan_start_assumed and r.plan_start_ned_m[2] == 0.0


def test_unknown_thrust_is_refused() -> None:
    """No vehicle.thrust_max_n and no plant: the thrust cannot be normalised (it went out
    as full throttle, normalised by 1e-3 N), so a live flight is refused, with numbers."""
    r = check(load_mission(CASE_I), n_samples=N)
    assert r.thrust_max_n is None and r.thrust_max_source == "unknown"
    assert not r.ok and len(r.reasons) == 1
    assert "thrust_max_n is not set" in r.reasons[0]
    assert f"{r.thrust_bound_rigorous_n:.3g} N" in r.reasons[0]


def test_refuse_thrust_mission_is_refused_with_numbers() -> None:
    m = load_mission(CONFIGS / "missions" / "refuse_thrust.yaml")
    assert m.vehicle.thrust_max_n == 4.0
    r = check(m, n_samples=N)
    assert not r.ok and len(r.reasons) == 1
    why = r.reasons[0]
    assert "the plan needs up to" in why and f"{r.plan_thrust_need_n:.3f} N" in why
    assert f"rigorous bound {r.thrust_bound_rigorous_n:.3f} N" in why
    assert "4.000 N (mission)" in why and "(28) is 5.04" in why
    assert r.plan_thrust_need_n > 4.0 and r.thrust_max_source == "mission"


def test_the_plant_thrust_takes_precedence(tmp_path: Path) -> None:
    m = load_mission(CONFIGS / "missions" / "refuse_thrust.yaml")
    r = check(m, 8.0, n_samples=N)
    assert r.ok and r.thrust_max_n == 8.0 and r.thrust_max_source == "plant"
    assert any("differs from the plant's" in w for w in r.warnings)
    unlimited = check(load_mission(CASE_I), math.inf, n_samples=N)
    assert unlimited.ok and not any("thrust" in w for w in unlimited.warnings)
    # Between (28) and the rigorous bound: the plan needs less, so it flies, with a warning
    # naming the rigorous bound (issue 10: the rigorous bound refused what flies).
    weak = check(load_mission(CASE_I), 6.0, n_samples=N)
    assert weak.thrust_bound_paper_n < 6.0 < weak.thrust_bound_rigorous_n
    assert weak.ok and any(w.startswith(
        f"the rigorous thrust bound {weak.plan_thrust_bound_rigorous_n:.3f} N exceeds the "
        f"vehicle's maximum thrust 6.000 N (plant)") for w in weak.warnings), weak.warnings


def test_bound_exactly_at_the_limit(tmp_path: Path) -> None:
    r = check(load_mission(CASE_I), n_samples=N)
    b = r.plan_thrust_need_n
    assert check(load_mission(CASE_I), b * 1.001, n_samples=N).ok
    assert not check(load_mission(CASE_I), b * 0.999, n_samples=N).ok


def test_delta_below_the_sampling_limit_at_250hz(tmp_path: Path) -> None:
    m = _mission(tmp_path, {"controller.rate_hz": 250, "controller.delta": 0.01})
    r = check(m, 10.0, n_samples=N)
    assert not r.ok and len(r.reasons) == 1
    why = r.reasons[0]
    need = SAMPLING_MARGIN * 0.69 * G / 250
    assert r.delta_min_m_s == pytest.approx(0.69 * G / 250)
    assert r.delta_margin == pytest.approx(0.01 / (0.69 * G / 250))
    assert "controller.delta = 0.01" in why
    assert ("a controller sampling at f_c holding its command is stable only for "
            "delta > 0.69 g / f_c; below it the loop blows up within a second") in why
    assert f"{need:.4f}" in why and "0.0270" in why and "250 Hz" in why
    assert f"{SAMPLING_MARGIN * 0.69 * G / 0.01:.0f} Hz" in why  # the rate that would do


@pytest.mark.parametrize(("delta", "ok"), [(0.0410, True), (0.0400, False)])
def test_sampling_margin_boundary(tmp_path: Path, delta: float, ok: bool) -> None:
    # 1.5 x 0.69 x 9.8 / 250 = 0.040572
    m = _mission(tmp_path, {"controller.rate_hz": 250, "controller.delta": delta})
    assert check(m, 10.0, n_samples=N).ok is ok


def test_fast_takeoff_is_refused_on_the_plan(tmp_path: Path) -> None:
    m = _mission(tmp_path, {"takeoff": {"duration_s": 0.8}, "vehicle.thrust_max_n": 7.5})
    r = check(m, n_samples=N)
    assert r.thrust_bound_rigorous_n < 7.5 < r.plan_thrust_need_n
    assert not r.ok
    assert any("takeoff and landing transitions need the most" in x
               and "takeoff.duration_s = 0.8" in x for x in r.reasons), r.reasons
    assert any("tilt" in x for x in r.reasons)


def test_reference_faster_than_the_safety_limit(tmp_path: Path) -> None:
    m = _mission(tmp_path, {"safety": {"max_speed_m_s": 0.5}})
    r = check(m, 10.0, n_samples=N)
    assert not r.ok and "0.72 m/s, above safety.max_speed_m_s = 0.5" in r.reasons[0]


def test_trajectory_leaving_the_geofence(tmp_path: Path) -> None:
    m = _mission(tmp_path, {"safety": {"geofence": {"kind": "box", "min_ned_m": [-1, -3, -3],
                                                    "max_ned_m": [3, 3, 1]}}})
    r = check(m, 10.0, n_samples=N)
    assert not r.ok and len(r.reasons) == 1
    assert "leaves the geofence at t = " in r.reasons[0] and "x = -1." in r.reasons[0]
    inside = _mission(tmp_path, {"safety": {"geofence": {"kind": "cylinder", "radius_m": 4.0,
                                                         "min_z_m": -3.0, "max_z_m": 0.5}}})
    assert check(inside, 10.0, n_samples=N).ok


def test_rate_output_without_the_inner_loop_warns(tmp_path: Path) -> None:
    """Without the motors' lag and the rate loop the loop's stability cannot be checked:
    the check says so instead of passing silently."""
    m = _mission(tmp_path, {"controller.output": "rate"})
    r = check(m, 10.0, n_samples=N)
    assert r.ok and any("stability was not checked" in w and "actuator_tau_s" in w
                        for w in r.warnings)
    assert r.stability is not None and not r.stability["checked"]


def test_report_dict_and_table(tmp_path: Path) -> None:
    m = load_mission(CONFIGS / "missions" / "refuse_thrust.yaml")
    r = check(m, n_samples=N)
    d = r.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["ok"] is False and d["thrust_max_n"] == 4.0 and d["reasons"] == r.reasons
    assert d["delta_min_m_s"] == pytest.approx(0.69 * G / 1000)
    text = r.format()
    lines = text.splitlines()
    assert lines[0].startswith("preflight: refuse_thrust (torque output at 1000 Hz, 60 s")
    assert "verdict: REFUSED" in lines
    row = next(x for x in lines if "thrust bound, rigorous" in x)
    assert f"{r.thrust_bound_rigorous_n:.4g} N" in row and "4 N" in row and "EXCEEDS" in row
    assert any("sampling: delta" in x and "ok" in x for x in lines)
    assert "  - " + r.reasons[0] in lines
    unknown = check(load_mission(CASE_I), n_samples=N)
    assert unknown.to_dict()["thrust_max_n"] is None
    assert "verdict: REFUSED" in unknown.format()


def test_bundled_missions_pass_except_the_refusal() -> None:
    """Live missions pass as they are; the paper's offline missions (no thrust_max_n) pass
    against their plant's unlimited thrust and are refused without it."""
    verdicts = {}
    for f in sorted((CONFIGS / "missions").glob("*.yaml")):
        m = load_mission(f)
        if m.vehicle.thrust_max_n is None:
            assert not check(m, n_samples=N).ok, f
            verdicts[f.stem] = check(m, math.inf, n_samples=N).ok
        else:
            verdicts[f.stem] = check(m, n_samples=N).ok
    assert verdicts.pop("refuse_thrust") is False
    assert all(verdicts.values()), verdicts
