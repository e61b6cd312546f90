"""Logs that survive: SIGINT/SIGTERM/exception write summary.json; kill -9 loses <= 0.1 s."""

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

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from offboard.config import load_mission
from offboard.log import read_csv
from offboard.runtime.flightlog import FlightLog
from offboard.runtime.runner import Runner, RunOptions
from offboard_lab.demo import free_udp_port, start_sitl, stop_child

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "configs" / "missions" / "demo.yaml"
PLANT = ROOT / "configs" / "plants" / "demo.yaml"


def _start_app(app_port: int, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "offboard_lab.cli", "run", str(MISSION), "--connect",
         f"udpin:127.0.0.1:{app_port}", "--out", str(out), "--quiet"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_tracking(out: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        time.sleep(0.2)
        if (out / "flight.csv").exists():
            try:
                cols = read_csv(out / "flight.csv")
            except ValueError:  # not even the header yet
                continue
            if cols.get("phase") and cols["phase"][-1] == 2:
                return
    pytest.fail("the flight never reached the tracking phase")


@pytest.mark.parametrize("sig", [signal.SIGTERM])
def test_signal_writes_summary(tmp_path: Path, sig: signal.Signals) -> None:
    """SIGTERM mid-flight: land, then exit 130 with a complete summary (SIGINT: test_e2e)."""
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(PLANT), app, sitl, lockstep=False, truth=tmp_path / "truth.csv",
                       autopilot="px4", duration_s=120.0, extra=["--speed", "2"])
    run = _start_app(app, tmp_path)
    try:
        _wait_tracking(tmp_path)
        run.send_signal(sig)
        _, err = run.communicate(timeout=60.0)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
        stop_child(child)
    assert run.returncode == 130, err.decode()[-2000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["exit_reason"].startswith("interrupted") and s["signals"] == [sig.name]
    assert s["setpoints_sent"] > 0 and "ss_mean_err_m" in s


def test_exception_in_loop_writes_summary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    """An exception inside the loop: exit 1, the reason in summary.json, the CSV complete."""
    m = replace(load_mission(MISSION), duration_s=10.0)
    app, sitl = free_udp_port(), free_udp_port()
    child = start_sitl(str(PLANT), app, sitl, lockstep=True, truth=tmp_path / "truth.csv",
                       autopilot="px4", duration_s=120.0)
    orig = FlightLog.write
    calls = {"n": 0}

    def failing_log(self: FlightLog, *args: object, **kw: object) -> None:
        calls["n"] += 1
        if calls["n"] == 1500:
            raise RuntimeError("injected fault in the control loop")
        orig(self, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(FlightLog, "write", failing_log)
    try:
        code = Runner(m, RunOptions(url=f"udpin:127.0.0.1:{app}", out_dir=str(tmp_path),
                                    lockstep=True, status_line=False, max_wall_s=60)).run()
    finally:
        stop_child(child)
    assert code == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert "injected fault" in s["exit_reason"] and s["exit_reason"].startswith("exception")
    cols = read_csv(tmp_path / "flight.csv")
    assert len(cols["t_s"]) == 1499


def test_kill_9_loses_at_most_100_ms(tmp_path: Path) -> None:
    """SIGKILL mid-flight: flight.csv holds everything up to 0.1 s before the kill."""
    app, sitl, gcs = free_udp_port(), free_udp_port(), free_udp_port()
    mon = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=250)
    child = start_sitl(str(PLANT), app, sitl, lockstep=False, truth=tmp_path / "truth.csv",
                       autopilot="px4", duration_s=120.0,
                       extra=["--gcs", f"udpout:127.0.0.1:{gcs}"])
    run = _start_app(app, tmp_path)
    newest = 0.0
    try:
        _wait_tracking(tmp_path)
        time.sleep(1.0)
        # drain the monitor stream to learn the newest sim time, then kill at once
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            m = mon.recv_msg()
            if m is None:
                time.sleep(0.001)
                continue
            if m.get_type() == "ODOMETRY":
                newest = max(newest, m.time_usec * 1e-6)
        os.kill(run.pid, signal.SIGKILL)
        run.wait(10)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
        stop_child(child)
        mon.close()
    assert newest > 0.0
    cols = read_csv(tmp_path / "flight.csv")  # a truncated last line is dropped
    assert cols["t_s"][-1] >= newest - 0.1, (cols["t_s"][-1], newest)
    # and offboard plot reads the truncated log
    p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "plot", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "error.png").exists()


def test_plot_reads_a_truncated_log(tmp_path: Path) -> None:
    rows = ["t_s,x_m,y_m,z_m,xd_m,yd_m,zd_m,err_m,thrust_n,m_hat_kg,m_true_kg"]
    for i in range(50):
        t = 0.01 * i
        rows.append(f"{t},{t},0,-1,{t},0,-1.1,0.1,2.0,0.2,0.2")
    text = "\n".join(rows) + "\n" + "0.5,0.5,0,-1,0.5"  # killed mid-line
    (tmp_path / "flight.csv").write_text(text)
    p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "plot", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert len(read_csv(tmp_path / "flight.csv")["t_s"]) == 50
