"""The autopilot's parameters read at connection and what the app makes of them (issue 11
items 3-5): the hover-throttle thrust calibration, the rate loop's time constant and its
shaping, the companion-loss failsafe; against the autopilots' formulas (pure), through the
state machine, through ``offboard check --connect`` over UDP against the bundled SITL in a
second process, and (env-gated) against the real PX4 SIH and ArduCopter SITL binaries.
"""

from __future__ import annotations

import math
import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.autopilot_failsafe import LAST_SETPOINT_MAX_S, failsafe_of
from offboard.autopilot_params import (
    ARDUCOPTER_PARAMS,
    PX4_PARAMS,
    VehicleHint,
    curve_share,
    derive,
    expo_actuator,
    names_to_read,
)
from offboard.config import load_mission
from offboard.link.protocol import param_from_wire, param_to_wire
from offboard.mission.actions import RequestMessage, RequestParam, SendCommandLong
from offboard.mission.fsm import MissionFSM
from offboard.mission.observe import AutopilotVersion, Heartbeat, Observation, ObservationBuilder
from offboard.mission.params import ParamReader, calibrated
from offboard.mission.step import Outcome, Phase
from offboard.preflight import check
from offboard_lab.demo import free_udp_port, stop_child

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "configs" / "missions"
PLANT = ROOT / "configs" / "plants" / "demo.yaml"
G0 = 9.80665  # ArduPilot's GRAVITY_MSS

# what the real binaries serve (docs/real-sitl.md, "Parameters read at connection")
AC48 = {"ATC_RAT_RLL_P": 0.135, "ATC_RAT_RLL_I": 0.135, "ATC_RAT_RLL_D": 0.0036,
        "ATC_RAT_RLL_FLTT": 20.0, "ATC_RAT_PIT_P": 0.135, "ATC_RAT_PIT_FLTT": 20.0,
        "ATC_ACC_R_MAX": 1100.0, "ATC_ACC_P_MAX": 1100.0, "ATC_INPUT_TC": 0.15,
        "ATC_ANGLE_BOOST": 1.0, "ATC_RATE_FF_ENAB": 1.0, "ATC_ANG_RLL_P": 4.5,
        "ATC_ANG_PIT_P": 4.5, "ACRO_RP_RATE_TC": 0.0, "SCHED_LOOP_RATE": 400.0,
        "MOT_THST_HOVER": 0.39, "MOT_THST_EXPO": 0.65, "MOT_SPIN_MIN": 0.15,
        "MOT_SPIN_MAX": 0.95, "MOT_HOVER_LEARN": 2.0, "GUID_TIMEOUT": 3.0, "GUID_OPTIONS": 0.0,
        "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0, "FS_OPTIONS": 16.0,
        "MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0}
PX4MAIN = {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
           "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_D": 0.003,
           "MC_PITCHRATE_K": 1.0, "MPC_THR_HOVER": 0.5, "THR_MDL_FAC": 0.0,
           "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0, "COM_RCL_EXCEPT": 0.0,
           "NAV_RCL_ACT": 2.0}
# the real models: ArduCopter --model quad (SIM_Frame: 3.0 kg, plus frame, motors at 0.35 m,
# I = m/4 (0.175 m)^2; roll 1 -> two motors +-0.5 of 75.4/4 N); PX4 SIH quadx (SIH_MASS 1,
# SIH_IXX 0.025, SIH_L_ROLL 0.2, SIH_T_MAX 5 N; normalized roll 1 -> four motors +-0.707)
AC_QUAD = VehicleHint(m_min_kg=2.4, m_max_kg=3.45, hover_mass_kg=3.0, g_m_s2=G0,
                      j_kg_m2=(0.02297, 0.02297, 0.04594), torque_max_nm=(6.60, 6.60, 1.0),
                      companion_sysid=1, rate_clip_rad_s=2.0)
SIH = VehicleHint(m_min_kg=0.8, m_max_kg=1.15, hover_mass_kg=1.0, g_m_s2=9.8,
                  j_kg_m2=(0.025, 0.025, 0.03), torque_max_nm=(2.83, 2.83, 0.4),
                  companion_sysid=1, rate_clip_rad_s=2.0)


# ============================================================================ thrust
def test_arducopter_thrust_curve_at_expo_0_65() -> None:
    """MOT_THST_HOVER is in the linearized thrust: Thrust_Linearization::thrust_to_actuator
    maps a thrust T to actuator a = SPIN_MIN + (SPIN_MAX - SPIN_MIN) r with (1-e) r + e r^2
    = T, and the SITL's motor (SIM_Motor::calc_thrust, thrust ~ (1-e) c + e c^2 with c the
    command between SPIN_MIN and SPIN_MAX) gives back T of its full thrust. So T(u) = u T_max
    and T_max = m g / MOT_THST_HOVER: 3.0 kg at 0.39 is 75.4 N."""
    e, s0, s1 = 0.65, 0.15, 0.95
    for u in (0.05, 0.2, 0.39, 0.6, 1.0):
        a = expo_actuator(u, e, s0, s1)
        c = (a - s0) / (s1 - s0)  # SIM_Motor::pwm_to_command
        assert (1 - e) * c + e * c * c == pytest.approx(u, abs=1e-12)
    r = ((e - 1) + math.sqrt((1 - e) ** 2 + 4 * e * 0.39)) / (2 * e)
    assert expo_actuator(0.39, e, s0, s1) == pytest.approx(s0 + (s1 - s0) * r)
    assert expo_actuator(0.39, e, s0, s1) == pytest.approx(0.5907, abs=1e-4)
    f = derive("ardupilot", AC48, AC_QUAD, (4, 8, 0))
    assert f.thrust_max_n == pytest.approx(3.0 * G0 / 0.39) == pytest.approx(75.43, abs=0.01)
    assert f.thrust_max_range_n == pytest.approx((2.4 * G0 / 0.39, 3.45 * G0 / 0.39))
    assert any("0.5907" in x for x in f.thrust_lines)
    assert expo_actuator(0.3, 0.0, 0.0, 1.0) == 0.3  # expo 0: linear


def test_px4_hover_thrust_and_default_warning() -> None:
    """MPC_THR_HOVER 0.5 (PX4's default; SIH's true hover is 9.8 / 20 = 0.49): 19.6 N for
    1 kg against SIH's 4 x 5 N; the default is flagged as maybe untuned."""
    f = derive("px4", PX4MAIN, SIH, (1, 17, 0))
    assert f.thrust_max_n == pytest.approx(19.6)
    assert any("PX4's default" in w for w in f.warnings)
    tuned = derive("px4", {**PX4MAIN, "MPC_THR_HOVER": 0.49}, SIH, (1, 17, 0))
    assert tuned.thrust_max_n == pytest.approx(20.0)
    assert not any("PX4's default" in w for w in tuned.warnings)


def test_hover_thrust_through_a_quadratic_mission_curve() -> None:
    h = VehicleHint(m_min_kg=0.1, m_max_kg=0.3, hover_mass_kg=0.2, thrust_curve="quadratic",
                    thrust_curve_quad_a=0.5)
    f = derive("px4", {**PX4MAIN, "MPC_THR_HOVER": 0.4}, h, (1, 17, 0))
    assert curve_share(0.4, "quadratic", 0.5) == pytest.approx(0.5 * 0.16 + 0.5 * 0.4)
    assert f.thrust_max_n == pytest.approx(0.2 * 9.8 / 0.28)
    assert any("quadratic" in w for w in f.warnings)


def test_calibration_needs_the_hover_throttle() -> None:
    h = VehicleHint(m_min_kg=0.1, m_max_kg=0.3, calibrate=True)
    f = derive("ardupilot", {"GUID_TIMEOUT": 3.0}, h, (4, 8, 0))
    assert not f.ok and "MOT_THST_HOVER could not be read" in f.refusals[0]
    assert not f.calibrated
    f = derive("ardupilot", {"GUID_TIMEOUT": 3.0, "MOT_THST_HOVER": 0.2}, h, (4, 8, 0))
    assert f.ok and f.calibrated and f.hover_mass_kg == pytest.approx(0.2)  # middle
    assert f.thrust_max_n == pytest.approx(0.2 * 9.8 / 0.2)


# ============================================================================ rate loop
def test_px4_rate_loop_time_constant() -> None:
    """RateControl::update: torque = K (P e - D dw/dt + I) + FF w_sp on J dw/dt = torque_max
    torque; P and D: (1 + b K D) dw/dt = b K P e, so tau = (1 + b K D) / (b K P)."""
    f = derive("px4", PX4MAIN, SIH, (1, 17, 0))
    b = 2.83 / 0.025
    assert f.rate_loop_tau_s == pytest.approx((1 + b * 0.003) / (b * 0.15))
    assert f.rate_loop_tau_s == pytest.approx(0.0789, abs=1e-4)
    k2 = derive("px4", {**PX4MAIN, "MC_ROLLRATE_K": 2.0, "MC_PITCHRATE_K": 2.0}, SIH,
                (1, 17, 0))
    assert k2.rate_loop_tau_s == pytest.approx((1 + b * 2 * 0.003) / (b * 2 * 0.15))
    assert derive("px4", PX4MAIN, VehicleHint(0.8, 1.15), (1, 17, 0)).rate_loop_tau_s is None


def test_arducopter_rate_path_time_constant_and_shaping() -> None:
    """attitude_command_model: first order with ACRO_RP_RATE_TC (0: 10 loop periods, 25 ms
    at 400 Hz) below acc tc, ATC_ACC_R_MAX above; the PID's target filter FLTT 20 Hz; the
    PID with D on the error has the mean delay 1 / (b P)."""
    f = derive("ardupilot", AC48, AC_QUAD, (4, 8, 0))
    b = 6.60 / 0.02297
    want = 10 / 400 + 1 / (2 * math.pi * 20) + 1 / (b * 0.135)
    assert f.rate_loop_tau_s == pytest.approx(want)
    assert f.rate_loop_tau_s == pytest.approx(0.0588, abs=2e-4)
    assert any("19.2 rad/s^2" in w and "0.104 s" in w for w in f.warnings)
    assert any("attitude target" in w for w in f.warnings)
    assert any("ATC_ANGLE_BOOST = 1" in w for w in f.warnings)
    tc = derive("ardupilot", {**AC48, "ACRO_RP_RATE_TC": 0.1}, AC_QUAD, (4, 8, 0))
    assert tc.rate_loop_tau_s == pytest.approx(want - 0.025 + 0.1)
    noff = derive("ardupilot", {**AC48, "ATC_RATE_FF_ENAB": 0.0}, AC_QUAD, (4, 8, 0))
    assert noff.rate_loop_tau_s == pytest.approx(want - 0.025 + 1 / 4.5)
    assert any("ATC_RATE_FF_ENAB = 0" in w for w in noff.warnings)
    # 4.5 writes ATC_ACC_*_MAX in cdeg/s^2
    old = derive("ardupilot", {**AC48, "ATC_ACC_R_MAX": 110000.0}, AC_QUAD, (4, 5, 0))
    assert any("1100 deg/s^2" in x for x in old.rate_lines)


# ============================================================================ failsafe
@pytest.mark.parametrize(("dialect", "version", "params", "ok", "text"), [
    ("px4", (1, 17, 0), {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "NAV_RCL_ACT": 2}, True,
     "without RC NAV_RCL_ACT = 2: Return"),
    ("px4", (1, 17, 0), {"COM_OF_LOSS_T": 10.0, "COM_OBL_RC_ACT": 4}, False,
     "COM_OF_LOSS_T = 10 s"),
    ("px4", (1, 17, 0), {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 6}, True, "Terminate"),
    ("px4", (1, 13, 3), {"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": 0, "COM_OBL_RC_ACT": 0}, True,
     "COM_OBL_ACT = 0: Land"),
    ("px4", (1, 13, 3), {"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": -1, "COM_OBL_RC_ACT": 0}, False,
     "COM_OBL_ACT = -1 (Disabled)"),
    ("px4", (1, 13, 3), {"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": 0, "COM_OBL_RC_ACT": -1}, False,
     "COM_OBL_RC_ACT = -1 (Disabled)"),
    ("px4", None, {"COM_OBL_RC_ACT": 0}, False, "COM_OF_LOSS_T could not be read"),
    ("ardupilot", (4, 8, 0), {"GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 0}, True,
     "levels and hovers"),
    ("ardupilot", (4, 8, 0), {"GUID_TIMEOUT": 10.0, "FS_GCS_ENABLE": 5}, False,
     "GUID_TIMEOUT = 10 s"),
    ("ardupilot", (4, 8, 0), {"GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 5, "MAV_GCS_SYSID": 1,
                              "FS_GCS_TIMEOUT": 5.0}, True, "after 5 s Land"),
    ("ardupilot", (4, 5, 0), {"GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 5, "SYSID_MYGCS": 255},
     True, "levels and hovers"),
    ("ardupilot", None, {}, False, "GUID_TIMEOUT could not be read"),
])
def test_failsafe_verdicts(dialect: str, version: Any, params: dict, ok: bool,
                           text: str) -> None:
    fs = failsafe_of(dialect, {k: float(v) for k, v in params.items()}, version, 1, 2.0)
    assert (not fs.refusals) is ok, fs
    assert text in " ".join((fs.summary, *fs.refusals, *fs.lines, *fs.warnings)), fs


def test_failsafe_details() -> None:
    assert LAST_SETPOINT_MAX_S == 5.0
    fs = failsafe_of("px4", {"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": -1.0}, (1, 13, 3))
    assert fs.last_setpoint_s == math.inf
    fs = failsafe_of("px4", {"COM_OF_LOSS_T": 0.0, "COM_OBL_RC_ACT": 0.0}, (1, 17, 0))
    assert not fs.refusals and "neither be entered nor kept" in fs.warnings[0]
    fs = failsafe_of("ardupilot", {"GUID_TIMEOUT": 0.0}, (4, 8, 0))
    assert fs.last_setpoint_s == 0.1  # MAX(GUID_TIMEOUT, 0.1)
    # the GCS range covers the companion's sysid: the GCS failsafe lands it
    fs = failsafe_of("ardupilot", {"GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 5.0,
                                   "MAV_GCS_SYSID": 200.0, "MAV_GCS_SYSID_HI": 255.0},
                     (4, 8, 0), companion_sysid=245)
    assert not fs.warnings and "Land" in fs.summary
    # version unknown: COM_OBL_ACT answered means 1.13 rules
    fs = failsafe_of("px4", {"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": 2.0}, None)
    assert "1.13" in fs.lines[0] and "Return" in fs.summary
    # a rate clip turns into an angle over a long loss time
    fs = failsafe_of("px4", {"COM_OF_LOSS_T": 2.0, "COM_OBL_RC_ACT": 4.0}, (1, 17, 0), 1, 1.0)
    assert "115 deg" in fs.warnings[0]


def test_names_by_version() -> None:
    assert "COM_OBL_ACT" in names_to_read("px4", (1, 13, 3))
    assert "COM_OBL_ACT" not in names_to_read("px4", (1, 15, 0))
    assert "MPC_USE_HTE" not in names_to_read("px4", (1, 17, 0))
    assert "SYSID_MYGCS" in names_to_read("ardupilot", (4, 5, 0))
    assert "MAV_GCS_SYSID" not in names_to_read("ardupilot", (4, 5, 0))
    assert "SYSID_MYGCS" not in names_to_read("ardupilot", (4, 8, 0))
    assert set(names_to_read("px4")) == set(PX4_PARAMS)
    assert set(names_to_read("ardupilot")) == set(ARDUCOPTER_PARAMS)
    assert all(len(n) <= 16 for n in (*PX4_PARAMS, *ARDUCOPTER_PARAMS))


def test_the_sitl_serves_every_name_read() -> None:
    from sitl.autopilot import param_table
    from sitl.rate_loop import RateLoopParams

    for dialect, v in (("px4", (1, 13, 3)), ("px4", (1, 17, 0)), ("ardupilot", (4, 5, 0)),
                       ("ardupilot", (4, 8, 0))):
        served = {p.name: p.default for p in param_table(dialect, RateLoopParams(), v)}
        assert set(names_to_read(dialect, v)) <= set(served), (dialect, v)
    px = {p.name: p.default for p in param_table("px4", RateLoopParams(), (1, 17, 0))}
    assert (px["MC_ROLLRATE_K"], px["MC_ROLLRATE_MAX"], px["MPC_THR_HOVER"]) == (1, 220, 0.5)
    ac = {p.name: p.default for p in param_table("ardupilot", RateLoopParams(), (4, 8, 0))}
    assert (ac["MOT_SPIN_MAX"], ac["ATC_RAT_RLL_FLTT"], ac["ATC_RAT_YAW_FLTE"],
            ac["FS_OPTIONS"], ac["SCHED_LOOP_RATE"], ac["MAV_GCS_SYSID_HI"]) == (
        0.95, 20.0, 2.5, 16.0, 400.0, 0.0)


def test_px4_rate_k_scales_the_sitl_rate_loop() -> None:
    """MulticopterRateControl::parameters_updated: the gains are K x (P, I, D)."""
    from sitl.autopilot import make_autopilot
    from sitl.dynamics import Plant
    from sitl.plantconfig import autopilot_config, load_plant

    pc = load_plant(PLANT)
    ap = make_autopilot(Plant(pc.params, s=pc.initial_state), autopilot_config(pc, "px4"))
    kp, ki = ap._rate.params.kp[0], ap._rate.params.ki[0]
    assert ap.param_set("MC_ROLLRATE_K", 2.0)
    assert ap._rate.params.kp[0] == pytest.approx(2 * kp)
    assert ap._rate.params.ki[0] == pytest.approx(2 * ki)
    assert ap._rate.params.kp[1] == pytest.approx(kp)


# ============================================================================ wire, reader
def test_params_decoded_bytewise_for_px4_and_cast_for_ardupilot() -> None:
    raw5 = param_to_wire(5, 6, True)
    assert raw5 == pytest.approx(7.0e-45, rel=0.01)
    assert param_from_wire(raw5, 6, True) == 5.0
    assert param_from_wire(param_to_wire(-1, 6, True), 6, True) == -1.0
    assert param_from_wire(0.35, 9, True) == pytest.approx(0.35)  # REAL32 as is
    assert param_from_wire(3.0, 6, False) == 3.0  # ArduPilot: cast

    class Msg:
        def __init__(self, t: str, **kw: Any) -> None:
            self._t = t
            self.__dict__.update(kw)

        def get_type(self) -> str:
            return self._t

    for autopilot, wire, want in ((12, struct.unpack("<f", struct.pack("<i", 3))[0], 3.0),
                                  (3, 3.0, 3.0)):
        ob = ObservationBuilder()
        ob.observe(Msg("HEARTBEAT", autopilot=autopilot, base_mode=0, custom_mode=0,
                       system_status=3, type=2), 0.0)
        ob.observe(Msg("PARAM_VALUE", param_id=b"NAV_RCL_ACT\0", param_value=wire,
                       param_type=6), 0.0)
        ob.observe(Msg("PARAM_ERROR", param_id="NO_SUCH", error=2), 0.0)
        o = ob.build(0.1)
        assert o.param_values == {"NAV_RCL_ACT": want} and o.param_errors == {"NO_SUCH": 2}
        assert ob.build(0.2).param_values == {}


def test_param_reader_retries_and_stops() -> None:
    r = ParamReader(("A", "B", "C", "D"), tries=3, interval_s=0.5, burst=3)
    out: list[Any] = []
    assert not r.update(0.0, {}, {}, out)
    assert out == [RequestParam("A"), RequestParam("B"), RequestParam("C")]
    out = []
    assert not r.update(0.1, {"A": 1.0, "Z": 9.0}, {"B": 2}, out)
    assert out == [RequestParam("D")]  # C waits for its interval, D's first try
    t = 0.1
    while not r.update(t, {}, {}, out):
        t += 0.05
        assert t < 5.0
    assert r.values == {"A": 1.0} and r.errors == {"B": 2}
    assert r.missing == ("B", "C", "D")
    assert sum(1 for a in out if a == RequestParam("C")) == 2  # three tries in all
    assert t == pytest.approx(0.6 + 0.5 + 0.5, abs=0.06)  # D's last try, then its interval


# ============================================================================ state machine
class _Fake:
    """Answers parameter reads from ``params`` (PARAM_ERROR for others) and acks commands."""

    def __init__(self, params: dict[str, float], autopilot: int = 12) -> None:
        self.params, self.autopilot = params, autopilot
        self.values: dict[str, float] = {}
        self.errors: dict[str, int] = {}
        self.acks: list[tuple[int, int]] = []
        self.sent: list[Any] = []
        self.version: AutopilotVersion | None = None
        self.events: list[str] = []

    def handle(self, a: Any) -> None:
        self.sent.append(a)
        if isinstance(a, RequestParam):
            if a.name in self.params:
                self.values[a.name] = self.params[a.name]
            else:
                self.errors[a.name] = 2
        elif isinstance(a, SendCommandLong):
            self.acks.append((a.command, 0))
            if isinstance(a, RequestMessage):
                v = 0x010D0300 if self.autopilot == 12 else 0x04080000
                self.version = AutopilotVersion(v, 16 if self.autopilot == 12 else 0)

    def run(self, fsm: MissionFSM, until: Phase, max_s: float = 20.0) -> Any:
        t = 0.0
        while t < max_s:
            t += 0.02
            obs = Observation(now_s=t, heartbeat=Heartbeat(self.autopilot, 1, 0),
                              heartbeat_rx_s=t, autopilot_version=self.version,
                              acks=tuple(self.acks), param_values=dict(self.values),
                              param_errors=dict(self.errors), state_time_s=t + 1000.0,
                              state_rx_s=t, pos_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0,
                              landed_state=1)
            self.acks, self.values, self.errors = [], {}, {}
            st = fsm.step(obs)
            self.events += st.events
            for a in st.actions:
                self.handle(a)
            if st.phase is until or st.done:
                return st
        raise AssertionError(f"stuck in {fsm.phase}")


def _mission(tmp_path: Path, src: str = "demo.yaml", **vehicle: Any) -> Any:
    d = yaml.safe_load((MISSIONS / src).read_text())
    d["vehicle"].update(vehicle)
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    return load_mission(f)


def test_fsm_reads_params_before_any_other_command(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    fake = _Fake({"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": 0.0, "COM_OBL_RC_ACT": 0.0,
                  "MPC_THR_HOVER": 0.245, "MC_ROLLRATE_P": 0.26, "MC_PITCHRATE_P": 0.26})
    fsm = MissionFSM(m, check(m, n_samples=200), read_params=True)
    st = fake.run(fsm, Phase.REQUEST_STREAMS)
    assert not st.done
    kinds = [type(a).__name__ for a in fake.sent]
    first_cmd = next(i for i, a in enumerate(fake.sent) if isinstance(a, SendCommandLong)
                     and not isinstance(a, RequestMessage))
    assert all(k == "RequestParam" for k in kinds[1:first_cmd]), kinds[:first_cmd]
    assert {a.name for a in fake.sent if isinstance(a, RequestParam)} == \
        set(names_to_read("px4", (1, 13, 3)))
    f = fsm.autopilot_facts
    assert f is not None and f.ok and f.version == (1, 13, 3)
    assert f.thrust_max_n == pytest.approx(0.2 * 9.8 / 0.245)
    assert not f.calibrated and fsm.mission is m  # not asked: the mission's 8 N stays
    assert "failsafe: PX4 flies the last setpoint for 1 s, then without RC COM_OBL_ACT = 0: " \
        "Land; with RC COM_OBL_RC_ACT: Position mode" in fake.events
    assert any(e.startswith("autopilot parameters: 6 read") for e in fake.events), fake.events


def test_fsm_refuses_a_failsafe_where_nothing_happens(tmp_path: Path) -> None:
    m = _mission(tmp_path)
    fake = _Fake({"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": -1.0, "COM_OBL_RC_ACT": 0.0})
    fsm = MissionFSM(m, check(m, n_samples=200), read_params=True)
    st = fake.run(fsm, Phase.DONE)
    assert st.done and st.exit_code == 2 and st.outcome is Outcome.PREFLIGHT_REFUSED
    assert "COM_OBL_ACT = -1 (Disabled)" in st.exit_reason
    assert not [a for a in fake.sent if isinstance(a, SendCommandLong)
                and not isinstance(a, RequestMessage)]


def test_fsm_calibrates_the_thrust_from_the_hover_throttle(tmp_path: Path) -> None:
    m = _mission(tmp_path, thrust_max_n=None, thrust_calibration="hover", hover_mass_kg=0.2)
    pre = check(m, n_samples=200)
    assert pre.ok and pre.thrust_max_n is None and any("thrust_calibration" in w
                                                       for w in pre.warnings)
    fake = _Fake({"GUID_TIMEOUT": 3.0, "MOT_THST_HOVER": 0.245}, autopilot=3)
    fsm = MissionFSM(m, pre, read_params=True)
    fake.run(fsm, Phase.REQUEST_STREAMS)
    assert fsm.mission is not m
    assert fsm.mission.vehicle.thrust_max_n == pytest.approx(8.0)
    assert fsm.mission.thrust_curve.thrust_max_n == pytest.approx(8.0)
    assert fsm.preflight.thrust_max_n == pytest.approx(8.0) and fsm.preflight.ok
    assert fsm.autopilot_facts is not None and fsm.autopilot_facts.calibrated
    assert calibrated(m, fsm.autopilot_facts).vehicle.thrust_max_n == pytest.approx(8.0)


# ============================================================================ two processes
def _plant(tmp_path: Path, dialect: str, **params: float) -> Path:
    d = yaml.safe_load(PLANT.read_text())
    d["autopilot"]["dialect"] = dialect
    d["autopilot"]["params"] = {**d["autopilot"]["params"], **params}
    f = tmp_path / f"plant_{dialect}.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


def _check_live(tmp_path: Path, plant: Path, dialect: str, mission: Path,
                ) -> subprocess.CompletedProcess[str]:
    app, sitl = free_udp_port(), free_udp_port()
    child = subprocess.Popen(
        [sys.executable, "-m", "offboard_lab.cli", "sitl", "--plant", str(plant), "--connect",
         f"udpout:127.0.0.1:{app}", "--bind", f"127.0.0.1:{sitl}", "--autopilot", dialect,
         "--duration", "60", "--quiet"], stdin=subprocess.DEVNULL)
    try:
        return subprocess.run([sys.executable, "-m", "offboard", "check", str(mission),
                               "--connect", f"udpin:127.0.0.1:{app}"],
                              capture_output=True, text=True, timeout=60)
    finally:
        stop_child(child)


def _mission_file(tmp_path: Path, **vehicle: Any) -> Path:
    d = yaml.safe_load((MISSIONS / "demo.yaml").read_text())
    d["vehicle"].update(vehicle)
    f = tmp_path / "mission.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


@pytest.mark.slow
@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_check_connect_against_the_bundled_sitl(tmp_path: Path, dialect: str) -> None:
    """``offboard check --connect``: the parameters read over UDP from the SITL in a second
    process, the hover calibration (the plant's tuned / learned hover throttle: 0.2 kg at
    0.245 of 8 N), the rate loop from the plant's gains, the failsafe, exit 0."""
    plant = _plant(tmp_path, dialect, MPC_THR_HOVER=0.245, MOT_THST_HOVER=0.245)
    mission = _mission_file(tmp_path, thrust_max_n=None, thrust_calibration="hover",
                            hover_mass_kg=0.2)
    p = _check_live(tmp_path, plant, dialect, mission)
    out = p.stdout
    assert p.returncode == 0, out + p.stderr
    assert "thrust_max_n from the hover throttle: 8 N (used: vehicle.thrust_calibration: hover)" \
        in out
    assert "maximum thrust from: mission" in out and "check: OK" in out
    # the plant's rate loop: kp 40, kd 0.7 (J-scaled) -> (1 + kd) / kp = 0.0425 s (PX4);
    # ArduCopter adds its shaping 25 ms and FLTT's 8 ms to 1 / kp
    tau = "0.0425 s" if dialect == "px4" else f"{0.025 + 1 / (2 * math.pi * 20) + 1 / 40:.4f} s"
    assert f"rate_loop_tau_s: {tau}" in out, out
    fs = ("PX4 flies the last setpoint for 1 s, then without RC COM_OBL_ACT = 0: Land"
          if dialect == "px4" else "ArduCopter flies the last setpoint for 3 s, then levels")
    assert fs in out


@pytest.mark.slow
def test_check_connect_refuses_and_reads_only(tmp_path: Path) -> None:
    """A failsafe where nothing happens (PX4 1.13, COM_OBL_ACT -1): exit 2 with the reason;
    and the check sends nothing but heartbeats, AUTOPILOT_VERSION and parameter reads."""
    plant = _plant(tmp_path, "px4", COM_OBL_ACT=-1)
    p = _check_live(tmp_path, plant, "px4", MISSIONS / "demo.yaml")
    assert p.returncode == 2, p.stdout + p.stderr
    assert "autopilot verdict: REFUSED" in p.stdout and "COM_OBL_ACT = -1 (Disabled)" in p.stdout
    assert p.stdout.rstrip().endswith("check: REFUSED (autopilot)")
    # in this process, with the link's sends recorded
    from offboard.link.connection import Link
    from offboard.runtime import paramcheck

    sent: list[str] = []
    orig = Link.send

    def spy(self: Any, msg: Any) -> None:
        sent.append(msg.get_type() if msg.get_type() != "COMMAND_LONG"
                    else f"COMMAND_LONG {msg.command} {msg.param1:g}")
        orig(self, msg)

    app, sitl = free_udp_port(), free_udp_port()
    child = subprocess.Popen(
        [sys.executable, "-m", "offboard_lab.cli", "sitl", "--plant", str(PLANT), "--connect",
         f"udpout:127.0.0.1:{app}", "--bind", f"127.0.0.1:{sitl}", "--duration", "60",
         "--quiet"], stdin=subprocess.DEVNULL)
    try:
        Link.send = spy  # type: ignore[method-assign]
        got = paramcheck.read_autopilot(load_mission(MISSIONS / "demo.yaml"),
                                        f"udpin:127.0.0.1:{app}")
    finally:
        Link.send = orig  # type: ignore[method-assign]
        stop_child(child)
    assert got.facts is not None and got.facts.ok, got.why
    assert set(sent) <= {"HEARTBEAT", "PARAM_REQUEST_READ", "COMMAND_LONG 512 148"}, set(sent)
    assert sent.count("PARAM_REQUEST_READ") == len(names_to_read("px4", (1, 13, 3)))


def test_check_connect_without_an_autopilot(tmp_path: Path) -> None:
    """Nothing there: one line, exit 1, within the mission's heartbeat timeout."""
    d = yaml.safe_load((MISSIONS / "demo.yaml").read_text())
    d["link"]["heartbeat_timeout_s"] = 1.0
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "offboard", "check", str(f), "--connect",
                        f"udpin:127.0.0.1:{free_udp_port()}"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 1 and "error: no heartbeat" in p.stderr, p.stderr
    assert time.monotonic() - t0 < 20.0


# ============================================================================ real binaries
def _real_check(mission: Path, url: str, **edits: Any) -> subprocess.CompletedProcess[str]:
    d = yaml.safe_load(mission.read_text())
    for k, v in edits.items():
        sec, key = k.split(".")
        d[sec][key] = v
    f = Path(os.environ.get("TMPDIR", "/tmp")) / f"apcheck_{os.getpid()}_{mission.name}"
    f.write_text(yaml.safe_dump(d))
    try:
        return subprocess.run([sys.executable, "-m", "offboard", "check", str(f), "--connect",
                               url], capture_output=True, text=True, timeout=120)
    finally:
        f.unlink()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_real_px4_sih_parameters(tmp_path: Path) -> None:
    exe = os.environ.get("OFFBOARD_PX4_SITL")
    if not exe:
        pytest.skip("OFFBOARD_PX4_SITL is not set (path to PX4's build/px4_sitl_default/"
                    "bin/px4; docs/real-sitl.md builds it)")
    inst = 3  # instance 3: ports +3 and sysid 4, clear of a run on instance 0
    rootfs = tmp_path / "rootfs"
    shutil.copytree(Path(exe).resolve().parent.parent / "rootfs", rootfs)
    env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim")
    proc = subprocess.Popen([exe, "-i", str(inst), "-d"], cwd=rootfs, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL)
    try:
        time.sleep(5.0)
        p = _real_check(MISSIONS / "px4_sih.yaml", f"udpin:127.0.0.1:{14540 + inst}",
                        **{"link.target_sysid": inst + 1, "vehicle.thrust_calibration": "hover",
                           "vehicle.hover_mass_kg": 1.0})
    finally:
        stop_child(proc, 10.0)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "autopilot parameters: px4 1.17.0" in p.stdout
    assert "thrust_max_n from the hover throttle: 19.6 N (used" in p.stdout
    assert "PX4 flies the last setpoint for 1 s, then Position mode with RC" in p.stdout


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_real_arducopter_parameters(tmp_path: Path) -> None:
    exe = os.environ.get("OFFBOARD_ARDUCOPTER_SITL")
    if not exe:
        pytest.skip("OFFBOARD_ARDUCOPTER_SITL is not set (path to ArduPilot's "
                    "build/sitl/bin/arducopter; docs/real-sitl.md builds it)")
    defaults = os.environ.get("OFFBOARD_ARDUCOPTER_DEFAULTS") or str(
        Path(exe).resolve().parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm")
    inst = 3  # -I3: TCP 5790
    proc = subprocess.Popen([exe, "--model", "quad", f"-I{inst}", "--home",
                             "-35.363261,149.165230,584,0", "--defaults", defaults,
                             "--serial0", "tcp:0"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        time.sleep(3.0)  # parameters are there at once; no EKF needed
        p = _real_check(MISSIONS / "arducopter_sitl.yaml", f"tcp:127.0.0.1:{5760 + 10 * inst}",
                        **{"vehicle.thrust_calibration": "hover", "vehicle.hover_mass_kg": 3.0})
    finally:
        stop_child(proc, 10.0)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "autopilot parameters: ardupilot 4.8.0" in p.stdout
    assert "thrust_max_n from the hover throttle: 73.5" not in p.stdout
    assert "T_max = 3 kg (vehicle.hover_mass_kg) x 9.8 m/s^2 / 0.39 = 75.38 N" in p.stdout
    assert "ArduCopter flies the last setpoint for 3 s, then levels and hovers" in p.stdout


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_run_flies_with_the_hover_calibrated_thrust(tmp_path: Path) -> None:
    """``offboard run`` against the bundled SITL (lockstep, second process): the thrust is
    normalized with the hover-derived 8 N, and summary.json carries the facts."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_verdicts_live import _run_cli

    plant = _plant(tmp_path, "px4", MPC_THR_HOVER=0.245)
    d = yaml.safe_load((MISSIONS / "demo.yaml").read_text())
    d["duration_s"] = 12.0
    d["vehicle"].update(thrust_max_n=None, thrust_calibration="hover", hover_mass_kg=0.2)
    mission = tmp_path / "m.yaml"
    mission.write_text(yaml.safe_dump(d))
    code, s, stderr = _run_cli(tmp_path, mission, plant)
    assert code == 0, (s["exit_reason"], stderr[-2000:])
    ap = s["autopilot_params"]
    assert ap["calibrated"] and ap["thrust_max_n"] == pytest.approx(8.0)
    assert ap["failsafe"].startswith("PX4 flies the last setpoint for 1 s")
    assert ap["rate_loop_tau_s"] == pytest.approx(0.0425, abs=1e-4)
    assert s["preflight"]["thrust_max_n"] == pytest.approx(8.0)
    assert any("from the hover throttle; pre-flight check again: OK" in e
               for _, e in s["events"])
