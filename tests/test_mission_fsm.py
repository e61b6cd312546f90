"""The flight state machine, transition by transition, against a scripted fake autopilot.

The fake answers every action the machine emits the way a PX4 or ArduCopter would (or
the way a test tells it to misbehave); the vehicle clock runs 1000 s ahead of the
runner's so a mix-up of the two clocks shows. Also: the dialect helpers, the C4
reference plan, the safety monitor, the observation builder and the new mission keys.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from offboard.config import ConfigError, load_mission
from offboard.link.protocol import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    RESULT_NAMES,
    dialect_of,
    is_land_like,
    is_offboard,
    mode_name,
    px4_custom_mode,
    px4_decode,
    torque_output_unsupported,
)
from offboard.mission.actions import (
    RequestMessage,
    RequestParam,
    SendCommandLong,
    SendSetMode,
    SetMessageInterval,
    SetParam,
    hold_mode,
    land_mode,
    offboard_mode,
)
from offboard.mission.fsm import MissionFSM
from offboard.mission.observe import AutopilotVersion, Heartbeat, Observation, ObservationBuilder
from offboard.mission.plan import GROUND_OFFSET_M, build_reference_plan
from offboard.mission.safety import check_safety
from offboard.mission.step import FsmOptions, Outcome, Phase, Step
from offboard.preflight import check
from offboard.trajectory import from_config
from offboard.types import VehicleState

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
BASE = CONFIGS / "missions" / "paper_case_i.yaml"
VEHICLE_CLOCK_OFFSET_S = 1000.0
DT = 0.02

# A short flight: 0.5 s hold, 1 s takeoff, 2 s track, 1 s landing, 1 s prime.
SHORT = {"duration_s": 2.0, "takeoff": {"duration_s": 1.0, "hold_s": 0.5},
         "landing": {"duration_s": 1.0, "descend_to_m": 0.3}, "prime_s": 1.0,
         "controller": {"rate_hz": 250, "output": "rate"}, "vehicle": {"thrust_max_n": 8.0}}


def _merge(d: dict, edits: dict) -> dict:
    for k, v in edits.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            _merge(d[k], v)
        else:
            d[k] = v
    return d


def mission_file(tmp_path: Path, edits: dict | None = None, name: str = "m.yaml") -> Path:
    d = _merge(yaml.safe_load(BASE.read_text()), _merge(yaml.safe_load(yaml.safe_dump(SHORT)),
                                                       edits or {}))
    f = tmp_path / name
    f.write_text(yaml.safe_dump(d))
    return f


def make_mission(tmp_path: Path, edits: dict | None = None) -> Any:
    return load_mission(mission_file(tmp_path, edits))


@pytest.fixture(scope="module")
def ok_report() -> Any:
    """A passing report (the machine only reads ok / reasons / warnings). The short test
    missions themselves would not pass: a 1 s takeoff needs far too much tilt."""
    r = check(load_mission(CONFIGS / "missions" / "demo.yaml"), n_samples=200)
    assert r.ok, r.reasons
    return r


# --------------------------------------------------------------------------- the fake


class FakeAutopilot:
    """Answers the machine's actions. ``answers[command]``: a result, None (silent), or a
    list of results used in turn (the last one repeats). ``apply_mode=False`` acks a mode
    change without making it."""

    def __init__(self, dialect: str = "px4") -> None:
        self.dialect = dialect
        self.autopilot = 12 if dialect == "px4" else 3
        self.custom_mode = px4_custom_mode(3) if dialect == "px4" else 0  # POSCTL/STABILIZE
        self.armed = False
        self.params = {"GUID_OPTIONS": 0.0}
        self.param_echo = True
        self.answers: dict[int, Any] = {}
        self.apply_mode = True
        self.send_version = True
        self.landed_state: int | None = 1
        self.acks: list[tuple[int, int]] = []
        self.param_out: dict[str, float] = {}
        self.version: AutopilotVersion | None = None
        self.received: list[Any] = []
        self.auto_disarm_on_land = True

    def _result(self, cmd: int) -> int | None:
        a = self.answers.get(cmd, 0)
        if isinstance(a, list):
            return a.pop(0) if len(a) > 1 else a[0]
        return a

    def handle(self, a: Any) -> None:
        self.received.append(a)
        if isinstance(a, SetParam):
            if self.param_echo:
                self.params[a.name] = a.value
                self.param_out[a.name] = a.value
            return
        if isinstance(a, RequestParam):
            if self.param_echo and a.name in self.params:
                self.param_out[a.name] = self.params[a.name]
            return
        assert isinstance(a, SendCommandLong)
        res = self._result(a.command)
        if res is None:
            return
        self.acks.append((a.command, res))
        if res != 0:
            return
        p = a.params
        if a.command == MAV_CMD_DO_SET_MODE and self.apply_mode:
            self.custom_mode = (px4_custom_mode(int(p[1]), int(p[2])) if self.dialect == "px4"
                                else int(p[1]))
        elif a.command == MAV_CMD_NAV_LAND:
            self.custom_mode = (px4_custom_mode(4, 6) if self.dialect == "px4" else 9)
        elif a.command == MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = p[0] == 1.0
            if self.armed:
                self.landed_state = 2
        elif a.command == MAV_CMD_REQUEST_MESSAGE and int(p[0]) == 148 and self.send_version:
            self.version = AutopilotVersion(0x010E0000, 128)

    def heartbeat(self) -> Heartbeat:
        return Heartbeat(self.autopilot, 1 | (128 if self.armed else 0), self.custom_mode,
                           4 if self.armed else 3)

    def in_land(self) -> bool:
        if self.dialect == "px4":
            return px4_decode(self.custom_mode) == (4, 6)
        return self.custom_mode == 9


class Flight:
    """Runs a MissionFSM against a FakeAutopilot at 50 Hz."""

    def __init__(self, mission: Any, report: Any, dialect: str = "px4",
                 options: FsmOptions | None = None) -> None:
        self.fsm = MissionFSM(mission, report, options)
        self.ap = FakeAutopilot(dialect)
        self.now = 0.0
        self.heartbeats = True
        self.state = True
        self.hb_rx: float | None = None
        self.state_rx: float | None = None
        self.state_t: float | None = None
        self.interrupt = False
        self.violation: str | None = None
        self.steps: list[Step] = []
        self.actions: list[tuple[float, Any]] = []
        self.land_after_s = 0.3  # in the land mode, touch down and disarm after this
        self.air_after_s: float | None = None  # None: IN_AIR at arming (as the fake does)
        self._armed_t: float | None = None
        self.state_rate_hz: float | None = None  # what the runner's measurement would say

        self._land_t: float | None = None

    def tick(self) -> Step:
        self.now += DT
        ap = self.ap
        if self.heartbeats:
            self.hb_rx = self.now
        if self.state:
            self.state_rx, self.state_t = self.now, self.now + VEHICLE_CLOCK_OFFSET_S
        if self.air_after_s is not None and ap.armed:  # a spool-up: IN_AIR only later
            self._armed_t = self._armed_t if self._armed_t is not None else self.now
            ap.landed_state = 2 if self.now - self._armed_t >= self.air_after_s else 1
        if ap.in_land() and ap.armed and ap.auto_disarm_on_land:
            self._land_t = self._land_t if self._land_t is not None else self.now
            if self.now - self._land_t >= self.land_after_s:
                ap.armed, ap.landed_state = False, 1
        obs = Observation(
            now_s=self.now, heartbeat=ap.heartbeat() if self.hb_rx is not None else None,
            heartbeat_rx_s=self.hb_rx, autopilot_version=ap.version, acks=tuple(ap.acks),
            param_values=dict(ap.param_out), state_time_s=self.state_t,
            state_rx_s=self.state_rx,
            pos_ned_m=((0.0, 0.0, -1.0 if ap.landed_state == 2 else 0.0) if self.state_t
                       else None),
            yaw_rad=0.0, landed_state=ap.landed_state, interrupt_requested=self.interrupt,
            safety_violation=self.violation, state_rate_hz=self.state_rate_hz,
        )
        ap.acks, ap.param_out = [], {}
        step = self.fsm.step(obs)
        self.steps.append(step)
        for a in step.actions:
            self.actions.append((self.now, a))
            ap.handle(a)
        return step

    def run(self, until: Any = None, max_s: float = 40.0) -> Step:
        """Tick until ``until(step)`` (or the end); fails the test on a time-out."""
        t_end = self.now + max_s
        while self.now < t_end:
            st = self.tick()
            if (until is not None and until(st)) or st.done:
                return st
        raise AssertionError(f"no end within {max_s} s; phase {self.fsm.phase}")

    def until_phase(self, phase: Phase, max_s: float = 40.0) -> Step:
        st = self.run(lambda s: s.phase is phase, max_s)
        assert st.phase is phase, (st.phase, st.exit_reason)
        return st

    def phases(self) -> list[Phase]:
        """Every phase entered, in order (also those passed within one step)."""
        return [Phase(name) for _, name in self.fsm.phase_log]

    def sent(self, kind: type | None = None, command: int | None = None) -> list[Any]:
        return [a for _, a in self.actions if (kind is None or isinstance(a, kind))
                and (command is None or getattr(a, "command", None) == command)]

    def sent_times(self, command: int) -> list[float]:
        return [t for t, a in self.actions if getattr(a, "command", None) == command]


def offboard_cmd(dialect: str) -> SendSetMode:
    return offboard_mode(dialect)


# --------------------------------------------------------------------------- dialect helpers


def test_px4_custom_mode_packing_and_names() -> None:
    assert px4_custom_mode(6) == 6 << 16
    assert px4_custom_mode(4, 6) == (4 << 16) | (6 << 24)
    for main, sub in ((1, 0), (4, 3), (4, 6), (6, 0), (7, 0)):
        assert px4_decode(px4_custom_mode(main, sub)) == (main, sub)
    assert mode_name(12, px4_custom_mode(6)) == "OFFBOARD"
    assert mode_name("px4", px4_custom_mode(4, 6)) == "AUTO.LAND"
    assert mode_name(12, px4_custom_mode(4, 3)) == "AUTO.LOITER"
    assert mode_name(12, px4_custom_mode(3)) == "POSCTL"
    assert mode_name(3, 20) == "GUIDED_NOGPS"
    assert mode_name(3, 9) == "LAND" and mode_name(3, 16) == "POSHOLD"
    assert mode_name(3, 99) == "MODE99"
    assert is_offboard(12, px4_custom_mode(6))
    assert not is_offboard(12, px4_custom_mode(3))
    assert is_offboard(3, 20) and is_offboard(3, 4) and not is_offboard(3, 5)
    assert not is_offboard(8, 6 << 16)  # not an autopilot we know
    assert is_land_like(12, px4_custom_mode(4, 5)) and is_land_like(3, 6)
    assert not is_land_like(12, px4_custom_mode(4, 3))
    assert dialect_of(12) == "px4" and dialect_of(3) == "ardupilot"
    assert dialect_of(0) is None


def test_mode_actions_are_command_longs() -> None:
    px4 = offboard_mode("px4")
    assert isinstance(px4, SendCommandLong)
    assert px4.command_long() == (176, (1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert px4.custom_mode == 6 << 16
    assert land_mode("px4").params[:3] == (1.0, 4.0, 6.0)
    assert offboard_mode("ardupilot").params[:3] == (1.0, 20.0, 0.0)
    assert land_mode("ardupilot").params[:3] == (1.0, 9.0, 0.0)
    assert RequestMessage(148).command_long() == (512, (148.0, 0, 0, 0, 0, 0, 0))
    assert SetMessageInterval(32, 4000).command_long() == (511, (32.0, 4000.0, 0, 0, 0, 0, 0))


# --------------------------------------------------------------------------- success paths


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_full_flight(tmp_path: Path, ok_report: Any, dialect: str) -> None:
    m = make_mission(tmp_path)
    f = Flight(m, ok_report, dialect)
    st = f.run()
    assert st.done and st.exit_code == 0 and st.outcome is Outcome.COMPLETED, st.exit_reason
    assert st.phase is Phase.DONE and "completed" in st.exit_reason
    expect = [Phase.WAIT_HEARTBEAT, Phase.DETECT, Phase.REQUEST_STREAMS, Phase.WAIT_STATE,
              Phase.PRIME, Phase.SET_MODE, Phase.ARM, Phase.TAKEOFF, Phase.TRACK,
              Phase.DESCEND, Phase.LAND, Phase.WAIT_DISARM, Phase.RESTORE, Phase.DONE]
    expect.insert(4, Phase.PREFLIGHT)
    if dialect == "ardupilot":
        expect.insert(5, Phase.CONFIGURE)
    assert f.phases() == expect
    assert f.fsm.dialect == dialect
    # Streams at the controller's rate, plus EXTENDED_SYS_STATE at 10 Hz.
    ivals = {(a.msg_id, a.interval_us) for a in f.sent(SetMessageInterval)}
    if dialect == "px4":  # ODOMETRY at the rate, landed state, unused streams off
        assert ivals == {(331, 4000), (245, 100000), (30, -1), (31, -1), (32, -1), (105, -1),
                         (83, -1), (33, -1), (24, -1)}
    else:  # ArduCopter has no ODOMETRY: attitude + local position, never switched off
        assert ivals == {(31, 4000), (32, 4000), (245, 100000), (30, -1), (105, -1), (83, -1),
                         (33, -1), (24, -1)}
    assert f.sent(RequestMessage)[0].msg_id == 148
    assert f.fsm.autopilot_version is not None
    modes = [a for a in f.sent(SendSetMode)]
    assert modes[0] == offboard_cmd(dialect) and modes[-1] == land_mode(dialect)
    arm = f.sent(command=400)
    assert len(arm) == 1 and arm[0].params[0] == 1.0
    # Setpoints stream from PRIME until the land mode is in effect, never before or after.
    streaming = [s.stream_setpoints for s in f.steps]
    first, last = streaming.index(True), len(streaming) - 1 - streaming[::-1].index(True)
    assert all(streaming[first:last + 1])
    assert f.steps[first].phase is Phase.PRIME
    assert f.steps[last + 1].phase in (Phase.WAIT_DISARM, Phase.DONE)
    # Priming lasted prime_s before the mode switch was asked for.
    t_stream0 = (first + 1) * DT
    assert f.sent_times(176)[0] - t_stream0 >= m.prime_s - 1e-9
    refs = [s.reference_phase for s in f.steps if s.stream_setpoints]
    order = [r for i, r in enumerate(refs) if i == 0 or refs[i - 1] != r]
    assert order == ["hold_start", "takeoff", "track", "descend"], order
    assert all(s.reference_phase is None for s in f.steps if not s.stream_setpoints)
    # The plan was scheduled at arming, on the vehicle clock.
    plan = f.fsm.plan
    assert plan is not None and plan.scheduled and plan.t0_s > VEHICLE_CLOCK_OFFSET_S
    if dialect == "ardupilot":
        sets = f.sent(SetParam)
        assert [(s.name, s.value) for s in sets] == [("GUID_OPTIONS", 8.0), ("GUID_OPTIONS", 0.0)]
        assert f.ap.params["GUID_OPTIONS"] == 0.0
        assert f.sent(RequestParam) == [RequestParam("GUID_OPTIONS")]
    else:
        assert not f.sent(SetParam) and not f.sent(RequestParam)


def test_done_step_repeats_without_actions(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    st = f.run()
    assert st.done
    again = f.tick()
    assert again.done and again.exit_code == st.exit_code and again.actions == ()
    assert f.fsm.done and f.fsm.exit_code == 0 and f.fsm.phase_log[-1][1] == "done"


def test_phase_timing_follows_the_vehicle_clock(tmp_path: Path, ok_report: Any) -> None:
    m = make_mission(tmp_path)
    f = Flight(m, ok_report)
    f.until_phase(Phase.TRACK)
    plan = f.fsm.plan
    assert plan is not None
    # TRACK starts at the first state at or after t_track (hold + takeoff after arming).
    assert f.state_t is not None and 0.0 <= f.state_t - plan.t_track_s < DT + 1e-9
    assert plan.t_track_s - plan.t0_s == pytest.approx(m.takeoff.hold_s + m.takeoff.duration_s)
    f.until_phase(Phase.DESCEND)
    assert f.state_t is not None and 0.0 <= f.state_t - plan.t_descend_s < DT + 1e-9


# --------------------------------------------------------------------------- early failures


def test_no_heartbeat_names_the_url(tmp_path: Path, ok_report: Any) -> None:
    m = make_mission(tmp_path, {"link": {"url": "udpin:127.0.0.1:14999",
                                         "heartbeat_timeout_s": 2.0}})
    f = Flight(m, ok_report)
    f.heartbeats = False
    st = f.run(max_s=5)
    assert st.exit_code == 3 and st.outcome is Outcome.NO_HEARTBEAT
    assert "no heartbeat" in st.exit_reason and "udpin:127.0.0.1:14999" in st.exit_reason
    assert 2.0 < f.now < 2.2
    assert not f.actions


def test_detect_proceeds_without_autopilot_version(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.answers[512] = None  # silent
    st = f.until_phase(Phase.REQUEST_STREAMS)
    assert len(f.sent(RequestMessage)) == 3
    assert f.fsm.autopilot_version is None and f.fsm.dialect == "px4"
    assert any("AUTOPILOT_VERSION" in e for s in f.steps for e in s.events)
    assert not st.done


def test_detect_unsupported_ack_moves_on_at_once(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.answers[512] = MAV_RESULT_UNSUPPORTED
    f.until_phase(Phase.REQUEST_STREAMS)
    assert len(f.sent(RequestMessage)) == 1 and f.now < 0.2


def test_unknown_autopilot_is_refused_unless_forced(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.autopilot = 0  # MAV_AUTOPILOT_GENERIC
    st = f.run(max_s=10)
    assert st.exit_code == 2 and st.outcome is Outcome.UNSUPPORTED_AUTOPILOT
    assert "autopilot: px4 or ardupilot" in st.exit_reason
    forced = Flight(make_mission(tmp_path, {"autopilot": "px4"}), ok_report)
    forced.ap.autopilot = 0
    st = forced.run()
    assert st.exit_code == 0 and forced.fsm.dialect == "px4", st.exit_reason


@pytest.mark.parametrize("said,actual", [("px4", "ardupilot"), ("ardupilot", "px4")])
def test_dialect_mismatch_is_refused_before_any_command(tmp_path: Path, ok_report: Any,
                                                        said: str, actual: str) -> None:
    """A px4 mission against an ArduPilot heartbeat once sent PX4's OFFBOARD numbers, which
    ArduCopter read as RTL: refused, naming both, with nothing sent."""
    f = Flight(make_mission(tmp_path, {"autopilot": said}), ok_report, dialect=actual)
    st = f.run(max_s=10)
    assert st.exit_code == 2 and st.outcome is Outcome.UNSUPPORTED_AUTOPILOT
    assert said in st.exit_reason and actual in st.exit_reason and "mismatch" in st.exit_reason
    assert f.actions == []


def test_a_rate_the_autopilot_does_not_grant_is_checked_again(tmp_path: Path,
                                                              ok_report: Any) -> None:
    """PX4 granted ODOMETRY at ~121 Hz when asked 250 Hz: the sampling rule is run again at
    the granted rate: a refusal where delta is too small for it, else a warning."""
    f = Flight(make_mission(tmp_path, {"controller": {"delta": 0.05}}), ok_report)
    f.state_rate_hz = 121.0
    st = f.run(max_s=10)
    assert st.exit_code == 2 and "121 Hz, not the 250 Hz asked" in st.exit_reason
    assert "sampling limit" in st.exit_reason and not f.sent(SendSetMode)
    ok = Flight(make_mission(tmp_path, {"controller": {"delta": 0.3}}), ok_report)
    ok.state_rate_hz = 121.0
    st = ok.run()
    assert st.exit_code == 0, st.exit_reason
    assert any("121 Hz, not the 250 Hz" in e for s in ok.steps for e in s.events)


def test_on_the_ground_until_lift_off(tmp_path: Path, ok_report: Any) -> None:
    """Armed on the ground the runner is told to freeze the estimates and send no body
    rates; lift-off (IN_AIR) ends it. A normal lift-off keeps the plan."""
    f = Flight(make_mission(tmp_path, SHORT), ok_report)
    f.air_after_s = 0.2
    st = f.until_phase(Phase.TAKEOFF)
    assert st.on_ground
    plan0 = f.fsm.plan
    st = f.run(lambda s: not s.on_ground, max_s=5)
    assert not st.on_ground and f.fsm.plan is plan0
    assert any("lift-off at" in e for s in f.steps for e in s.events)
    st = f.run()
    assert st.exit_code == 0, st.exit_reason


def test_a_late_lift_off_re_anchors_the_takeoff(tmp_path: Path, ok_report: Any) -> None:
    """A spool-up (IN_AIR 1.2 s after arming while the 1 s takeoff ran on): the takeoff
    starts again from the state of lift-off, so tracking begins later."""
    f0 = mission_file(tmp_path, SHORT)
    d = yaml.safe_load(f0.read_text())
    d["trajectory"] = {"type": "hover", "pos_ned_m": [0.0, 0.0, -1.5]}
    f0.write_text(yaml.safe_dump(d))
    m = load_mission(f0)
    f = Flight(m, ok_report)
    f.air_after_s = 1.2
    f.until_phase(Phase.TAKEOFF)
    track0 = f.fsm.plan.t_track_s
    f.run(lambda s: not s.on_ground, max_s=5)
    assert any("re-anchored" in e for s in f.steps for e in s.events)
    assert f.fsm.plan.t_track_s > track0 + 0.5  # lift-off 0.7 s into the 1 s takeoff
    assert f.run().exit_code == 0


def test_stream_request_denied_is_a_warning(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.answers[511] = MAV_RESULT_DENIED
    f.until_phase(Phase.PRIME)
    warn = [e for s in f.steps for e in s.events if "SET_MESSAGE_INTERVAL" in e]
    assert len(warn) == 9 and all("DENIED" in w for w in warn)


def test_no_state_times_out(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.state = False
    st = f.run(max_s=10)
    assert st.exit_code == 1 and st.outcome is Outcome.NO_STATE and "no state" in st.exit_reason
    assert not f.sent(SendSetMode) and not any(s.stream_setpoints for s in f.steps)


def test_preflight_refused_never_streams(tmp_path: Path, ok_report: Any) -> None:
    bad = dataclasses.replace(ok_report, ok=False, reasons=["the rigorous thrust bound 6.8 N "
                                                            "exceeds the vehicle's 4 N"])
    f = Flight(make_mission(tmp_path), bad)
    st = f.run(max_s=10)
    assert st.exit_code == 2 and st.outcome is Outcome.PREFLIGHT_REFUSED
    assert st.exit_reason.startswith("preflight refused") and "6.8 N" in st.exit_reason
    assert not any(s.stream_setpoints for s in f.steps)
    assert not f.sent(SendSetMode) and not f.sent(command=400)


def test_preflight_refuses_an_armed_vehicle(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.armed = True
    st = f.run(max_s=10)
    assert st.exit_code == 2 and "already armed" in st.exit_reason
    assert f.actions == []  # not even its stream rates are touched


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_a_vehicle_flying_offboard_is_not_touched(tmp_path: Path, ok_report: Any,
                                                  dialect: str) -> None:
    """A second app on the port of a flying vehicle: refused before any command. Disarmed
    in the offboard mode (real PX4 stays in OFFBOARD after a landing) is only noted."""
    f = Flight(make_mission(tmp_path), ok_report, dialect=dialect)
    f.ap.custom_mode = (px4_custom_mode(6) if dialect == "px4" else 20)  # OFFBOARD / NOGPS
    f.ap.armed = True
    st = f.run(max_s=10)
    assert st.exit_code == 2 and "already armed in" in st.exit_reason, st.exit_reason
    assert f.actions == []
    g = Flight(make_mission(tmp_path), ok_report, dialect=dialect)
    g.ap.custom_mode = f.ap.custom_mode
    g.run(lambda s: s.phase is Phase.REQUEST_STREAMS, max_s=10)
    assert any("disarmed in" in e for s in g.steps for e in s.events)


# --------------------------------------------------------------------------- configure


def test_configure_keeps_other_guid_bits_and_restores(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report, "ardupilot")
    f.ap.params["GUID_OPTIONS"] = 1.0
    st = f.run()
    assert st.exit_code == 0
    assert [s.value for s in f.sent(SetParam)] == [9.0, 1.0]
    assert f.ap.params["GUID_OPTIONS"] == 1.0


def test_configure_skips_when_bit_already_set(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report, "ardupilot")
    f.ap.params["GUID_OPTIONS"] = 8.0
    st = f.run()
    assert st.exit_code == 0 and not f.sent(SetParam)


def test_configure_fails_without_param_answer(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report, "ardupilot")
    f.ap.param_echo = False
    st = f.run(max_s=20)
    assert st.exit_code == 1 and st.outcome is Outcome.CONFIGURE_FAILED
    assert "GUID_OPTIONS" in st.exit_reason and "3 tries" in st.exit_reason
    assert len(f.sent(RequestParam)) == 3
    assert not f.sent(SendSetMode)


def test_restore_failure_is_reported(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report, "ardupilot")
    f.until_phase(Phase.TRACK)
    f.ap.param_echo = False
    st = f.run()
    assert st.exit_code == 1 and st.outcome is Outcome.RESTORE_FAILED
    assert "GUID_OPTIONS left at 8" in st.exit_reason
    assert "no answer after 3 tries" in st.exit_reason


def test_param_set_answered_with_the_old_value(tmp_path: Path, ok_report: Any) -> None:
    """ArduPilot echoes PARAM_VALUE with the unchanged value when it refuses a set."""
    f = Flight(make_mission(tmp_path), ok_report, "ardupilot")
    orig = f.ap.handle

    def refuse_sets(a: Any) -> None:
        if isinstance(a, SetParam):
            f.ap.received.append(a)
            f.ap.param_out[a.name] = f.ap.params[a.name]
            return
        orig(a)

    f.ap.handle = refuse_sets  # type: ignore[method-assign]
    st = f.run(max_s=20)
    assert st.outcome is Outcome.CONFIGURE_FAILED
    assert "the autopilot answers GUID_OPTIONS = 0" in st.exit_reason
    assert len(f.sent(SetParam)) == 3


# --------------------------------------------------------------------------- commands


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_mode_retried_after_temporary_rejection(tmp_path: Path, ok_report: Any,
                                                dialect: str) -> None:
    f = Flight(make_mission(tmp_path), ok_report, dialect)
    f.ap.answers[176] = [MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_TEMPORARILY_REJECTED,
                         MAV_RESULT_ACCEPTED]
    f.until_phase(Phase.ARM)
    times = f.sent_times(176)
    assert len(times) == 3
    assert all(b - a == pytest.approx(1.0, abs=DT + 1e-9) for a, b in zip(times, times[1:]))


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
@pytest.mark.parametrize("result", [MAV_RESULT_DENIED, MAV_RESULT_FAILED,
                                    MAV_RESULT_UNSUPPORTED])
def test_mode_rejected_names_the_result(tmp_path: Path, ok_report: Any, dialect: str,
                                        result: int) -> None:
    f = Flight(make_mission(tmp_path), ok_report, dialect)
    f.ap.answers[176] = result
    st = f.run(max_s=20)
    assert st.exit_code == 1 and st.outcome is Outcome.MODE_REJECTED
    assert RESULT_NAMES[result] in st.exit_reason
    assert offboard_mode(dialect).name in st.exit_reason
    assert not f.sent(command=400)
    assert not st.stream_setpoints
    assert [s.phase for s in f.steps if s.stream_setpoints][-1] is Phase.SET_MODE
    if dialect == "ardupilot":  # the parameter is put back even on failure
        assert f.sent(SetParam)[-1] == SetParam("GUID_OPTIONS", 0.0)


def test_mode_silent_fails_after_three_tries(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.answers[176] = None
    st = f.run(max_s=20)
    assert st.outcome is Outcome.MODE_REJECTED and "no answer after 3 tries" in st.exit_reason
    assert len(f.sent(SendSetMode)) == 3


def test_mode_accepted_but_not_in_effect(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.apply_mode = False
    st = f.run(max_s=20)
    assert st.outcome is Outcome.MODE_REJECTED and "ACCEPTED but not seen" in st.exit_reason
    assert len(f.sent(SendSetMode)) == 1


def test_mode_in_progress_waits_without_resending(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.answers[176] = MAV_RESULT_IN_PROGRESS
    f.until_phase(Phase.SET_MODE)
    for _ in range(int(3.0 / DT)):
        f.tick()
    assert len(f.sent(SendSetMode)) == 1 and f.fsm.phase is Phase.SET_MODE
    f.ap.custom_mode = px4_custom_mode(6)  # the change lands without a final ack
    f.tick()
    assert f.fsm.phase is Phase.ARM


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_arm_rejected(tmp_path: Path, ok_report: Any, dialect: str) -> None:
    f = Flight(make_mission(tmp_path), ok_report, dialect)
    f.ap.answers[400] = MAV_RESULT_DENIED
    st = f.run(max_s=20)
    assert st.exit_code == 1 and st.outcome is Outcome.ARM_REJECTED
    assert st.exit_reason.startswith("arm rejected") and "DENIED" in st.exit_reason
    assert not st.stream_setpoints and not f.sent(command=21)
    assert [a for a in f.sent(SendSetMode)] == [offboard_mode(dialect)]  # no land on the ground


# --------------------------------------------------------------------------- interrupts


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_interrupt_in_flight_lands(tmp_path: Path, ok_report: Any, dialect: str) -> None:
    f = Flight(make_mission(tmp_path), ok_report, dialect)
    f.until_phase(Phase.TRACK)
    f.interrupt = True
    st = f.tick()
    assert st.phase is Phase.LAND and st.stream_setpoints  # still flying until LAND holds
    assert land_mode(dialect) in st.actions
    st = f.run()
    assert st.exit_code == 130 and st.outcome is Outcome.INTERRUPTED
    assert "interrupted" in st.exit_reason
    assert Phase.DESCEND not in f.phases() and Phase.WAIT_DISARM in f.phases()


def test_interrupt_before_takeoff_does_not_arm(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.until_phase(Phase.PRIME)
    f.interrupt = True
    st = f.run(max_s=5)
    assert st.exit_code == 130 and "before takeoff" in st.exit_reason
    assert not f.sent(command=400) and not f.sent(SendSetMode)
    assert not st.stream_setpoints


def test_interrupt_while_waiting_for_heartbeat(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.heartbeats = False
    f.tick()
    f.interrupt = True
    st = f.tick()
    assert st.done and st.exit_code == 130


# --------------------------------------------------------------------------- link lost


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_link_lost_in_flight(tmp_path: Path, ok_report: Any, dialect: str) -> None:
    m = make_mission(tmp_path, {"link": {"heartbeat_timeout_s": 1.0},
                                "safety": {"state_timeout_s": 2.0}})
    f = Flight(m, ok_report, dialect)
    f.until_phase(Phase.TRACK)
    t_lost = f.now
    f.heartbeats = False  # the link goes silent: no heartbeat, no state
    f.state = False
    st = f.run(max_s=3)
    assert st.exit_code == 3 and st.outcome is Outcome.LINK_LOST
    assert "link lost" in st.exit_reason and m.link.url in st.exit_reason
    assert 1.0 < f.now - t_lost <= 1.0 + 2 * DT
    assert not st.stream_setpoints
    assert land_mode(dialect) in st.actions  # one best-effort land request
    if dialect == "ardupilot":
        assert "GUID_OPTIONS not restored" in st.exit_reason


def test_link_lost_on_the_ground_sends_nothing(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path, {"link": {"heartbeat_timeout_s": 1.0},
                                       "safety": {"state_timeout_s": 2.0}}), ok_report)
    f.until_phase(Phase.PRIME)
    f.heartbeats = False
    f.state = False
    st = f.run(max_s=3)
    assert st.exit_code == 3 and st.actions == ()


def test_states_keep_the_link_alive_without_heartbeats(tmp_path: Path, ok_report: Any) -> None:
    """A few lost heartbeats (a lossy link) do not end a flight whose states still arrive."""
    f = Flight(make_mission(tmp_path, {"link": {"heartbeat_timeout_s": 1.0}}), ok_report)
    f.until_phase(Phase.TRACK)
    f.heartbeats = False
    t_end = f.now + 1.5
    while f.now < t_end:
        st = f.tick()
        assert not st.done, st.exit_reason
    assert st.phase is Phase.TRACK


# --------------------------------------------------------------------------- offboard lost


@pytest.mark.parametrize(("dialect", "other"), [("px4", px4_custom_mode(3)), ("ardupilot", 5)])
def test_offboard_lost_stops_streaming(tmp_path: Path, ok_report: Any, dialect: str,
                                       other: int) -> None:
    f = Flight(make_mission(tmp_path), ok_report, dialect)
    f.until_phase(Phase.TRACK)
    n_modes = len(f.sent(SendSetMode))
    f.ap.custom_mode = other  # the pilot took over
    st = f.tick()
    assert not st.stream_setpoints
    st = f.run(max_s=5)
    assert st.exit_code == 1 and st.outcome is Outcome.OFFBOARD_LOST
    assert mode_name(dialect, other) in st.exit_reason and "not re-entering" in st.exit_reason
    assert len(f.sent(SendSetMode)) == n_modes  # neither re-entered nor landed by us


@pytest.mark.parametrize(("dialect", "other"), [("px4", px4_custom_mode(3)), ("ardupilot", 5)])
def test_offboard_lost_reentered_when_allowed(tmp_path: Path, ok_report: Any, dialect: str,
                                              other: int) -> None:
    f = Flight(make_mission(tmp_path, {"safety": {"reenter_offboard": True}}), ok_report,
               dialect)
    f.until_phase(Phase.TRACK)
    f.ap.custom_mode = other
    st = f.tick()
    assert st.phase is Phase.REENTER and st.stream_setpoints
    t_lost = f.now
    st = f.run(lambda s: s.phase is not Phase.REENTER)
    assert st.phase in (Phase.TRACK, Phase.DESCEND)
    mode_times = [t for t, a in f.actions if isinstance(a, SendSetMode) and t >= t_lost]
    assert mode_times and mode_times[0] - t_lost >= 1.0 - 1e-9  # re-primed first
    assert f.fsm.reentries == 1
    st = f.run()
    assert st.exit_code == 0, st.exit_reason


def test_no_reentry_into_an_autopilot_land(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path, {"safety": {"reenter_offboard": True}}), ok_report)
    f.until_phase(Phase.TRACK)
    f.ap.custom_mode = px4_custom_mode(4, 6)  # a failsafe land
    st = f.run(max_s=5)
    assert st.outcome is Outcome.OFFBOARD_LOST and "land/RTL failsafe" in st.exit_reason


def test_offboard_lost_before_arming(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.ap.answers[400] = None  # arm never answered
    f.until_phase(Phase.ARM)
    f.ap.custom_mode = px4_custom_mode(3)
    st = f.run(max_s=5)
    assert st.outcome is Outcome.OFFBOARD_LOST and "before arming" in st.exit_reason


# --------------------------------------------------------------------------- safety


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_safety_land(tmp_path: Path, ok_report: Any, dialect: str) -> None:
    f = Flight(make_mission(tmp_path), ok_report, dialect)
    f.until_phase(Phase.TRACK)
    f.violation = "geofence: z = -6.00 m above the cylinder top min_z_m = -5"
    st = f.tick()
    assert st.phase is Phase.LAND and land_mode(dialect) in st.actions
    st = f.run()
    assert st.exit_code == 1 and st.outcome is Outcome.SAFETY and "geofence" in st.exit_reason


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_safety_hold(tmp_path: Path, ok_report: Any, dialect: str) -> None:
    f = Flight(make_mission(tmp_path, {"safety": {"action": "hold"}}), ok_report, dialect)
    f.until_phase(Phase.TRACK)
    f.violation = "tilt 70.0 deg > safety.max_tilt_deg = 60"
    st = f.tick()
    assert st.phase is Phase.HOLD and hold_mode(dialect) in st.actions
    st = f.run(max_s=5)
    assert st.outcome is Outcome.SAFETY and hold_mode(dialect).name in st.exit_reason
    assert f.ap.armed  # left holding, in the air


def test_safety_hold_rejected_falls_back_to_land(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path, {"safety": {"action": "hold"}}), ok_report)
    f.until_phase(Phase.TRACK)
    f.ap.answers[176] = [MAV_RESULT_DENIED, MAV_RESULT_ACCEPTED]
    f.violation = "speed 12 m/s"
    st = f.run()
    assert st.outcome is Outcome.SAFETY and Phase.LAND in f.phases()
    assert f.sent(SendSetMode)[-1] == land_mode("px4")


def test_safety_stop_kills(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path, {"safety": {"action": "stop", "allow_kill": True}}),
               ok_report)
    f.until_phase(Phase.TRACK)
    f.violation = "body rate 14 rad/s"
    st = f.tick()
    assert st.phase is Phase.KILL and not st.stream_setpoints
    assert SendCommandLong(400, (0.0, 21196.0, 0, 0, 0, 0, 0), "kill") in st.actions
    st = f.run(max_s=5)
    assert st.outcome is Outcome.SAFETY and "motors stopped" in st.exit_reason


def test_stale_state_in_flight_is_link_lost(tmp_path: Path, ok_report: Any) -> None:
    """Stale state while commanding: stop the setpoints at once, exit 3 "link lost"."""
    m = make_mission(tmp_path)
    f = Flight(m, ok_report)
    f.until_phase(Phase.TRACK)
    f.state = False
    t0 = f.now
    st = f.run(max_s=2)
    assert st.done and st.exit_code == 3 and st.outcome is Outcome.LINK_LOST
    assert st.exit_reason.startswith("link lost") and "stopped sending setpoints" in st.exit_reason
    assert m.safety.state_timeout_s < f.now - t0 <= m.safety.state_timeout_s + 2 * DT
    assert not st.stream_setpoints
    assert not any(isinstance(a, SendSetMode) for s_ in f.steps if s_.done for a in s_.actions)


def test_safety_before_takeoff_aborts(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.until_phase(Phase.PRIME)
    f.violation = "geofence: 7.00 m from the cylinder axis, radius 6 m"
    st = f.run(max_s=3)
    assert st.outcome is Outcome.SAFETY and "before takeoff" in st.exit_reason
    assert not f.sent(command=400) and not f.sent(SendSetMode)


# --------------------------------------------------------------------------- landing variants


def test_land_mode_rejected_uses_nav_land(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.until_phase(Phase.DESCEND)
    f.ap.answers[176] = MAV_RESULT_DENIED
    st = f.run()
    assert st.exit_code == 0, st.exit_reason
    land = f.sent(command=21)
    assert len(land) == 1 and all(math.isnan(x) for x in land[0].params[3:])


def test_land_rejected_both_ways(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report)
    f.until_phase(Phase.DESCEND)
    f.ap.answers[176] = MAV_RESULT_DENIED
    f.ap.answers[21] = MAV_RESULT_UNSUPPORTED
    st = f.run()
    assert st.exit_code == 1 and st.outcome is Outcome.LAND_REJECTED
    assert "DENIED" in st.exit_reason and "UNSUPPORTED" in st.exit_reason
    assert not st.stream_setpoints


def test_not_disarmed_times_out(tmp_path: Path, ok_report: Any) -> None:
    f = Flight(make_mission(tmp_path), ok_report, options=FsmOptions(disarm_timeout_s=2.0))
    f.ap.auto_disarm_on_land = False
    st = f.run()
    assert st.exit_code == 1 and st.outcome is Outcome.NOT_DISARMED


def test_app_lands_itself_without_autopilot_land(tmp_path: Path, ok_report: Any) -> None:
    m = make_mission(tmp_path, {"landing": {"autopilot_land": False}})
    f = Flight(m, ok_report)
    st = f.until_phase(Phase.TOUCHDOWN)
    assert st.stream_setpoints and st.reference_phase == "descend"
    f.tick()
    assert not f.sent(command=400)[1:]  # no disarm while in the air
    f.ap.landed_state = 1  # touched down
    st = f.run()
    assert st.exit_code == 0, st.exit_reason
    disarm = f.sent(command=400)[-1]
    assert disarm.params[:2] == (0.0, 0.0)
    assert [a for a in f.sent(SendSetMode)] == [offboard_mode("px4")]  # no land mode


def test_touchdown_timeout_hands_over(tmp_path: Path, ok_report: Any) -> None:
    m = make_mission(tmp_path, {"landing": {"autopilot_land": False}})
    f = Flight(m, ok_report, options=FsmOptions(touchdown_timeout_s=1.0))
    f.until_phase(Phase.TOUCHDOWN)
    st = f.run()
    assert st.exit_code == 0 and land_mode("px4") in f.sent(SendSetMode)


# --------------------------------------------------------------------------- reference plan


def _plan(tmp_path: Path, edits: dict | None = None, t0: float = 100.0) -> Any:
    m = make_mission(tmp_path, _merge({"duration_s": 20.0, "takeoff": {"duration_s": 4.0},
                                       "landing": {"duration_s": 4.0}}, edits or {}))
    return m, build_reference_plan(m, (0.5, -0.3, 0.0), t0)


def _derivs(r: Any) -> list[tuple[float, float, float]]:
    return [r.pos_ned_m, r.vel_ned_m_s, r.acc_ned_m_s2, r.jerk_ned_m_s3, r.snap_ned_m_s4]


def test_plan_boundaries_and_end_points(tmp_path: Path) -> None:
    m, plan = _plan(tmp_path)
    assert plan.t_takeoff_s == pytest.approx(100.5) and plan.t_track_s == pytest.approx(104.5)
    assert plan.t_descend_s == pytest.approx(124.5) and plan.t_end_s == pytest.approx(128.5)
    traj = from_config(m.trajectory)
    start = plan.update(90.0)
    assert start.pos_ned_m == pytest.approx((0.5, -0.3, GROUND_OFFSET_M))
    assert all(v == 0.0 for d in _derivs(start)[1:] for v in d)
    for t_plan, t_traj in ((plan.t_track_s, 0.0), (plan.t_descend_s, m.duration_s),
                           (plan.t_track_s + 7.3, 7.3)):
        a, b = plan.update(t_plan), traj.update(t_traj)
        for x, y in zip(_derivs(a), _derivs(b)):
            assert x == pytest.approx(y, abs=1e-9)
    end = plan.update(1e4)
    assert end.pos_ned_m == pytest.approx((0.5, -0.3, -m.landing.descend_to_m))
    assert math.hypot(*end.vel_ned_m_s) == pytest.approx(0.0, abs=1e-12)
    assert [plan.phase_at(t) for t in (99.0, 100.2, 103.0, 110.0, 128.0, 200.0)] == [
        "hold_start", "takeoff", "takeoff", "track", "descend", "done"]


def test_plan_is_c4_across_every_join(tmp_path: Path) -> None:
    _, plan = _plan(tmp_path)
    eps = 1e-9
    for tb in (plan.t0_s, plan.t_takeoff_s, plan.t_track_s, plan.t_descend_s, plan.t_end_s):
        a, b = plan.update(tb - eps), plan.update(tb + eps)
        for k, (x, y) in enumerate(zip(_derivs(a), _derivs(b))):
            assert max(abs(p - q) for p, q in zip(x, y)) < 1e-5, (tb, k, x, y)


def _fd_errors(plan: Any, t: float, h: float) -> list[float]:
    """|central difference of derivative k - derivative k+1| for k = 0..3 (max over axes)."""
    lo, mid, hi = (_derivs(plan.update(t + d)) for d in (-h, 0.0, h))
    return [max(abs((hi[k][ax] - lo[k][ax]) / (2 * h) - mid[k + 1][ax]) for ax in range(3))
            for k in range(4)]


def test_plan_derivatives_match_finite_differences(tmp_path: Path) -> None:
    """Each derivative is the time derivative of the one below it, joins included.

    Between joins the central difference is second-order accurate. At a join the plan
    is C4, not C5: the crackle jumps, so the difference of jerk against snap is only
    first-order there, but it must still vanish with h (a jump in snap would not)."""
    _, plan = _plan(tmp_path)
    joins = (plan.t0_s, plan.t_takeoff_s, plan.t_track_s, plan.t_descend_s, plan.t_end_s)
    h = 1e-4
    ts = [plan.t0_s - 0.5 + i * 0.0371 for i in range(int((plan.t_end_s - plan.t0_s + 1.0)
                                                            / 0.0371))]
    smooth = [t for t in ts if min(abs(t - j) for j in joins) > 2 * h]
    assert len(smooth) > 700
    worst = max(max(_fd_errors(plan, t, h)) for t in smooth)
    assert worst < 1e-6, worst
    for tj in joins:
        e4, e5 = _fd_errors(plan, tj, 1e-4), _fd_errors(plan, tj, 1e-5)
        assert max(e4[:3]) < 1e-6, (tj, e4)
        assert e4[3] < 1e-2 and e5[3] < 0.2 * e4[3] + 1e-7, (tj, e4[3], e5[3])


def test_unscheduled_plan_holds_the_start_and_scheduling_does_not_jump(tmp_path: Path) -> None:
    m, _ = _plan(tmp_path)
    plan = build_reference_plan(m, (0.5, -0.3, 0.0))
    assert not plan.scheduled and plan.phase_at(1e9) == "hold_start"
    for t in (0.0, 50.0, 1e6):
        assert plan.update(t).pos_ned_m == plan.start.pos_ned_m
    later = plan.at(200.0)
    assert later.update(199.99) == plan.update(199.99)
    assert later.update(200.0 + 1e-9).pos_ned_m == pytest.approx(plan.start.pos_ned_m, abs=1e-9)
    assert later.duration_s == pytest.approx(later.t_end_s)


def test_plan_without_hold_and_with_own_touchdown(tmp_path: Path) -> None:
    _, plan = _plan(tmp_path, {"takeoff": {"hold_s": 0.0}, "landing": {"autopilot_land": False}})
    assert plan.t_takeoff_s == plan.t0_s
    assert plan.end.pos_ned_m == pytest.approx((0.5, -0.3, GROUND_OFFSET_M))
    eps = 1e-7
    a, b = plan.update(plan.t0_s - eps), plan.update(plan.t0_s + eps)
    assert max(abs(x - y) for x, y in zip(a.pos_ned_m, b.pos_ned_m)) < 1e-9


def test_plan_rejects_a_jump_a_naive_schedule_would_make(tmp_path: Path) -> None:
    """The check above can fail: a plan switching straight to the trajectory jumps."""
    m, plan = _plan(tmp_path)
    traj = from_config(m.trajectory)
    naive_before = plan.update(plan.t_takeoff_s - 1e-7)
    naive_after = traj.update(0.0)
    assert math.dist(naive_before.pos_ned_m, naive_after.pos_ned_m) > 1.0


# --------------------------------------------------------------------------- monitor, builder


def _state(pos: Any = (0.0, 0.0, -1.0), vel: Any = (0.0, 0.0, 0.0), tilt: float = 0.0,
           omega: Any = (0.0, 0.0, 0.0)) -> VehicleState:
    c, s = math.cos(tilt), math.sin(tilt)
    rot = (1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    return VehicleState(5.0, pos, vel, rot, omega)


def test_check_safety(tmp_path: Path) -> None:
    m = make_mission(tmp_path, {"safety": {"geofence": {"kind": "cylinder", "radius_m": 3.0,
                                                        "min_z_m": -4.0, "max_z_m": 0.5}}})
    s = m.safety
    assert check_safety(s, _state()) is None
    assert "tilt 61.0 deg" in check_safety(s, _state(tilt=math.radians(61)))
    assert "speed" in check_safety(s, _state(vel=(8.0, 7.0, 0.0)))
    assert "body rate" in check_safety(s, _state(omega=(0.0, 11.0, 0.0)))
    assert "cylinder axis" in check_safety(s, _state(pos=(2.5, 2.5, -1.0)))
    assert "cylinder top" in check_safety(s, _state(pos=(0.0, 0.0, -4.5)))
    box = make_mission(tmp_path, {"safety": {"geofence": {
        "kind": "box", "min_ned_m": [-1, -1, -3], "max_ned_m": [1, 1, 0.5]}}}).safety
    assert check_safety(box, _state(pos=(0.5, 0.5, -2.0))) is None
    assert "y = 1.50 m outside the box" in check_safety(box, _state(pos=(0.0, 1.5, -2.0)))


class _Msg:
    def __init__(self, kind: str, src: tuple[int, int] = (1, 1), **fields: Any) -> None:
        self._kind, self._src = kind, src
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._kind

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


def test_observation_builder() -> None:
    b = ObservationBuilder(1, 1)
    hb = dict(autopilot=12, base_mode=129, custom_mode=6 << 16, system_status=4, type=2)
    assert b.observe(_Msg("HEARTBEAT", **hb), 1.0)
    assert not b.observe(_Msg("HEARTBEAT", src=(1, 190), **hb), 1.1)  # another component
    assert not b.observe(_Msg("HEARTBEAT", src=(255, 190), **hb), 1.1)  # a GCS
    assert b.observe(_Msg("COMMAND_ACK", command=176, result=0), 1.2)
    assert b.observe(_Msg("PARAM_VALUE", param_id="GUID_OPTIONS\x00\x00", param_value=8.0), 1.3)
    assert b.observe(_Msg("EXTENDED_SYS_STATE", landed_state=1), 1.3)
    assert b.observe(_Msg("AUTOPILOT_VERSION", flight_sw_version=7, capabilities=128), 1.3)
    assert not b.observe(_Msg("ATTITUDE", roll=0.0), 1.3)
    b.interrupt_requested = True
    o = b.build(2.0, _state(), 0.25)
    assert o.heartbeat is not None and o.heartbeat.armed and o.heartbeat_rx_s == 1.0
    assert o.acks == ((176, 0),) and o.param_values == {"GUID_OPTIONS": 8.0}
    assert o.landed_state == 1 and o.autopilot_version == AutopilotVersion(7, 128)
    assert o.state_time_s == 5.0 and o.state_rx_s == 1.75 and o.pos_ned_m == (0.0, 0.0, -1.0)
    assert o.is_armed() and o.interrupt_requested and o.yaw_rad == pytest.approx(0.0)
    o2 = b.build(2.1)
    assert o2.acks == () and o2.param_values == {} and o2.heartbeat == o.heartbeat
    assert o2.state_time_s == 5.0


# --------------------------------------------------------------------------- mission keys


def test_new_mission_sections_load(tmp_path: Path) -> None:
    m = make_mission(tmp_path, {
        "autopilot": "ardupilot",
        "link": {"url": "tcp:127.0.0.1:5760", "sysid": 42, "signing_key_file": "key.bin"},
        "vehicle": {"thrust_max_n": 6.0, "torque_max_nm": [0.1, 0.1, 0.05],
                    "thrust_curve": {"kind": "quadratic", "quad_a": 0.7}},
        "safety": {"action": "hold", "geofence": {"kind": "box", "min_ned_m": [-5, -5, -4],
                                                  "max_ned_m": [5, 5, 1]}},
    })
    assert m.autopilot == "ardupilot" and m.link.url == "tcp:127.0.0.1:5760"
    assert m.link.sysid == 42 and m.link.compid == 191 and m.link.target_compid == 1
    assert m.vehicle.torque_max_nm == (0.1, 0.1, 0.05)
    assert m.thrust_curve is not None and m.thrust_curve.kind == "quadratic"
    assert m.thrust_curve.to_newtons(1.0) == pytest.approx(6.0)
    assert m.thrust_curve.to_newtons(0.5) == pytest.approx(6.0 * (0.7 * 0.25 + 0.3 * 0.5))
    assert m.vehicle.thrust_curve is m.thrust_curve and m.vehicle.thrust_curve_quad_a == 0.7
    assert m.safety.geofence.max_ned_m == (5.0, 5.0, 1.0) and m.safety.action == "hold"
    d = load_mission(BASE)
    assert d.link.url == "udpin:127.0.0.1:14540" and d.link.sysid is None
    assert d.link.heartbeat_timeout_s == 5.0 and d.autopilot == "auto" and d.prime_s == 1.5
    assert (d.takeoff.duration_s, d.takeoff.hold_s) == (6.0, 1.0)
    assert (d.landing.duration_s, d.landing.descend_to_m, d.landing.autopilot_land) == (
        6.0, 0.3, True)
    assert d.safety.state_timeout_s == 0.5 and d.safety.max_tilt_deg == 60.0
    assert d.safety.action == "land" and not d.safety.allow_kill
    assert d.safety.geofence.kind == "none" and d.thrust_curve is None
    assert d.vehicle.thrust_curve is None and d.vehicle.thrust_curve_kind == "linear"


BAD_FLIGHT_KEYS = [
    ({"link": {"target_sysid": 0}}, "link.target_sysid", "[1, 255]"),
    ({"link": {"compid": 1.5}}, "link.compid", "an integer"),
    ({"link": {"urll": "x"}}, "link.urll", "did you mean 'url'"),
    ({"link": {"heartbeat_timeout_s": 0}}, "link.heartbeat_timeout_s", "(0, 600] s"),
    ({"autopilot": "px5"}, "autopilot", "did you mean 'px4'"),
    ({"prime_s": 0.5}, "prime_s", "[1, 60] s"),
    ({"takeoff": {"duration_s": 0}}, "takeoff.duration_s", "(0, 600] s"),
    ({"takeoff": {"hold_s": -1}}, "takeoff.hold_s", "[0, 60] s"),
    ({"landing": {"descend_to_m": 0}}, "landing.descend_to_m", "(0, 100] m"),
    ({"landing": {"autopilot_land": "yes"}}, "landing.autopilot_land", "true or false"),
    ({"vehicle": {"thrust_curve": {"quad_a": 1.5}}}, "vehicle.thrust_curve.quad_a", "[0, 1]"),
    ({"vehicle": {"thrust_max_n": None, "thrust_curve": {"kind": "quadratic"}}},
     "vehicle.thrust_curve.kind", "needs vehicle.thrust_max_n"),
    ({"vehicle": {"torque_max_nm": [0.1, 0.1]}}, "vehicle.torque_max_nm", "a list of 3"),
    ({"safety": {"action": "stop"}}, "safety.action", "allow_kill"),
    ({"safety": {"action": "abort"}}, "safety.action", "one of 'hold', 'land', 'stop'"),
    ({"safety": {"max_tilt_deg": 0}}, "safety.max_tilt_deg", "(0, 180] deg"),
    ({"safety": {"geofence": {"kind": "box"}}}, "safety.geofence.min_ned_m", "is required"),
    ({"safety": {"geofence": {"kind": "box", "min_ned_m": [0, 0, 0], "max_ned_m": [1, 1, 0]}}},
     "safety.geofence.min_ned_m[2]", "must be < safety.geofence.max_ned_m[2] = 0"),
    ({"safety": {"geofence": {"kind": "cylinder"}}}, "safety.geofence.radius_m", "is required"),
    ({"safety": {"geofence": {"kind": "cylinder", "radius_m": 3, "min_z_m": 1, "max_z_m": -1}}},
     "safety.geofence.min_z_m", "must be < safety.geofence.max_z_m"),
    ({"safety": {"geofence": {"kind": "sphere"}}}, "safety.geofence.kind", "one of"),
]


@pytest.mark.parametrize(("edits", "key", "why"), BAD_FLIGHT_KEYS)
def test_bad_flight_keys(tmp_path: Path, edits: dict, key: str, why: str) -> None:
    f = mission_file(tmp_path, edits, "bad.yaml")
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    msg = str(ei.value)
    assert str(f) in msg and f"{key} = " in msg and why in msg, msg


@pytest.mark.parametrize(("dialect", "version", "refused"), [
    ("px4", 0x010D0300, False), ("px4", 0x010E0000, True), ("ardupilot", 0x04050000, True)])
def test_torque_output_refused_where_unsupported(dialect: str, version: int,
                                                  refused: bool) -> None:
    """SET_ACTUATOR_CONTROL_TARGET: gone in PX4 1.14, never in ArduPilot."""
    why = torque_output_unsupported("torque", dialect, version)
    assert (why is not None) == refused
    if refused:
        assert "controller.output: rate" in why
    assert torque_output_unsupported("rate", dialect, version) is None


def test_acks_for_somebody_else_are_ignored() -> None:
    """A COMMAND_ACK addressed to another system (a rogue's command) is not ours."""
    b = ObservationBuilder(1, 1, own_ids=(1, 191))
    assert not b.observe(_Msg("COMMAND_ACK", command=400, result=0, target_system=66,
                              target_component=1), 1.0)
    assert b.observe(_Msg("COMMAND_ACK", command=400, result=0, target_system=1,
                          target_component=191), 1.0)
    assert b.observe(_Msg("COMMAND_ACK", command=176, result=0, target_system=0,
                          target_component=0), 1.0)
    assert b.build(1.1).acks == ((400, 0), (176, 0))
