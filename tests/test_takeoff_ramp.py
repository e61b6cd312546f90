"""Taking off with a cargo the estimate does not know (docs/takeoff.md).

On the ground the estimates are frozen (issue 11: ArduCopter's spool-up wound the
adaptation up), so a vehicle heavier than ``m_hat0 (g + (k2 + 1) sigma_max) / g`` never
lifted: the law's thrust saturated under its weight. With ``takeoff.mass_ramp_s`` the mass
estimate ramps up while the vehicle sits under a takeoff reference well above it, and takes
the thrust it lifted off at. Both are flown through the SITL in lockstep: the demo mission
(mass range 0.1-0.3 kg, m_hat0 0.15 kg) on a 0.30 kg vehicle.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import yaml

from offboard.config import load_mission
from offboard.control.factory import make_controller

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
MISSIONS, PLANTS = ROOT / "configs" / "missions", ROOT / "configs" / "plants"


def _fly_heavy(tmp_path: Path, ramp_s: float) -> dict:
    from test_e2e import fly

    d = yaml.safe_load((PLANTS / "demo.yaml").read_text())
    d.update(mass_kg=0.30, events=[])
    plant = tmp_path / "plant.yaml"
    plant.write_text(yaml.safe_dump(d))
    md = yaml.safe_load((MISSIONS / "demo.yaml").read_text())
    md["duration_s"] = 14
    md["takeoff"]["mass_ramp_s"] = ramp_s
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(md))
    return fly(mission, plant, tmp_path / "out")


@pytest.mark.slow
def test_without_the_ramp_a_heavy_vehicle_never_leaves_the_ground(tmp_path: Path) -> None:
    s = _fly_heavy(tmp_path, 0.0)
    assert s["_code"] == 1 and "never left the ground" in s["exit_reason"], s["exit_reason"]
    assert s["m_hat_final_kg"] == pytest.approx(0.15)  # frozen on the ground


@pytest.mark.slow
def test_with_the_ramp_it_lifts_and_tracks(tmp_path: Path) -> None:
    s = _fly_heavy(tmp_path, 4.0)
    assert s["_code"] == 0, s["exit_reason"]
    ev = [e for _, e in s["events"]]
    assert any("ramping the mass estimate up from 0.15 kg" in e for e in ev), ev
    assert any(e.startswith("lifted off at") for e in ev), ev
    assert s["ss_mean_err_m"] < 0.03, s["ss_mean_err_m"]
    assert abs(s["m_hat_final_kg"] / 0.30 - 1.0) < 0.05, s["m_hat_final_kg"]


@pytest.mark.parametrize("kind", ["backstepping", "nonadaptive", "se3", "cascade"])
def test_raise_mass_raises_only_inside_the_bounds(kind: str) -> None:
    m = load_mission(MISSIONS / "demo.yaml")
    c = make_controller(m, kind=kind)
    m0 = 1.0 / c.est[0]
    c.raise_mass(0.25)
    m1 = 1.0 / c.est[0]
    c.raise_mass(0.2)  # lower: ignored
    assert 1.0 / c.est[0] == pytest.approx(m1)
    c.raise_mass(10.0)  # beyond m_max: clipped (backstepping), or as the law implies
    c.raise_mass(math.nan)
    m2 = 1.0 / c.est[0]
    if kind in ("nonadaptive", "se3"):  # a fixed mass
        assert m1 == pytest.approx(m0) and m2 == pytest.approx(m0)
    elif kind == "backstepping":
        assert m1 == pytest.approx(0.25) and m2 == pytest.approx(m.controller.m_max_kg)
        assert c.est[4] == pytest.approx(c.est[0])  # both Delta estimates
    else:  # the cascade: its integrator, inside the mission's bounds too
        assert m1 == pytest.approx(0.25) and m2 == pytest.approx(m.controller.m_max_kg)
