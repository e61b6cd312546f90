"""Verdicts that do not lie, over two processes (the bundled SITL and the app), as the red
team found them (issue 12 items 9-11):

* a vehicle heavier than the mission's mass range never leaves the ground: not "completed";
* one state stamped 1000 s ahead does not move the plan to its end: rejected and counted;
* a controller rate the autopilot does not grant is measured, shown and flown at the granted
  rate (or refused), never silently flown with the wrong dt.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from offboard.config import load_mission
from offboard.runtime.runner import Runner, RunOptions
from offboard_lab.demo import free_udp_port, start_sitl, stop_child

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "configs" / "missions" / "demo.yaml"
PLANT = ROOT / "configs" / "plants" / "demo.yaml"


def _short_mission(tmp_path: Path, **edits: Any) -> Path:
    d = yaml.safe_load(MISSION.read_text())
    d["duration_s"] = 12.0
    for k, v in edits.items():
        node = d
        *path, last = k.split(".")
        for p in path:
            node = node[p]
        node[last] = v
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


def _run_cli(tmp_path: Path, mission: Path, plant: Path = PLANT) -> tuple[int, dict, str]:
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(plant), app, sitl, lockstep=True, truth=tmp_path / "truth.csv",
                       autopilot="px4", duration_s=300.0)
    try:
        p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "run", str(mission),
                            "--connect", f"udpin:127.0.0.1:{app}", "--lockstep", "--out",
                            str(tmp_path / "out"), "--quiet"], capture_output=True, text=True,
                           timeout=240)
    finally:
        stop_child(child)
    return p.returncode, json.loads((tmp_path / "out" / "summary.json").read_text()), p.stderr


def test_a_vehicle_that_never_left_the_ground_is_not_completed(tmp_path: Path) -> None:
    """0.45 kg against a mission that allows 0.1-0.3 kg: the thrust the law can ask stays
    under the weight. It once said 'completed: flew the mission', exit 0."""
    d = yaml.safe_load(PLANT.read_text())
    d["mass_kg"] = 0.45
    plant = tmp_path / "heavy.yaml"
    plant.write_text(yaml.safe_dump(d))
    code, s, _ = _run_cli(tmp_path, _short_mission(tmp_path), plant)
    assert code == 1, s["exit_reason"]
    assert s["exit_reason"].startswith("not flown as planned"), s["exit_reason"]
    assert "never left the ground" in s["exit_reason"]
    assert s["flown"] is False and s["mean_height_m"] < 0.1 < s["mean_ref_height_m"]


class _TimeJumpRunner(Runner):
    """Hands the loop one forged ODOMETRY stamped 1000 s ahead, 2 s into tracking."""

    sent = False

    def _handle(self, m: Any, t_rx: float) -> bool:
        plan = self.plan
        if (not self.sent and m.get_type() == "ODOMETRY" and plan is not None
                and m.time_usec * 1e-6 > plan.t_track_s + 2.0):
            self.sent = True
            fake = self.link.mav.odometry_encode(  # type: ignore[union-attr]
                m.time_usec + 1_000_000_000, m.frame_id, m.child_frame_id, m.x, m.y, m.z,
                m.q, m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed,
                [float("nan")] * 21, [float("nan")] * 21, 0, 0, 0)
            fake._header.srcSystem, fake._header.srcComponent = 1, 1
            super()._handle(fake, t_rx)
        return super()._handle(m, t_rx)


def test_a_state_far_ahead_is_rejected_and_the_flight_goes_on(tmp_path: Path) -> None:
    m = replace(load_mission(MISSION), duration_s=12.0)
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(PLANT), app, sitl, lockstep=True, truth=tmp_path / "truth.csv",
                       autopilot="px4", duration_s=200.0)
    try:
        r = _TimeJumpRunner(m, RunOptions(url=f"udpin:127.0.0.1:{app}", out_dir=str(tmp_path),
                                          lockstep=True, status_line=False, max_wall_s=120))
        code = r.run()
    finally:
        stop_child(child)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert r.sent
    assert code == 0 and s["exit_reason"].startswith("completed"), s["exit_reason"]
    assert s["states_rejected"] == {"time jumped": 1}, s["states_rejected"]
    assert s["track_duration_s"] > 11.0  # the whole tracking phase was flown, not skipped
    assert any("time jumped" in e for _, e in s["events"])


def test_a_rate_the_autopilot_does_not_grant_is_measured_and_shown(tmp_path: Path) -> None:
    """rate_hz 10000 once flew at the SITL's 50 Hz with a 0.1 ms dt and said 'completed'."""
    code, s, _ = _run_cli(tmp_path, _short_mission(tmp_path, **{"controller.rate_hz": 10000}))
    assert s["state_rate_requested_hz"] == 10000
    granted = s["state_rate_hz"]
    assert granted is not None and granted < 2000, granted  # the SITL's physics rate at most
    warned = any(e.startswith("warning") and "not the 10000 Hz asked" in e for _, e in s["events"])
    refused = code == 2 and "not the 10000 Hz asked" in s["exit_reason"]
    assert warned or refused, (code, s["exit_reason"])
    if warned:  # flown at the granted rate: dt from the state times, no missed ticks invented
        assert s["missed_ticks"] == 0 and code in (0, 1), s["exit_reason"]
