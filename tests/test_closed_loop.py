"""Closed loop, offline: the paper's claims of Sec. V, the hover offset, the Lyapunov identity."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from offboard.config import load_mission
from sitl.offline import FlightRecord, lyapunov_residual, simulate, simulate_continuous
from sitl.plantconfig import load_plant

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _fly(mission: str, plant: str) -> FlightRecord:
    return simulate(load_mission(CONFIGS / "missions" / mission),
                    load_plant(CONFIGS / "plants" / plant))


@pytest.fixture(scope="module")
def flights() -> dict[str, FlightRecord]:
    return {
        "i": _fly("paper_case_i.yaml", "paper.yaml"),
        "ii": _fly("paper_case_ii.yaml", "paper.yaml"),
        "cargo": _fly("paper_cargo.yaml", "paper_cargo.yaml"),
        "base": _fly("paper_cargo_baseline.yaml", "paper_cargo.yaml"),
    }


def _window(rec: FlightRecord, a: float, b: float, key: str = "err_m") -> list[float]:
    return [x for t, x in zip(rec.columns["t_s"], rec.columns[key]) if a <= t < b]


def test_case_i(flights: dict[str, FlightRecord]) -> None:
    s = flights["i"].summary
    assert s["exit_reason"] == "completed"
    assert 0.01 < s["ss_max_err_m"] < 0.06  # "a few centimetres"
    assert round(s["thrust_bound_paper_n"], 2) == 5.04  # (28) as the paper evaluates it
    assert s["max_thrust_n"] <= s["thrust_bound_paper_n"]
    assert s["t_conv_s"] is not None and s["t_conv_s"] < 10.0


def test_case_ii_same_steady_error(flights: dict[str, FlightRecord]) -> None:
    si, sii = flights["i"].summary, flights["ii"].summary
    assert sii["exit_reason"] == "completed"
    assert abs(sii["ss_mean_err_m"] - si["ss_mean_err_m"]) < 0.005
    assert sii["max_thrust_n"] <= sii["thrust_bound_paper_n"]


def test_thrust_bound_holds_every_tick(flights: dict[str, FlightRecord]) -> None:
    for rec in flights.values():
        c = rec.columns
        assert all(abs(t) <= b for t, b in zip(c["thrust_n"], c["thrust_bound_rigorous_n"]))


def test_cargo_adaptive_stays_within_10cm_and_tracks_mass(flights: dict[str, FlightRecord]
                                                          ) -> None:
    rec = flights["cargo"]
    assert max(_window(rec, 20.0, 40.0)) < 0.1
    assert max(_window(rec, 40.0, 61.0)) < 0.1
    for t_end, m in ((20.0, 0.2), (40.0, 0.25), (60.001, 0.30)):
        m_hat = _window(rec, t_end - 1.0, t_end, "m_hat_kg")[-1]
        assert m_hat == pytest.approx(m, rel=0.05)


def test_cargo_baseline_diverges_after_030(flights: dict[str, FlightRecord]) -> None:
    """Fig. 4: bounded at 0.25 kg, error growing once the mass is 0.30 kg."""
    rec = flights["base"]
    assert max(_window(rec, 35.0, 40.0)) < 0.3
    late = _window(rec, 50.0, 61.0)
    assert late[-1] > 3.0 and late[-1] > late[0]


def test_adaptive_beats_baseline(flights: dict[str, FlightRecord]) -> None:
    assert flights["cargo"].summary["ss_max_err_m"] < 0.1 * flights["base"].summary["ss_max_err_m"]


def test_lyapunov_identity_along_flight() -> None:
    """dV/dt measured along a continuous-time flight equals (23) to 1e-3 of max |(23)|."""
    m = load_mission(CONFIGS / "missions" / "paper_case_i.yaml")
    p = load_plant(CONFIGS / "plants" / "paper.yaml")
    res = lyapunov_residual(simulate_continuous(m, p, 2.0, 2e-4))
    assert res["rhs_max"] > 10.0  # the check is not vacuous
    assert res["residual_max"] <= 1e-3 * res["rhs_max"]


def _mission_yaml(tmp: Path, **over: object) -> Path:
    d = yaml.safe_load((CONFIGS / "missions" / "paper_case_i.yaml").read_text())
    for k, v in over.items():
        node = d
        *path, last = k.split(".")
        for p in path:
            node = node.setdefault(p, {})
        node[last] = v
    f = tmp / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


@pytest.mark.parametrize("delta", [0.05, 0.2])
def test_hover_offset_matches_formula(tmp_path: Path, delta: float) -> None:
    """At hover z20 = 0, so ||z1|| = atanh(delta/(zeta smax))/k1 + zeta delta, below.

    See docs/controller.md, "Hover offset and bias compensation".
    """
    f = _mission_yaml(tmp_path, **{
        "trajectory": {"type": "hover", "pos_ned_m": [0.5, -0.3, -1.0]},
        "controller.delta": delta, "controller.rate_hz": 500.0,
        "controller.adaptation.lambda1": [1.0, 1.0, 1.0],
        "duration_s": 40.0,
    })
    m = load_mission(f)
    rec = simulate(m, load_plant(CONFIGS / "plants" / "paper.yaml"))
    c = rec.columns
    expected = m.controller.steady_offset_m()
    assert c["err_m"][-1] == pytest.approx(expected, rel=0.02)
    assert c["z_m"][-1] - c["zd_m"][-1] == pytest.approx(expected, rel=0.02)  # below target
    assert math.hypot(c["x_m"][-1] - 0.5, c["y_m"][-1] + 0.3) < 0.1 * expected


def test_bias_compensation_removes_offset(tmp_path: Path) -> None:
    f = _mission_yaml(tmp_path, **{
        "trajectory": {"type": "hover", "pos_ned_m": [0.0, 0.0, -1.0]},
        "controller.delta": 0.2, "controller.rate_hz": 500.0, "controller.bias_compensation": True,
        "controller.adaptation.lambda1": [1.0, 1.0, 1.0], "duration_s": 40.0,
    })
    rec = simulate(load_mission(f), load_plant(CONFIGS / "plants" / "paper.yaml"))
    assert rec.columns["err_m"][-1] < 0.01


def test_rate_output_through_rate_loop(tmp_path: Path) -> None:
    """Rate output flies case i through the emulated PX4-like rate loop."""
    f = _mission_yaml(tmp_path, **{
        "controller.output": "rate", "controller.rate_hz": 250.0, "controller.delta": 0.15,
        "controller.rate_output": {"clip_rad_s": 2.0, "tau_ff_s": 0.02}, "duration_s": 30.0,
    })
    rec = simulate(load_mission(f), load_plant(CONFIGS / "plants" / "paper.yaml"))
    assert rec.summary["exit_reason"] == "completed"
    assert rec.summary["output"] == "rate"
    assert rec.summary["ss_max_err_m"] < 0.2
