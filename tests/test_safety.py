"""The safety monitor in flight: a limit trips, the configured action runs, it is logged."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from offboard.config import GeofenceConfig, load_mission
from offboard.log import read_csv
from offboard.runtime.runner import Runner, RunOptions
from offboard_lab.demo import free_udp_port, start_sitl, stop_child

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "configs" / "missions" / "demo.yaml"
PLANT = ROOT / "configs" / "plants" / "demo.yaml"


def _gusty_plant(tmp_path: Path) -> Path:
    """The demo plant with a strong gust during tracking (t = 14 s, 1.5 s of 10 m/s^2 east)."""
    d = yaml.safe_load(PLANT.read_text())
    d["events"] = [{"t_s": 14.0, "gust_m_s2": [0.0, 10.0, 0.0], "duration_s": 1.5}]
    f = tmp_path / "gusty.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


def _fly(tmp_path: Path, plant: Path = PLANT, **safety: object) -> tuple[int, dict, dict]:
    m = load_mission(MISSION)
    m = replace(m, duration_s=20.0, safety=replace(m.safety, **safety))
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(plant), app, sitl, lockstep=True, truth=tmp_path / "truth.csv",
                       autopilot="px4", duration_s=200.0)
    try:
        code = Runner(m, RunOptions(url=f"udpin:127.0.0.1:{app}", out_dir=str(tmp_path),
                                    lockstep=True, status_line=False, max_wall_s=120)).run()
    finally:
        stop_child(child)
    return code, json.loads((tmp_path / "summary.json").read_text()), read_csv(
        tmp_path / "truth.csv")


@pytest.mark.parametrize("action", ["land", "hold"])
def test_geofence_trips(tmp_path: Path, action: str) -> None:
    """The path stays inside a 3.2 m cylinder (pre-flight passes); a gust pushes it out."""
    fence = GeofenceConfig(kind="cylinder", center_ne_m=(0.0, 0.0), radius_m=3.2,
                           min_z_m=-5.0, max_z_m=1.0)
    code, s, truth = _fly(tmp_path, _gusty_plant(tmp_path), geofence=fence, action=action,
                          max_tilt_deg=80.0)  # the fence, not the tilt limit, must trip
    assert code == 1
    assert s["exit_reason"].startswith("safety") and "geofence" in s["exit_reason"]
    trips = s["safety_trips"]
    assert len(trips) == 1 and "3.2" in trips[0][1]  # the limit and the value are named
    assert trips[0][0] >= 14.0  # during the gust, not before
    if action == "land":  # disarmed on the ground, by the autopilot's land mode
        assert truth["armed"][-1] == 0 and truth["on_ground"][-1] == 1
    else:  # hovering in the autopilot's hold mode (PX4 AUTO.LOITER), left to the pilot
        assert truth["armed"][-1] == 1 and truth["on_ground"][-1] == 0
        assert int(truth["custom_mode"][-1]) == (4 << 16) | (3 << 24)


def test_body_rate_limit_trips(tmp_path: Path) -> None:
    """Body rates are not in the reference: a tight limit trips in the air, then it lands."""
    code, s, truth = _fly(tmp_path, max_rate_rad_s=0.02)
    assert code == 1 and "body rate" in s["exit_reason"], s["exit_reason"]
    assert truth["armed"][-1] == 0 and truth["on_ground"][-1] == 1
