"""Issue 11: the mission tuned on the real ArduCopter SITL gives the same verdicts against the
bundled SITL's ArduPilot dialect, flying ArduPilot's own ``--model quad`` frame
(``configs/plants/arducopter_quad.yaml``), and a fix switched off fails there as on the binary.

The real binary (ArduCopter 4.8.0-dev 531699d652, docs/real-sitl.md) flew
``configs/missions/arducopter_sitl.yaml`` to 0.0064 m steady error, tilt RMS 0.70 deg, no rate
clip, m_hat 3.001 kg, landed and disarmed; with ``vehicle.thrust_max_n`` 75.4 N (before the
sea-level thrust unit, Thrust_Linearization::get_compensation_gain) its m_hat was 2.83 kg
(-5.7 %). Measured here (lockstep, ~5-6 s of wall time per flight): 0.0053 m, 0.53 deg, 0 %,
2.998 kg; with 75.4 N, m_hat 2.837 kg (-5.4 %).

The plant also publishes EKF3's measured velocity bias (2.3 cm/s against the rate of its
position): without ``link.velocity_bias_tau_s`` the bundled flight holds 0.060 m (the binary
0.065 m), with it 0.005 m.

Not reproduced (and so not tested): the flip at lift-off with ``takeoff.vertical_s: 0``. The
bundled dialect completes that flight (tilt RMS 0.53 deg, at most 6 deg after lift-off); its
vehicle answers the app's first rate commands within 50 ms of lift-off, where the binary's
stayed at zero body rate for 0.8 s under 2 rad/s of commands before it rolled.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from test_e2e import MISSIONS, PLANTS, fly

pytestmark = pytest.mark.slow

MISSION = MISSIONS / "arducopter_sitl.yaml"
PLANT = PLANTS / "arducopter_quad.yaml"
MASS_KG = 3.0  # SIM_Frame.h's default model mass


def _fly(mission: Path, out: Path) -> dict:
    return fly(mission, PLANT, out, autopilot="ardupilot")


def _fly_with(tmp_path: Path, section: str, key: str, shipped: object, value: object) -> dict:
    """The shipped mission with one fix switched off (``section.key``: ``shipped`` -> ``value``),
    written to a temporary YAML (the app is a child process)."""
    doc = yaml.safe_load(MISSION.read_text())
    assert doc[section][key] == shipped
    doc[section][key] = value
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(doc))
    return _fly(mission, tmp_path / "out")


def _common_bars(s: dict) -> None:
    assert s["_code"] == 0, s["exit_reason"]
    assert s["exit_reason"].startswith("completed"), s["exit_reason"]
    assert s["autopilot"] == "ardupilot"
    assert s["ss_mean_err_m"] <= 0.03, s["ss_mean_err_m"]
    assert s["tilt_rms_deg"] < 5.0, s["tilt_rms_deg"]
    assert (s.get("rate_clip_share") or 0.0) < 0.01, s.get("rate_clip_share")


def test_real_arducopter_mission_same_verdict(tmp_path: Path) -> None:
    """The shipped mission, unchanged, meets the bars it meets on the real binary."""
    s = _fly(MISSION, tmp_path)
    _common_bars(s)
    assert s["m_hat_final_kg"] == pytest.approx(MASS_KG, rel=0.05), s["m_hat_final_kg"]
    assert abs(s["_score"]["m_hat_rel_err"]) <= 0.05, s["_score"]


def test_without_the_velocity_bias_filter_the_offset_returns(tmp_path: Path) -> None:
    """Fix off: ``link.velocity_bias_tau_s`` null. The plant publishes EKF3's measured velocity
    bias (2.3 cm/s); the law flies the velocity it is given and holds a position offset of
    about ``2 c / w_pos`` against it, as on the binary (0.065 m there)."""
    s = _fly_with(tmp_path, "link", "velocity_bias_tau_s", 2.0, None)
    assert s["ss_mean_err_m"] > 0.03, s["ss_mean_err_m"]


def test_old_thrust_unit_gives_m_hat_low(tmp_path: Path) -> None:
    """Fix off: ``vehicle.thrust_max_n`` 75.4 N, the frame's thrust at its 593 m calibration
    altitude instead of ArduCopter's sea-level unit (79.8 N). The flight still completes, but
    the app reads every thrust 0.944 x too small: m_hat more than 5 % low, by that ratio (the
    binary: 2.83 kg)."""
    s = _fly_with(tmp_path, "vehicle", "thrust_max_n", 79.8, 75.4)
    _common_bars(s)
    m_hat = s["m_hat_final_kg"]
    assert m_hat < 0.95 * MASS_KG, m_hat
    assert m_hat == pytest.approx(MASS_KG * 75.4 / 79.8, rel=0.01), m_hat
