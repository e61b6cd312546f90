"""The bundled SITL against what PX4 and ArduCopter do (docs/autopilot-conformance.md).

Each test names the autopilot source it follows and, where the behaviour was observed
on the real SITL builds (docs/real-sitl.md), the numbers measured there. Flights run in
lockstep (sim time, a few seconds each); plants are the demo plant with the autopilot
version, parameters or switches a test needs (:func:`sitl_helpers.write_plant`).
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path
from typing import Any

import pytest
from sitl_helpers import (
    ACCEPTED,
    ATT_IGN,
    DENIED,
    FAILED,
    LAND,
    LEVEL_Q,
    LOITER,
    OFFBOARD,
    ROLL_RATE_IGN,
    TEMPORARILY_REJECTED,
    THRUST_IGN,
    YAW_RATE_IGN,
    MavClient,
    att_sp,
    euler_from_q,
    hover_sp,
    mavlink,
    px4_mode,
    q_from_euler,
    rate_sp,
    sitl_pool,
    write_plant,
)

SAFETY_ARMED = 128
STANDBY, ACTIVE, CRITICAL, TERMINATED = 3, 4, 5, 7
ON_GROUND, IN_AIR, LANDING = 1, 2, 4
RTL, TAKEOFF, TERMINATION = (4, 5), (4, 2), (10, 0)
AC_GUIDED_NOGPS, AC_LAND = 20, 9
ODOMETRY_ID = mavlink.MAVLINK_MSG_ID_ODOMETRY
HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MAV_SEVERITY_INFO = 6
HOVER_U = 0.2 * (9.8 + 0.3) / 8.0  # the demo plant's hover thrust, normalized


@pytest.fixture
def sitl(tmp_path: Path) -> Any:
    with sitl_pool(tmp_path) as start:
        yield start


def _armed(m: Any) -> bool:
    return bool(m.base_mode & SAFETY_ARMED)


def _plant(tmp_path: Path, name: str = "plant.yaml", **kw: Any) -> Path:
    return write_plant(tmp_path / name, **kw)


# ============================================================ ArduCopter streams (item 1)
def test_ardupilot_streams_nothing_until_asked(sitl: Any) -> None:
    """AP_MAV_DEFAULT_STREAM_RATE_* = 0 (copter): HEARTBEAT only, HOME_POSITION once.
    Verified on AC 4.8: HEARTBEAT 1 Hz only."""
    c = sitl(speed=5, autopilot="ardupilot", duration=60, state_hz=None).client
    c.wait_until(lambda: len(c.collect("HEARTBEAT")) >= 5, timeout=10, what="5 heartbeats")
    assert set(c.by_type) <= {"HEARTBEAT", "HOME_POSITION"}, set(c.by_type)
    assert len(c.collect("HOME_POSITION")) == 1


@pytest.mark.parametrize("version", ["4.5.0", "4.8.0"])
def test_ardupilot_has_no_odometry(sitl: Any, tmp_path: Path, version: str) -> None:
    """GCS_MAVLINK::set_message_interval: no ap_message for 331 -> DENIED and the SITL
    text; GET -> MESSAGE_INTERVAL 0 + FAILED; REQUEST_MESSAGE -> FAILED (all verified on
    AC 4.8). ATTITUDE_QUATERNION and LOCAL_POSITION_NED at one interval share each
    time_boot_ms; intervals are whole ms; below 3 ms: DENIED with a text (4.7+) or capped
    (4.5), cap_message_interval at 400 Hz (verified 4.8: 2500 us DENIED, 3000 accepted)."""
    plant = _plant(tmp_path, version=version)
    c = sitl(speed=5, autopilot="ardupilot", duration=60, state_hz=None, plant=plant).client
    mark = c.mark
    assert c.set_interval(ODOMETRY_ID, 4000) == DENIED
    t = c.wait("STATUSTEXT", lambda m: m.text == "No ap_message for mavlink id (331)",
               since=mark, timeout=5)
    assert t.msg.severity == MAV_SEVERITY_INFO
    mark = c.mark
    assert c.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, ODOMETRY_ID) == FAILED
    mi = c.wait("MESSAGE_INTERVAL", lambda m: m.message_id == ODOMETRY_ID, since=mark)
    assert mi.msg.interval_us == 0  # "not available"
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, ODOMETRY_ID) == FAILED
    c.request_state(100.0)
    c.run_sim(0.3)
    mark = c.mark
    c.run_sim(0.5)
    aq = [r.msg.time_boot_ms for r in c.collect("ATTITUDE_QUATERNION", since=mark)]
    lpn = [r.msg.time_boot_ms for r in c.collect("LOCAL_POSITION_NED", since=mark)]
    assert {b - a for a, b in zip(aq, aq[1:])} == {10}
    assert set(aq[1:-1]) <= set(lpn)  # the pair shares each step
    assert "ODOMETRY" not in c.by_type
    mark = c.mark
    fast = c.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 2500)
    if version == "4.8.0":
        assert fast == DENIED
        c.wait("STATUSTEXT", lambda m: "too fast" in m.text, since=mark, timeout=5)
    else:
        assert fast == ACCEPTED
        mark = c.mark
        c.run_sim(0.1)
        aq = [r.msg.time_boot_ms for r in c.collect("ATTITUDE_QUATERNION", since=mark)]
        assert {b - a for a, b in zip(aq, aq[1:])} == {3}, aq  # capped to 3 ms


def test_ardupilot_lockstep_state_is_the_pair(sitl: Any) -> None:
    """Lockstep on ArduCopter: the state is LOCAL_POSITION_NED + ATTITUDE_QUATERNION at
    the ATTITUDE_QUATERNION interval, and the SITL waits for its answer."""
    c = sitl(lockstep=True, autopilot="ardupilot", duration=60, state_hz=250.0).client
    c.run_sim(0.4)
    states = [r.msg.time_usec for r in c.collect("STATE")]
    assert len(states) >= 90
    assert {b - a for a, b in zip(states[1:], states[2:])} == {4000}
    assert "ODOMETRY" not in c.by_type
    c.lockstep = False  # no more answers: the sim time stops
    n = len(c.collect("STATE"))
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        c.pump(0.05)
    assert len(c.collect("STATE")) <= n + 1
    c.lockstep = True
    last = c.collect("STATE")[-1].msg.time_usec  # answer the last one: it steps on
    c.send(c.mav.timesync_encode(0, last * 1000))
    c.run_sim(0.2, timeout=10)


# ============================================================ PX4 OFFBOARD entry (item 2)
def test_px4_main_offboard_entry(sitl: Any, tmp_path: Path) -> None:
    """1.14+: UserModeIntention::change allows any switch disarmed (verified: OFFBOARD
    with no setpoint ACCEPTED); arming then needs the signal (verified: TEMPORARILY_REJECTED,
    "Arming denied: Resolve system health failures first"); offboardCheck: one setpoint
    younger than COM_OF_LOSS_T is the signal (verified in the air: 0.1 s old ACCEPTED,
    1.3 s old TEMPORARILY_REJECTED)."""
    c = sitl(lockstep=True, duration=60, plant=_plant(tmp_path, version="1.17.0")).client
    assert c.set_mode(*OFFBOARD) == ACCEPTED
    mark = c.mark
    assert c.arm() == TEMPORARILY_REJECTED
    c.wait("STATUSTEXT", lambda m: m.text.startswith("Arming denied"), since=mark)
    sp = rate_sp(0.0, 0.0, 0.0, 0.3, ATT_IGN | YAW_RATE_IGN)
    once = max(c.answered_us, 0) + 20_000
    c.setpoint = lambda odo: sp if odo.time_usec == once else None
    c.run_sim(0.1)
    assert c.arm() == ACCEPTED  # one setpoint: the signal
    c.setpoint = hover_sp(-1.5)
    c.run_sim(2.0)
    assert c.set_mode(*LOITER) == ACCEPTED
    c.setpoint = None
    c.run_sim(1.3)
    assert c.set_mode(*OFFBOARD) == TEMPORARILY_REJECTED  # the last one is 1.3 s old
    once = c.answered_us + 20_000
    hover = hover_sp(-1.5)
    c.setpoint = lambda odo: hover(odo) if odo.time_usec == once else None
    c.run_sim(0.1)
    assert c.set_mode(*OFFBOARD) == ACCEPTED


# ============================================================ PX4 offboard loss (item 3)
LOSS_CASES = [
    # version, parameters, the mode (or "disarmed") right after COM_OF_LOSS_T
    ("1.17.0", {}, RTL),  # main, no RC: COM_OBL_RC_ACT 0 -> NAV_RCL_ACT 2 (verified)
    ("1.17.0", {"NAV_RCL_ACT": 3}, LAND),
    ("1.17.0", {"COM_OBL_RC_ACT": 4}, LAND),
    ("1.17.0", {"COM_OBL_RC_ACT": 5}, LOITER),
    ("1.17.0", {"COM_OBL_RC_ACT": 6}, TERMINATION),
    ("1.17.0", {"COM_OBL_RC_ACT": 7}, "disarmed"),
    ("1.13.3", {}, LAND),  # 1.13, no RC: COM_OBL_ACT 0
    ("1.13.3", {"COM_OBL_ACT": 1}, LOITER),
    ("1.13.3", {"COM_OBL_ACT": 2}, RTL),
]


@pytest.mark.parametrize(("version", "params", "expect"), LOSS_CASES,
                         ids=[f"{v}-{p or 'default'}" for v, p, _ in LOSS_CASES])
def test_px4_offboard_loss_action(sitl: Any, tmp_path: Path, version: str,
                                  params: dict, expect: Any) -> None:
    """Failsafe::checkModeFallback / fromOffboardLossActParam (main), set_nav_state's
    COM_OBL_ACT (1.13): the action at once after COM_OF_LOSS_T (verified on main:
    AUTO.RTL 1.05-1.11 s after the last setpoint, no hold)."""
    plant = _plant(tmp_path, version=version, params={"SIM_FS_HOLD_T": 0.0, **params})
    c = sitl(lockstep=True, duration=60, plant=plant).client
    assert c.set_interval(HEARTBEAT_ID, 20000) == ACCEPTED
    c.takeoff_offboard(thrust=0.3, climb_s=0.1, prime_s=0.2)
    c.setpoint = hover_sp(-1.5)
    c.run_sim(1.5)
    c.setpoint = None
    t_last = c.answered_us
    fs = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) != OFFBOARD or not _armed(m),
                timeout=20)
    assert 1.0 < (fs.sim_us - t_last) / 1e6 <= 1.05
    m = fs.msg
    if expect == "disarmed":
        assert not _armed(m)
        return
    assert px4_mode(m.custom_mode) == expect and _armed(m)
    assert m.system_status == (TERMINATED if expect == TERMINATION else CRITICAL)
    if expect == TERMINATION:  # motors off: it falls
        c.run_sim(0.3)
        assert c.odometry().vz > 2.0


def test_px4_rtl_climbs_returns_and_lands(sitl: Any, tmp_path: Path) -> None:
    """RTL::computeReturnAltitude (multicopter defaults: NAV_ACC_RAD 2, RTL_MIN_DIST 10,
    cone 45 deg): between 2 and 10 m from home the return altitude is the cone's, never
    below the current one; it climbs there, flies home, lands and disarms. The drift from
    home comes from a gust timed from lift-off (plant event ``after_takeoff_s``)."""
    plant = _plant(tmp_path, version="1.17.0", params={"SIM_FS_HOLD_T": 0.0},
                   events=[{"after_takeoff_s": 0.3, "gust_m_s2": [3.0, 0.0, 0.0],
                            "duration_s": 1.0}])
    c = sitl(lockstep=True, duration=90, plant=plant).client
    assert c.set_interval(HEARTBEAT_ID, 20000) == ACCEPTED
    c.takeoff_offboard(thrust=0.3, climb_s=0.1, prime_s=0.2)
    c.setpoint = hover_sp(-2.0)
    c.run_sim(1.6)
    mark = c.mark
    c.setpoint = None  # lost: main's default action is RTL
    rtl = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) == RTL, timeout=20)
    o = c.odometry()
    dist = math.hypot(o.x, o.y)
    assert 2.0 < dist < 10.0, dist
    cone_alt = dist  # dist / tan(45 deg) above home, at least 2 NAV_ACC_RAD = 4 m
    expect_alt = min(max(max(cone_alt, 4.0), -o.z), 30.0)
    said = c.wait("STATUSTEXT", lambda m: m.text.startswith("RTL: start return at"),
                  since=mark).msg.text
    # PX4's words (verified: "RTL: start return at 495 m (5 m above destination)")
    alt = float(said.split("(")[1].split(" m above destination")[0])
    assert alt == pytest.approx(expect_alt, abs=0.6), (said, expect_alt)
    disarmed = c.wait("HEARTBEAT", lambda m: not _armed(m), timeout=60, since=rtl.seq)
    zs = [(r.msg.x, r.msg.y, r.msg.z) for r in c.collect("ODOMETRY", since=rtl.seq,
                                                          until=disarmed.seq)]
    top = min(z for _, _, z in zs)
    assert expect_alt - 0.3 < -top < expect_alt + 0.8, (top, expect_alt)
    # it climbed before it went home: the first time near home it was at the top
    near = next(i for i, (x, y, _) in enumerate(zs) if math.hypot(x, y) < 2.0)
    assert -zs[near][2] > expect_alt - 0.5
    end = c.odometry()
    assert math.hypot(end.x, end.y) < 2.0 and end.z == 0.0


# ============================================================ PX4 THROTTLE_IGNORE (item 4)
def test_px4_throttle_ignore_counts_and_flies_zero_thrust(sitl: Any) -> None:
    """handle_message_set_attitude_target: THROTTLE_IGNORE is not looked at for the
    offboard signal (verified: mask 192 opens OFFBOARD), and fill_thrust is skipped on a
    zero-initialised setpoint: zero collective thrust."""
    c = sitl(lockstep=True, duration=60).client
    ti = (ATT_IGN | YAW_RATE_IGN | THRUST_IGN, LEVEL_Q, (0.0, 0.0, 0.0), 0.9)
    c.prime(ti, sim_s=0.2)
    assert c.set_mode(*OFFBOARD) == ACCEPTED  # THROTTLE_IGNORE setpoints are a signal
    assert c.set_mode(*LOITER) == ACCEPTED
    c.takeoff_offboard(thrust=0.3, climb_s=0.1, prime_s=0.2)
    c.setpoint = hover_sp(-3.0)
    c.run_sim(2.5)
    assert c.odometry().z < -2.5
    c.setpoint = lambda odo: ti
    c.run_sim(0.3)
    assert c.odometry().vz > 2.0  # falling: zero thrust
    assert c.latest("ATTITUDE_TARGET").thrust == 0.0
    c.run_sim(1.2)  # longer than COM_OF_LOSS_T: still a signal, no failsafe
    assert px4_mode(c.heartbeat_now().custom_mode) == OFFBOARD


# ============================================================ PX4 telemetry, text (item 5)
def test_px4_health_messages_for_mavsdk(sitl: Any) -> None:
    """What MAVSDK's TelemetryImpl needs for health_all_ok and is_armable: SYS_STATUS
    gyro/accel/mag/GPS present and healthy plus MAV_SYS_STATUS_PREARM_CHECK in health
    (PX4 main sends it so), HOME_POSITION (0.5 Hz), GPS_RAW_INT with a 3D fix and >= 8
    satellites, GLOBAL_POSITION_INT around PX4 SIH's home."""
    c = sitl(speed=5, duration=60).client
    c.run_sim(2.2)
    s = c.latest("SYS_STATUS")
    want = 0x1 | 0x2 | 0x4 | 0x20
    assert s.onboard_control_sensors_present & want == want
    assert s.onboard_control_sensors_health & (want | mavlink.MAV_SYS_STATUS_PREARM_CHECK) \
        == want | mavlink.MAV_SYS_STATUS_PREARM_CHECK
    h = c.latest("HOME_POSITION")
    assert (h.latitude, h.longitude) == (473977420, 85455940) and h.altitude == 489400
    g = c.latest("GPS_RAW_INT")
    assert g.fix_type >= 3 and g.satellites_visible >= 8
    gp = c.latest("GLOBAL_POSITION_INT")
    assert (gp.lat, gp.lon, gp.relative_alt) == (473977420, 85455940, 0)
    assert len(c.collect("GLOBAL_POSITION_INT")) > len(c.collect("GPS_RAW_INT"))


def test_statustext_chunks_and_gcs_gating(sitl: Any, tmp_path: Path) -> None:
    """MavlinkStreamStatustext::send: texts over 50 characters in 50-character chunks, one
    id, chunk_seq 0, 1 (verified); with ``statustext_gcs_only`` only to a link that sent a
    GCS HEARTBEAT (verified: none to an ONBOARD_CONTROLLER link), queued up to 5 s."""
    plant = _plant(tmp_path, version="1.17.0", statustext_gcs_only=True)
    c = sitl(speed=5, duration=60, plant=plant).client
    assert c.set_mode(*OFFBOARD) == ACCEPTED
    mark = c.mark
    assert c.arm() == TEMPORARILY_REJECTED  # "Arming denied: Resolve system health ..."
    c.run_sim(0.5)
    assert c.collect("STATUSTEXT", since=mark) == []  # the client heartbeats as ONBOARD
    c.send(c.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                  0))
    c.wait("STATUSTEXT", lambda m: m.chunk_seq == 1, since=mark, timeout=5)
    chunks = [r.msg for r in c.collect("STATUSTEXT", since=mark)
              if r.msg.text.startswith("Arming") or r.msg.chunk_seq == 1]
    assert [m.chunk_seq for m in chunks] == [0, 1] and chunks[0].id == chunks[1].id != 0
    assert len(chunks[0].text) == 50
    assert (chunks[0].text + chunks[1].text).rstrip("\t") == \
        "Arming denied: Resolve system health failures first"


def test_px4_nav_takeoff(sitl: Any) -> None:
    """Commander::handle_command NAV_TAKEOFF -> AUTO.TAKEOFF (accepted disarmed: it only
    sets the mode); Takeoff::set_takeoff_position: param7 NaN -> "Using default takeoff
    altitude: 2.5 m" (MIS_TAKEOFF_ALT) above the current altitude; done -> AUTO.LOITER
    (verified: AUTO.LOITER at about 2.6 m)."""
    c = sitl(lockstep=True, duration=60).client
    mark = c.mark
    nan = math.nan
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) == \
        ACCEPTED
    assert px4_mode(c.heartbeat_now().custom_mode) == TAKEOFF
    c.wait("STATUSTEXT", lambda m: "Using default takeoff altitude: 2.5 m" in m.text,
           since=mark)
    assert c.arm() == ACCEPTED
    loiter = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) == LOITER, timeout=30)
    assert c.odometry().z == pytest.approx(-2.5, abs=0.3)
    c.run_sim(2.0)
    assert c.odometry().z == pytest.approx(-2.5, abs=0.15)  # it holds there
    assert loiter.sim_us < 6e6


# ============================================================ ArduCopter (item 6)
def _ap(sitl: Any, tmp_path: Path, version: str = "4.5.0", attitude_target: bool = True,
        **params: float) -> MavClient:
    plant = _plant(tmp_path, version=version, ardupilot={"attitude_target": attitude_target})
    c = sitl(lockstep=True, autopilot="ardupilot", duration=90, plant=plant).client
    for name, value in params.items():
        assert c.param_set(name, value).param_value == pytest.approx(value)
    assert c.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 20000) == ACCEPTED
    assert c.set_mode(AC_GUIDED_NOGPS) == ACCEPTED
    return c


@pytest.mark.parametrize("version", ["4.5.0", "4.8.0"])
def test_ardupilot_spool_after_arming(sitl: Any, tmp_path: Path, version: str) -> None:
    """ARMING_DELAY_SEC (2 s, no motor interlock) then output_logic's spool (MOT_SPOOL_TIME
    0.5 s): no thrust before. Verified on AC 4.8: land_complete cleared (the attitude target
    moving, landed_state IN_AIR) 2.53 s after arming. Landed and spooled, landed_state is
    IN_AIR while still on the ground (4.8 verified); HEARTBEAT STANDBY until then."""
    c = _ap(sitl, tmp_path, version, GUID_OPTIONS=8)
    assert c.arm() == ACCEPTED
    t_arm = c.sim_us
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.6)  # 4.8 N: well above the weight
    lift = c.wait("STATE", lambda s: s.z < -0.01, timeout=20)
    dt = (lift.msg.time_usec - t_arm) / 1e6
    assert 2.45 < dt < 2.75, dt
    assert c.latest("HEARTBEAT").system_status in (STANDBY, ACTIVE)


def test_ardupilot_rates_integrate_on_the_ground(sitl: Any, tmp_path: Path) -> None:
    """input_rate_bf_roll_pitch_yaw_rads + update_attitude_target after the spool, on the
    ground (AC 4.8 verified with GUID_OPTIONS 8, roll rate 0.2 rad/s, thrust 0.1: the
    ATTITUDE_TARGET roll grew at 0.2 rad/s once spooled (9.05 deg after 0.79 s) while the
    vehicle stayed level; rates 0 kept it; thrust 0 for 3 s neither levelled it nor brought
    landed_state back to ON_GROUND; thrust 0.6 then rolled the vehicle to the target)."""
    c = _ap(sitl, tmp_path, "4.8.0", GUID_OPTIONS=8)
    assert c.arm() == ACCEPTED
    t_arm = c.sim_us
    c.setpoint = lambda odo: rate_sp(0.2, 0.0, 0.0, 0.1)
    c.run_sim(3.3)
    roll_t = euler_from_q(c.latest("ATTITUDE_TARGET").q)[0]
    spooled = t_arm / 1e6 + 2.5
    assert roll_t == pytest.approx(0.2 * (c.sim_us / 1e6 - spooled), abs=0.03)
    s = c.odometry()
    assert s.z == 0.0 and abs(euler_from_q(s.q)[0]) < 1e-6  # on the ground, level
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.0, 0.1)
    c.run_sim(0.5)
    held = euler_from_q(c.latest("ATTITUDE_TARGET").q)[0]
    assert held == pytest.approx(roll_t + 0.02, abs=0.03)
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.0, 0.0)
    c.run_sim(1.5)
    assert euler_from_q(c.latest("ATTITUDE_TARGET").q)[0] == pytest.approx(held, abs=0.01)
    assert c.latest("EXTENDED_SYS_STATE").landed_state == IN_AIR
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.0, 0.6)
    c.run_sim(0.4)
    assert euler_from_q(c.odometry().q)[0] > 0.7 * held  # it rolled to the target


def test_ardupilot_angle_boost(sitl: Any, tmp_path: Path) -> None:
    """get_throttle_boosted: thrust-as-thrust / cos(measured lean) (x10 at most): a tilted
    hover keeps its altitude with ATC_ANGLE_BOOST 1 and sinks without it."""
    sink = {}
    for boost in (1, 0):
        c = _ap(sitl, tmp_path / f"b{boost}", "4.5.0", GUID_OPTIONS=8, ATC_ANGLE_BOOST=boost)
        assert c.arm() == ACCEPTED
        c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.32)
        c.wait("STATE", lambda s: s.z < -1.0, timeout=20)
        tilt = q_from_euler(0.4, 0.0, 0.0)
        c.setpoint = lambda odo, q=tilt: att_sp(q, HOVER_U)
        c.run_sim(0.6)  # at the tilt (ATC_INPUT_TC)
        v0 = c.odometry().vz
        c.run_sim(0.6)
        sink[boost] = (c.odometry().vz - v0) / 0.6  # vertical acceleration, down
    # g (1 - cos 0.4) = 0.78 m/s^2 without the boost
    assert abs(sink[1]) < 0.2 and sink[0] > 0.5, sink


@pytest.mark.parametrize("version", ["4.5.0", "4.8.0"])
def test_ardupilot_guided_rules_by_version(sitl: Any, tmp_path: Path, version: str) -> None:
    """handle_message_set_attitude_target: 4.6+ THROTTLE_IGNORE, partial rates and a
    non-unit quaternion -> hold_position (verified 4.8: THROTTLE_IGNORE in flight held the
    altitude); 4.5: such messages ignored (the last target stays)."""
    c = _ap(sitl, tmp_path, version)
    assert c.arm() == ACCEPTED
    c.run_sim(2.1)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.7)  # climb at 1 m/s
    c.run_sim(2.0)
    # thrust 0.9 would be a 2 m/s climb; 4.5 ignores THROTTLE_IGNORE and the bad quaternion
    # (the 1 m/s climb goes on) and flies partial rates (the ignored one 0)
    bad = [((ATT_IGN | THRUST_IGN, LEVEL_Q, (0.0, 0.0, 0.0), 0.9), -1.0),
           ((ATT_IGN | ROLL_RATE_IGN, LEVEL_Q, (0.0, 0.0, 0.0), 0.9), -2.0),
           ((7, (1.2, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.9), -1.0)]
    for sp, vz_45 in bad:
        c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.7)
        c.run_sim(0.8)
        c.setpoint = lambda odo, sp=sp: sp
        c.run_sim(1.5)
        vz = c.odometry().vz
        if version == "4.8.0":
            assert abs(vz) < 0.2, (sp, vz)  # hold_position
        else:
            assert vz == pytest.approx(vz_45, abs=0.1), (sp, vz)
    assert c.heartbeat_now().custom_mode == AC_GUIDED_NOGPS


def test_ardupilot_land_detects_touchdown_and_disarms(sitl: Any, tmp_path: Path) -> None:
    """ModeLand: LAND_SPEED (4.5; 4.8 LAND_SPD_MS) 0.5 m/s below LAND_ALT_LOW; landed after
    LAND_DETECTOR_TRIGGER_SEC (1 s) at the throttle's lower limit, then disarmed once idle,
    without DISARM_DELAY (verified 4.8: 0.51 m/s, disarmed 2.1 s after touchdown)."""
    c = _ap(sitl, tmp_path)
    assert c.arm() == ACCEPTED
    c.run_sim(2.1)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.7)
    c.wait("STATE", lambda s: s.z < -1.5, timeout=20)
    c.setpoint = None
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    c.run_sim(1.5)
    # 0.5 m/s, less the slow integral on the demo plant's unmodelled 0.3 m/s^2 disturbance
    assert c.odometry().vz == pytest.approx(0.55, abs=0.15)
    assert c.latest("EXTENDED_SYS_STATE").landed_state == LANDING
    down = c.wait("STATE", lambda s: s.z == 0.0, timeout=30)
    off = c.wait("HEARTBEAT", lambda m: not _armed(m), timeout=30)
    dt = (off.sim_us - down.msg.time_usec) / 1e6
    assert 1.0 <= dt <= 2.2, dt
    assert off.msg.custom_mode == AC_LAND


def test_ardupilot_disarm_delay_on_the_ground(sitl: Any, tmp_path: Path) -> None:
    """Copter::auto_disarm_check: landed and idle for DISARM_DELAY (10 s by default), in
    any mode."""
    c = _ap(sitl, tmp_path)
    assert c.arm() == ACCEPTED
    t_arm = c.sim_us
    off = c.wait("HEARTBEAT", lambda m: not _armed(m), timeout=60)
    assert (off.sim_us - t_arm) / 1e6 == pytest.approx(10.0, abs=1.05)  # 1 Hz heartbeats


def test_ardupilot_gcs_failsafe_counts_the_gcs_sysid(sitl: Any, tmp_path: Path) -> None:
    """Copter::failsafe_gcs_check: FS_GCS_ENABLE acts only once a HEARTBEAT from
    SYSID_MYGCS (255) was seen, FS_GCS_TIMEOUT after the last one (5 LAND here); a
    companion's own heartbeats (sysid 245 here, 1 in the app) never feed it."""
    c = _ap(sitl, tmp_path, FS_GCS_ENABLE=5)
    assert c.arm() == ACCEPTED
    c.run_sim(2.1)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.6)
    c.wait("STATE", lambda s: s.z < -1.0, timeout=20)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.5)
    c.run_sim(6.0)  # the companion heartbeats all along: no failsafe
    assert c.heartbeat_now().custom_mode == AC_GUIDED_NOGPS
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    c.send_raw(gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                    0, 0, 0).pack(gcs))
    t_hb = c.sim_us
    fs = c.wait("HEARTBEAT", lambda m: m.custom_mode == AC_LAND, timeout=30)
    assert (fs.sim_us - t_hb) / 1e6 == pytest.approx(5.0, abs=1.05)  # 1 Hz heartbeats
    assert fs.msg.system_status == CRITICAL


@pytest.mark.parametrize(("dialect", "version", "expect"), [
    ("px4", "1.13.3", {"COM_OF_LOSS_T": 1.0, "COM_OBL_ACT": 0, "COM_OBL_RC_ACT": 0,
                       "NAV_RCL_ACT": 2, "COM_RCL_EXCEPT": 0, "MPC_THR_HOVER": 0.5,
                       "THR_MDL_FAC": 0.0, "MIS_TAKEOFF_ALT": 2.5, "RTL_RETURN_ALT": 30.0}),
    ("px4", "1.17.0", {"COM_OBL_RC_ACT": 0, "NAV_RCL_ACT": 2, "MC_ROLLRATE_P": 0.26}),
    ("ardupilot", "4.5.0", {"GUID_TIMEOUT": 3.0, "DISARM_DELAY": 10.0, "FS_GCS_ENABLE": 0.0,
                            "ATC_ACC_R_MAX": 110000.0, "ATC_ACC_Y_MAX": 27000.0,
                            "ATC_INPUT_TC": 0.15, "ATC_ANGLE_BOOST": 1.0,
                            "MOT_THST_HOVER": 0.35, "MOT_SPOOL_TIME": 0.5,
                            "ATC_ANG_RLL_P": 4.5, "LAND_SPEED": 50.0, "WPNAV_SPEED_UP": 250.0,
                            "SYSID_MYGCS": 255.0}),
    ("ardupilot", "4.8.0", {"ATC_ACC_R_MAX": 1100.0, "LAND_SPD_MS": 0.5, "WP_SPD_UP": 2.5,
                            "MAV_GCS_SYSID": 255.0, "MOT_THST_EXPO": 0.0}),
])
def test_parameter_names_and_defaults(sitl: Any, tmp_path: Path, dialect: str, version: str,
                                      expect: dict) -> None:
    """Real names and defaults (AC 4.8 read back from the real SITL: MOT_SPOOL_TIME 0.5,
    ATC_ACC_R_MAX 1100, ATC_INPUT_TC 0.15, DISARM_DELAY 10, ATC_ANG_RLL_P 4.5, LAND_SPD_MS
    0.5, WP_SPD_UP 2.5). MOT_THST_EXPO 0 and MC_ROLLRATE_P 0.26 are the demo plant's (its
    linear motors; its rate loop in normalized torque per rad/s)."""
    plant = _plant(tmp_path, version=version)
    c = sitl(speed=5, autopilot=dialect, duration=60, plant=plant, state_hz=None).client
    for name, value in expect.items():
        mark = c.mark
        c.send(c.mav.param_request_read_encode(1, 1, name.encode(), -1))
        got = c.wait("PARAM_VALUE", lambda m, n=name: m.param_id == n, since=mark, timeout=5)
        v = got.msg.param_value
        if dialect == "px4" and got.msg.param_type == mavlink.MAV_PARAM_TYPE_INT32:
            v = struct.unpack("<i", struct.pack("<f", v))[0]  # PX4: INT32 bytewise
        assert v == pytest.approx(value, rel=1e-6), name
    if dialect == "px4":  # an INT32 set bytewise, as PX4 takes it (verified on main)
        raw = struct.unpack("<f", struct.pack("<i", 5))[0]
        mark = c.mark
        c.send(c.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", raw,
                                      mavlink.MAV_PARAM_TYPE_INT32))
        echo = c.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT", since=mark)
        assert struct.unpack("<i", struct.pack("<f", echo.msg.param_value))[0] == 5


# ============================================================ plant events (item 7)
def test_events_timed_from_lift_off(sitl: Any, tmp_path: Path) -> None:
    """``after_takeoff_s``: a plant event timed from the first lift-off."""
    plant = _plant(tmp_path, events=[{"after_takeoff_s": 0.3, "mass_kg": 0.3},
                                     {"t_s": 0.5, "mass_kg": 0.21}])
    log = tmp_path / "truth.csv"
    p = sitl(lockstep=True, duration=60, plant=plant, log=log)
    c = p.client
    c.prime(rate_sp(0.0, 0.0, 0.0, 0.2, ATT_IGN | YAW_RATE_IGN), sim_s=1.0)
    assert c.set_mode(*OFFBOARD) == ACCEPTED and c.arm() == ACCEPTED
    c.setpoint = hover_sp(-1.0)
    c.run_sim(1.5)
    p.stop()
    rows = log.read_text().splitlines()
    head = rows[0].split(",")
    cols = [dict(zip(head, r.split(","))) for r in rows[1:]]
    t_lift = next(float(r["t_s"]) for r in cols if r["on_ground"] == "0")
    t_mass = next(float(r["t_s"]) for r in cols if float(r["mass_kg"]) == 0.3)
    assert t_mass - t_lift == pytest.approx(0.3, abs=0.011)
    assert next(float(r["t_s"]) for r in cols if float(r["mass_kg"]) == 0.21) \
        == pytest.approx(0.51, abs=0.011)


def test_event_needs_one_time(tmp_path: Path) -> None:
    from offboard.config import ConfigError
    from sitl.plantconfig import load_plant

    for ev in ({"t_s": 1.0, "after_takeoff_s": 1.0, "mass_kg": 0.3}, {"mass_kg": 0.3}):
        with pytest.raises(ConfigError, match="t_s, after_takeoff_s"):
            load_plant(_plant(tmp_path, events=[ev]))
