"""End to end: the SITL and the app as two processes over UDP on loopback.

The SITL is a child process (``offboard sitl``); the app runs either in this process
(the :class:`offboard.runtime.runner.Runner`) or as a third process (``offboard run``) where the
test needs to signal it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from offboard.config import load_mission
from offboard.log import read_csv
from offboard_lab.demo import fly_against_sitl, free_udp_port, score, start_sitl, stop_child
from sitl.offline import simulate
from sitl.plantconfig import load_plant

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "configs" / "missions"
PLANTS = ROOT / "configs" / "plants"


def fly(mission_file: Path, plant_file: Path, out: Path, *, lockstep: bool = True,
        autopilot: str = "px4", mission_edit: dict | None = None) -> dict:
    """Fly one mission against a SITL child; returns summary.json (plus the score)."""
    m = load_mission(mission_file)
    if mission_edit:
        m = replace(m, **mission_edit)
    out.mkdir(parents=True, exist_ok=True)
    code, _ = fly_against_sitl(m, plant_file, out, autopilot=autopilot, lockstep=lockstep,
                               max_wall_s=240.0)
    s = json.loads((out / "summary.json").read_text())
    s["_code"] = code
    s["_score"] = score(out)
    return s


@pytest.fixture(scope="module")
def cargo_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("cargo")
    return fly(MISSIONS / "demo.yaml", PLANTS / "demo.yaml", out), out


def test_link_matches_offline(tmp_path: Path) -> None:
    """Case i, torque output at 1 kHz, lockstep: steady error within 5% of offline."""
    s = fly(MISSIONS / "link_case_i.yaml", PLANTS / "paper_sitl.yaml", tmp_path)
    assert s["_code"] == 0, s["exit_reason"]
    assert s["output"] == "torque" and s["controller_rate_hz"] == 1000
    off = simulate(load_mission(MISSIONS / "link_case_i.yaml"), load_plant(PLANTS / "paper.yaml"))
    ref = off.summary["ss_mean_err_m"]
    assert s["ss_mean_err_m"] == pytest.approx(ref, rel=0.05), (s["ss_mean_err_m"],
                                                                      ref)
    assert s["missed_ticks"] == 0


def test_cargo_in_rate_output(cargo_flight: tuple[dict, Path]) -> None:
    """The demo: rate output through the SITL's rate loop and motor lag, mass steps."""
    s, _ = cargo_flight
    assert s["_code"] == 0, s["exit_reason"]
    assert s["output"] == "rate"
    sc = s["_score"]
    assert len(sc["mass_steps"]) == 2
    assert sc["max_err_after_steps_m"] < 0.1, sc["phases"]
    assert abs(sc["m_hat_rel_err"]) < 0.05, sc
    assert s["max_thrust_n"] <= s["thrust_bound_rigorous_n"]
    # a vehicle the estimate can lift takes off without the mass ramp (docs/takeoff.md)
    assert not any("ramping the mass" in e for _, e in s["events"]), s["events"]


def test_rate_command_does_not_chatter(cargo_flight: tuple[dict, Path]) -> None:
    """Near its stability limit the rate loop does not diverge but chatters at the clip; a
    stuck setpoint then flips the vehicle during a link cut. The demo must be clear of it."""
    _, out = cargo_flight
    c = read_csv(out / "flight.csv")
    w = [(x, y) for x, y, ph in zip(c["wx_cmd_rad_s"], c["wy_cmd_rad_s"], c["phase"]) if ph == 2]
    steps = [abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(w, w[1:])]
    assert sum(steps) / len(steps) < 0.05, sum(steps) / len(steps)
    assert max(max(abs(a), abs(b)) for a, b in w) < 1.0


def test_logs_and_plots(cargo_flight: tuple[dict, Path]) -> None:
    """flight.csv, summary.json, a tlog that pymavlink reads, and the plots."""
    from pymavlink import mavutil

    from offboard_lab.flightplots import write_plots

    s, out = cargo_flight
    for k in ("tick_latency_p50_ms", "tick_latency_p99_ms", "missed_ticks", "setpoints_sent",
              "states_received", "exit_reason"):
        assert k in s
    log = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    types: dict[str, int] = {}
    for _ in range(200000):
        m = log.recv_match()
        if m is None:
            break
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    assert types.get("ODOMETRY", 0) > 1000 and types.get("SET_ATTITUDE_TARGET", 0) > 1000
    assert types.get("HEARTBEAT", 0) > 10 and types.get("COMMAND_ACK", 0) >= 3
    files = write_plots(out)
    names = {f.name for f in files}
    assert {"top_view.png", "error.png", "thrust.png", "estimates.png",
            "latency.png"} <= names
    assert all(f.stat().st_size > 10000 for f in files)
    cols = read_csv(out / "flight.csv")
    t = cols["t_s"]
    assert len(t) > 0.9 * (t[-1] - t[0]) * 250.0  # every controller tick is a row
    assert all(b > a for a, b in zip(t, t[1:]))


def test_ardupilot_same_flight(tmp_path: Path) -> None:
    s = fly(MISSIONS / "demo.yaml", PLANTS / "demo.yaml", tmp_path, autopilot="ardupilot")
    assert s["_code"] == 0, s["exit_reason"]
    assert s["autopilot"] == "ardupilot"
    sc = s["_score"]
    assert sc["max_err_after_steps_m"] < 0.1, sc["phases"]
    assert abs(sc["m_hat_rel_err"]) < 0.05


def test_preflight_refusal(tmp_path: Path) -> None:
    """The rigorous bound above the vehicle's maximum thrust: refused before arming."""
    s = fly(MISSIONS / "refuse_thrust.yaml", PLANTS / "demo.yaml", tmp_path)
    assert s["_code"] == 2
    assert "preflight refused" in s["exit_reason"]
    assert "thrust" in s["exit_reason"]
    truth = read_csv(tmp_path / "truth.csv")
    assert all(a == 0 for a in truth["armed"])  # never armed
    assert not any(ph == "arm" for _, ph in s["phases"])


def test_ctrl_c_lands(tmp_path: Path) -> None:
    """SIGINT mid-flight: the app hands over to land mode, waits for disarm, exits 130."""
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(PLANTS / "demo.yaml"), app, sitl, lockstep=False,
                       truth=tmp_path / "truth.csv", autopilot="px4", duration_s=120.0,
                       extra=["--speed", "2"])  # real time, twice as fast: the app keeps up
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        run = subprocess.Popen(
            [sys.executable, "-m", "offboard_lab.cli", "run", str(MISSIONS / "demo.yaml"),
             "--connect", f"udpin:127.0.0.1:{app}", "--out", str(tmp_path), "--quiet"],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        try:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                time.sleep(0.5)
                if (tmp_path / "flight.csv").exists():
                    cols = read_csv(tmp_path / "flight.csv")
                    if cols.get("phase") and cols["phase"][-1] == 2:  # tracking
                        break
            else:
                pytest.fail("the flight never reached the tracking phase")
            run.send_signal(signal.SIGINT)
            _, err = run.communicate(timeout=60.0)
        finally:
            if run.poll() is None:
                run.kill()
                run.wait(10)
    finally:
        stop_child(child)
    assert run.returncode == 130, err.decode()[-2000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["exit_reason"].startswith("interrupted")
    truth = read_csv(tmp_path / "truth.csv")
    assert truth["armed"][-1] == 0 and truth["on_ground"][-1] == 1
