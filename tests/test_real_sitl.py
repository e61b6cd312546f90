"""The full flight against REAL autopilot SITLs built from public source (docs/real-sitl.md).

Skipped unless an environment variable points at the binary:

* ``OFFBOARD_PX4_SITL``: PX4's ``build/px4_sitl_default/bin/px4`` (SIH, ``sihsim_quadx``);
* ``OFFBOARD_ARDUCOPTER_SITL``: ArduPilot's ``build/sitl/bin/arducopter``, with
  ``OFFBOARD_ARDUCOPTER_DEFAULTS`` (default: ``../../../Tools/autotest/default_params/
  copter.parm`` next to the binary).

Each test starts the autopilot (kept outside the repository, in a temporary directory),
flies ``offboard run`` with the bundled mission for it (offboard / GUIDED_NOGPS, arm,
lift-off, a 1 m circle at 0.3 m/s, land, disarm) and scores the flight twice: by the app's
summary, and independently by a second listener on the autopilot's ground-station link,
whose LOCAL_POSITION_NED (the autopilot's own estimate) is compared with the reference the
app flew (``flight.csv``). The bars are issue 11's: steady mean error <= 0.03 m, tilt RMS
< 5 deg, the rate command at its clip < 1 % of the time, m_hat within 5 % of the vehicle's
mass, disarmed at the end.
"""

from __future__ import annotations

import bisect
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.log import read_csv

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "configs" / "missions"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


class Listener(threading.Thread):
    """A second MAVLink client on the autopilot's GCS link: records its own estimate."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url, source_system=254, source_component=190)
        self.pos: list[tuple[float, float, float, float]] = []  # (t_s, x, y, z)
        self.armed = False
        self.stop = False

    def run(self) -> None:
        asked = 0.0
        while not self.stop:
            m = self.conn.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True,
                                     timeout=0.5)
            now = time.monotonic()
            if m is not None and m.get_srcSystem() == 1 and not self.pos and now - asked > 2.0:
                # ArduCopter streams nothing on a second serial port unless asked (SRn_*
                # rates): LOCAL_POSITION_NED at 20 Hz on this link, as a GCS would
                asked = now
                self.conn.mav.command_long_send(1, 1, 511, 0, 32, 50_000, 0, 0, 0, 0, 0)
            if m is None:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                self.pos.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))
            elif m.get_srcComponent() == 1 and m.autopilot != 8:
                self.armed = bool(m.base_mode & 128)

    def close(self) -> None:
        self.stop = True
        self.join(2.0)
        self.conn.close()


def _independent_error(out: Path, listener: Listener) -> float:
    """Mean distance between the autopilot's own position estimate and the app's reference
    over the last 10 s of tracking (flight.csv phase 2, vehicle clock)."""
    cols = read_csv(out / "flight.csv")
    track = [i for i, ph in enumerate(cols["phase"]) if ph == 2]
    assert track, "no tracking phase in flight.csv"
    t = [cols["t_s"][i] for i in track]
    ref = [(cols["xd_m"][i], cols["yd_m"][i], cols["zd_m"][i]) for i in track]
    t_end = t[-1]
    errs = []
    for ts, x, y, z in listener.pos:
        if not t_end - 10.0 <= ts <= t_end:
            continue
        k = min(len(t) - 1, bisect.bisect_left(t, ts))
        errs.append(math.dist((x, y, z), ref[k]))
    assert errs, "the listener saw no LOCAL_POSITION_NED in the window"
    return sum(errs) / len(errs)


def _sih_truth(ulg: Path, out: Path) -> dict[str, float]:
    """PX4 SIH's ground truth from its log (``vehicle_local_position_groundtruth``, published by
    ``Sih::publish_ground_truth``, sih.cpp) against the reference and against EKF2's estimate
    (``vehicle_local_position``, what ODOMETRY carries), over the last 10 s of tracking.

    The two frames' origins differ by a constant (EKF2 sets its origin at its first GNSS fix):
    the truth is moved into EKF2's frame by their mean difference over the app's first second,
    on the ground before arming. Times: both are PX4's uptime (the app logs the vehicle clock).
    """
    ulog_mod = pytest.importorskip("pyulog", reason="pyulog (PX4's log reader) is not installed")
    u = ulog_mod.ULog(str(ulg), ["vehicle_local_position_groundtruth", "vehicle_local_position"])
    topic = {d.name: d.data for d in u.data_list}
    gt, lp = topic["vehicle_local_position_groundtruth"], topic["vehicle_local_position"]
    tg, tl = gt["timestamp"] * 1e-6, lp["timestamp"] * 1e-6
    truth = np.stack([gt[c] for c in "xyz"], 1)
    est = np.stack([np.interp(tg, tl, lp[c]) for c in "xyz"], 1)  # at the truth's times
    cols = {k: np.asarray(v) for k, v in read_csv(out / "flight.csv").items()}
    t0 = cols["t_s"][0]
    first = (tg >= t0) & (tg <= t0 + 1.0)
    assert first.any(), "the ground truth does not cover the flight's first second"
    off = (est[first] - truth[first]).mean(0)
    track = cols["phase"] == 2
    tt = cols["t_s"][track]
    ref = np.stack([cols[k][track] for k in ("xd_m", "yd_m", "zd_m")], 1)
    win = (tg >= tt[-1] - 10.0) & (tg <= tt[-1])
    assert win.any(), "no ground truth in the last 10 s of tracking"
    g = truth[win] + off
    k = np.minimum(len(tt) - 1, np.searchsorted(tt, tg[win]))  # as _independent_error
    return {"truth_ss_mean_err_m": float(np.linalg.norm(g - ref[k], axis=1).mean()),
            "estimate_minus_truth_mean_m": float(np.linalg.norm(g - est[win], axis=1).mean()),
            "origin_offset_m": float(np.linalg.norm(off))}


def _fly(mission: Path, url: str, out: Path, timeout_s: float = 300.0) -> dict[str, Any]:
    p = subprocess.run([sys.executable, "-m", "offboard_lab.cli", "run", str(mission),
                        "--connect", url, "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=timeout_s)
    s = json.loads((out / "summary.json").read_text())
    s["_code"], s["_stderr"], s["_out"] = p.returncode, p.stderr[-3000:], str(out)
    return s


def _assert_bars(s: dict[str, Any], independent_err_m: float, mass_kg: float) -> None:
    report = {k: s.get(k) for k in ("exit_reason", "ss_mean_err_m", "tilt_rms_deg",
                                    "rate_clip_share", "m_hat_final_kg", "state_rate_hz")}
    report["independent_ss_mean_err_m"] = independent_err_m
    report.update(s.get("_truth", {}))
    # what was measured, pass or fail, beside the flight's log (docs/real-sitl.md quotes it)
    (Path(s["_out"]) / "bars.json").write_text(json.dumps(report, indent=1))
    assert s["_code"] == 0, report
    assert s["ss_mean_err_m"] <= 0.03 and independent_err_m <= 0.03, report
    assert s["tilt_rms_deg"] < 5.0 and s["rate_clip_share"] < 0.01, report
    assert abs(s["m_hat_final_kg"] - mass_kg) <= 0.05 * mass_kg, report
    truth = s.get("_truth", {}).get("truth_ss_mean_err_m")
    if truth is not None:  # PX4 SIH: the vehicle itself, not its estimate
        assert truth <= 0.03, report


@pytest.fixture
def px4(tmp_path: Path) -> Any:
    exe = os.environ.get("OFFBOARD_PX4_SITL")
    if not exe:
        pytest.skip("OFFBOARD_PX4_SITL is not set (path to PX4's build/px4_sitl_default/"
                    "bin/px4; docs/real-sitl.md builds it)")
    build = Path(exe).resolve().parent.parent
    rootfs = tmp_path / "rootfs"
    # a copy of the build's rootfs without its state (parameters, dataman, logs, instance
    # directories of earlier runs), so each flight starts from the default parameters
    shutil.copytree(build / "rootfs", rootfs, symlinks=True,
                    ignore=shutil.ignore_patterns("parameters*.bson", "dataman", "eeprom",
                                                  "log", "etc", "[0-9]*"))
    env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim")
    # `px4 -d` with no path runs in the BUILD rootfs whatever cwd is (platforms/posix/src/px4/
    # common/main.cpp); `-w DIR <build>/etc` makes it work in the copy (its log/*.ulg too)
    log = (tmp_path / "px4.log").open("w")
    proc = subprocess.Popen([exe, "-d", "-w", str(rootfs), str(build / "etc")], cwd=rootfs,
                            env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL)
    time.sleep(15.0)  # estimator settles; the app itself may start any time (one clock)
    yield proc
    proc.terminate()
    proc.wait(10)
    log.close()
    # it really ran in the copy: its flight log is there
    assert list(rootfs.glob("log/*/*.ulg")), f"no PX4 log under {rootfs}"


@pytest.fixture
def arducopter(tmp_path: Path) -> Any:
    exe = os.environ.get("OFFBOARD_ARDUCOPTER_SITL")
    if not exe:
        pytest.skip("OFFBOARD_ARDUCOPTER_SITL is not set (path to ArduPilot's "
                    "build/sitl/bin/arducopter; docs/real-sitl.md builds it)")
    defaults = os.environ.get("OFFBOARD_ARDUCOPTER_DEFAULTS") or str(
        Path(exe).resolve().parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm")
    proc = subprocess.Popen([exe, "--model", "quad", "-I0", "--home",
                             "-35.363261,149.165230,584,0", "--defaults", defaults,
                             "--serial0", "tcp:0", "--serial1", "tcp:2"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL)
    time.sleep(45.0)  # its EKF needs about 40 s before LOCAL_POSITION_NED exists
    yield proc
    proc.terminate()
    proc.wait(10)


def _flight(tmp_path: Path, listen_url: str, mission: str, url: str, mass_kg: float,
            truth: Any = None) -> None:
    listener = Listener(listen_url)
    listener.start()
    try:
        s = _fly(MISSIONS / mission, url, tmp_path / "out")
        time.sleep(2.0)
        err = _independent_error(tmp_path / "out", listener)
        assert not listener.armed, "left armed"
    finally:
        listener.close()
    if truth is not None:
        s["_truth"] = truth()
    _assert_bars(s, err, mass_kg)


def test_px4_sih_full_flight(px4: Any, tmp_path: Path) -> None:
    # PX4 sends its GCS link to 14550, the companion link to 14540

    def truth() -> dict[str, float]:
        logs = sorted((tmp_path / "rootfs").glob("log/*/*.ulg"))
        assert logs, "no PX4 log to read SIH's ground truth from"
        return _sih_truth(logs[-1], tmp_path / "out")

    _flight(tmp_path, "udpin:127.0.0.1:14550", "px4_sih.yaml", "udpin:127.0.0.1:14540", 1.0,
            truth)


def test_arducopter_full_flight(arducopter: Any, tmp_path: Path) -> None:
    # SERIAL1 (TCP 5762) for the listener, SERIAL0 (5760) for the app
    _flight(tmp_path, "tcp:127.0.0.1:5762", "arducopter_sitl.yaml", "tcp:127.0.0.1:5760", 3.0)
