"""The plant zoo flown with gains: auto (issue 10): offline in both outputs and through the
MAVLink SITL in lockstep, against the issue's bars: steady mean error at most 0.03 m on a
1 m circle at 0.4 m/s, the rate command at its clip under 1 % of the time, m_hat within 5 %
of the truth after the +30 % mass step. Every zoo vehicle passes the check in both outputs
now; the suite flies three of the lockstep cases that were hardest (the 30 g vehicle in both
outputs, the heavy lifter), benchmarks/zoo_table.py flies all ten (the README's table)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))

pytestmark = pytest.mark.slow

ZOO = ("paper", "crazyflie", "racer250", "f450", "heavy_lift")
FLY = [(n, o) for n in ZOO for o in ("rate", "torque")]


def _bars(row: dict, m_tol: float = 0.05) -> None:
    assert row["exit"] == "completed", row
    assert row["ss_mean_err_m"] <= 0.03, row
    assert row["clip"] is None or row["clip"] < 0.01, row
    assert abs(row["m_hat"] / row["m_true"] - 1.0) <= m_tol, row


@pytest.mark.parametrize(("name", "output"), FLY)
def test_zoo_offline_meets_the_bars(name: str, output: str) -> None:
    import zoo_table

    _bars(zoo_table.fly(name, output))


@pytest.mark.parametrize(("name", "output"), [("crazyflie", "rate"), ("crazyflie", "torque"),
                                            ("heavy_lift", "rate")])
def test_zoo_through_the_sitl_in_lockstep(name: str, output: str, tmp_path: Path) -> None:
    """The whole flight (prime, offboard, arm, take-off from the ground, the circle with
    the +30 % step 25 s after lift-off, landing) over MAVLink."""
    import yaml
    from test_e2e import MISSIONS, PLANTS, fly

    doc = yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())
    doc["controller"]["output"] = output
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(doc))
    s = fly(mission, PLANTS / f"{name}.yaml", tmp_path / "out")
    assert s["_code"] == 0, s["exit_reason"]
    assert s["ss_mean_err_m"] <= 0.03, s
    assert (s.get("rate_clip_share") or 0.0) < 0.01, s
    truth = s["_score"]  # scored against the SITL's truth log
    assert truth["mass_steps"], truth  # the +30 % step happened
    assert abs(truth["m_hat_rel_err"]) <= 0.05, truth
