"""The SITL over MAVLink, as a separate process: identity, commands, offboard semantics,
setpoint paths of both dialects, parameters, message intervals, lockstep determinism,
the ground, and bad input.

Each test starts its own ``offboard sitl`` on free loopback ports (see
:mod:`sitl_helpers`). Flight tests run in lockstep (fast, and every sim-time
measurement exact to the state period); the link-level tests run in real time at
``--speed``. Times asserted are sim times, taken from the messages' timestamps.
"""

from __future__ import annotations

import math
import random
import struct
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
    POSCTL,
    RATES_IGN,
    ROLL_RATE_IGN,
    SITL_COMP,
    SITL_SYS,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    YAW_RATE_IGN,
    MavClient,
    att_sp,
    euler_from_q,
    hover_sp,
    mavlink,
    px4_custom_mode,
    px4_mode,
    q_from_euler,
    rate_sp,
    sitl_pool,
)

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA = 12, 3
CUSTOM_MODE_ENABLED, GUIDED_ENABLED, SAFETY_ARMED = 1, 8, 128
STANDBY, ACTIVE, CRITICAL = 3, 4, 5
ON_GROUND, IN_AIR = 1, 2
AC_STABILIZE, AC_ALT_HOLD, AC_GUIDED, AC_LOITER, AC_LAND, AC_GUIDED_NOGPS = 0, 2, 4, 5, 9, 20
ODOMETRY_ID = mavlink.MAVLINK_MSG_ID_ODOMETRY
HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT


@pytest.fixture
def sitl(tmp_path: Path) -> Any:
    with sitl_pool(tmp_path) as start:
        yield start


def _armed(m: Any) -> bool:
    return bool(m.base_mode & SAFETY_ARMED)


def _attitude(c: MavClient) -> tuple[float, float, float]:
    return euler_from_q(c.odometry().q)


# ---------------------------------------------------------------------------- identity
def test_px4_identity(sitl: Any) -> None:
    c = sitl(speed=5, duration=60).client
    c.run_sim(4.2)
    hbs = c.collect("HEARTBEAT")
    assert len(hbs) >= 4
    steps = [(b.sim_us - a.sim_us) / 1e6 for a, b in zip(hbs[1:], hbs[2:])]
    assert all(abs(s - 1.0) < 0.021 for s in steps), steps  # 1 Hz in sim time
    walls = [b.wall - a.wall for a, b in zip(hbs[1:], hbs[2:])]
    assert 0.1 < sum(walls) / len(walls) < 0.4, walls  # --speed 5: 5 per wall second
    for r in hbs:
        m = r.msg
        assert (m.type, m.autopilot) == (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4)
        assert m.get_srcSystem() == SITL_SYS and m.get_srcComponent() == SITL_COMP
        assert m.base_mode & CUSTOM_MODE_ENABLED and not _armed(m)
        assert m.custom_mode == px4_custom_mode(*POSCTL) == 3 << 16
        assert m.system_status == STANDBY
    assert c.arm() == ACCEPTED
    m = c.heartbeat_now()
    assert _armed(m) and m.base_mode & CUSTOM_MODE_ENABLED and m.system_status == ACTIVE
    assert c.set_mode(*LOITER) == ACCEPTED
    assert c.heartbeat_now().custom_mode == (4 << 16) | (3 << 24)
    assert c.set_mode(*LAND) == ACCEPTED
    assert c.heartbeat_now().custom_mode == (4 << 16) | (6 << 24)
    # AUTOPILOT_VERSION, by REQUEST_MESSAGE(148) and by REQUEST_AUTOPILOT_CAPABILITIES
    for cmd, params in ((mavlink.MAV_CMD_REQUEST_MESSAGE, (148,)),
                        (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,))):
        mark = c.mark
        assert c.command(cmd, *params) == ACCEPTED
        v = c.wait("AUTOPILOT_VERSION", since=mark, timeout=5).msg
        assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        assert v.flight_sw_version >> 8 == (1 << 16) | (13 << 8) | 3  # 1.13.3
        assert v.flight_sw_version & 0xFF == 255  # FIRMWARE_VERSION_TYPE_OFFICIAL


def test_ardupilot_identity(sitl: Any) -> None:
    c = sitl(speed=5, autopilot="ardupilot", duration=60).client
    c.run_sim(2.1)
    for r in c.collect("HEARTBEAT"):
        m = r.msg
        assert (m.type, m.autopilot) == (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert m.base_mode & CUSTOM_MODE_ENABLED and not _armed(m)
        assert m.custom_mode == AC_STABILIZE and m.system_status == STANDBY
    assert c.set_interval(HEARTBEAT_ID, 100000) == ACCEPTED
    for mode in (AC_GUIDED, AC_GUIDED_NOGPS, AC_LAND, AC_LOITER, AC_ALT_HOLD, 16, 17,
                 AC_STABILIZE):
        assert c.set_mode(mode) == ACCEPTED, mode
        m = c.heartbeat_now()
        assert m.custom_mode == mode
        guided = mode in (AC_GUIDED, AC_GUIDED_NOGPS)
        assert bool(m.base_mode & GUIDED_ENABLED) == guided
    assert c.set_mode(AC_GUIDED_NOGPS) == ACCEPTED
    assert c.arm() == ACCEPTED
    m = c.heartbeat_now()
    # armed on the ground: STANDBY while landed (GCS_MAVLINK_Copter::vehicle_system_status)
    assert _armed(m) and m.custom_mode == AC_GUIDED_NOGPS and m.system_status == STANDBY
    mark = c.mark
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED
    v = c.wait("AUTOPILOT_VERSION", since=mark, timeout=5).msg
    assert v.flight_sw_version >> 8 == (4 << 16) | (5 << 8) | 0  # 4.5.0


# ---------------------------------------------------------------------------- commands
@pytest.mark.parametrize("use_int", [False, True], ids=["COMMAND_LONG", "COMMAND_INT"])
def test_px4_commands_and_acks(sitl: Any, use_int: bool) -> None:
    c = sitl(speed=5, duration=60).client
    kw = {"use_int": use_int}
    assert c.set_interval(HEARTBEAT_ID, 100000, **kw) == ACCEPTED  # 10 Hz: quicker checks
    # modes
    assert c.set_mode(*OFFBOARD, **kw) == TEMPORARILY_REJECTED  # no setpoints yet
    for mode in (LOITER, LAND, POSCTL, (4, 5), (7, 0), (1, 0), (2, 0), POSCTL):
        assert c.set_mode(*mode, **kw) == ACCEPTED, mode
        assert px4_mode(c.heartbeat_now().custom_mode) == mode
    assert c.set_mode(9, 0, **kw) == DENIED  # no such main mode
    assert c.set_mode(4, 9, **kw) == DENIED  # no such AUTO sub mode
    assert c.set_mode(*LOITER, base_mode=0, **kw) == DENIED  # custom mode flag missing
    assert px4_mode(c.heartbeat_now().custom_mode) == POSCTL
    # arm / disarm on the ground, plain and forced
    assert c.arm(**kw) == ACCEPTED
    assert _armed(c.heartbeat_now())
    assert c.arm(**kw) == ACCEPTED  # already armed
    assert c.arm(False, **kw) == ACCEPTED
    assert not _armed(c.heartbeat_now())
    assert c.arm(False, **kw) == ACCEPTED  # already disarmed
    assert c.arm(force=True, **kw) == ACCEPTED
    assert c.arm(False, force=True, **kw) == ACCEPTED
    assert not _armed(c.heartbeat_now())
    if not use_int:  # unused parameters may be NaN (MAVSDK sends them so)
        nan6 = (math.nan,) * 6
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, *nan6) == ACCEPTED
        assert _armed(c.heartbeat_now())
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, *nan6) == ACCEPTED
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3, *nan6[:4]) == ACCEPTED
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, *nan6[:5]) == ACCEPTED
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ODOMETRY_ID, 20000,
                         *nan6[:5]) == ACCEPTED
        assert px4_mode(c.heartbeat_now().custom_mode) == POSCTL
    # NAV_LAND, NAV_LOITER_UNLIM
    assert c.command(mavlink.MAV_CMD_NAV_LAND, **kw) == ACCEPTED
    assert px4_mode(c.heartbeat_now().custom_mode) == LAND
    assert c.command(mavlink.MAV_CMD_NAV_LOITER_UNLIM, **kw) == ACCEPTED
    assert px4_mode(c.heartbeat_now().custom_mode) == LOITER
    # message intervals: set, get, too fast for the physics, disable, default, unknown
    get = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL

    def interval(msg_id: int) -> int:
        mark = c.mark
        assert c.command(get, msg_id, **kw) == ACCEPTED
        return int(c.wait("MESSAGE_INTERVAL", lambda m: m.message_id == msg_id,
                          since=mark).msg.interval_us)

    assert interval(ODOMETRY_ID) == 20000
    assert c.set_interval(ODOMETRY_ID, 10000, **kw) == ACCEPTED
    assert interval(ODOMETRY_ID) == 10000
    assert c.set_interval(ODOMETRY_ID, 500, **kw) == DENIED  # 2 kHz > 1 kHz physics
    assert interval(ODOMETRY_ID) == 10000
    assert c.set_interval(ODOMETRY_ID, -1, **kw) == ACCEPTED
    assert interval(ODOMETRY_ID) == -1
    mark = c.mark
    c.wait("ATTITUDE", since=mark)
    c.run_sim(0.5)
    assert c.collect("ODOMETRY", since=mark) == []
    assert c.set_interval(ODOMETRY_ID, 0, **kw) == ACCEPTED  # back to the default
    assert interval(ODOMETRY_ID) == 20000
    assert c.set_interval(mavlink.MAVLINK_MSG_ID_VFR_HUD, 100000, **kw) == DENIED
    assert c.command(get, mavlink.MAVLINK_MSG_ID_VFR_HUD, **kw) == DENIED
    # REQUEST_MESSAGE
    for name in ("EXTENDED_SYS_STATE", "SYSTEM_TIME", "SYS_STATUS", "HEARTBEAT",
                 "HOME_POSITION", "GPS_RAW_INT", "GLOBAL_POSITION_INT"):
        mark = c.mark
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                         getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), **kw) == ACCEPTED
        c.wait(name, since=mark, timeout=5)
    mark = c.mark
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148, **kw) == ACCEPTED
    c.wait("AUTOPILOT_VERSION", since=mark, timeout=5)
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_VFR_HUD,
                     **kw) == DENIED
    # commands this SITL does not know
    for cmd in (mavlink.MAV_CMD_PREFLIGHT_CALIBRATION,
                mavlink.MAV_CMD_DO_REPOSITION, 31010, 65000):
        assert c.command(cmd, **kw) == UNSUPPORTED, cmd
    # a command for another system gets no answer; ours still do
    mark = c.mark
    c.send(c.mav.command_long_encode(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0,
                                     0, 0, 0))
    assert c.command(31010, **kw) == UNSUPPORTED
    assert len(c.collect("COMMAND_ACK", since=mark)) == 1
    assert not _armed(c.heartbeat_now())


@pytest.mark.parametrize("use_int", [False, True], ids=["COMMAND_LONG", "COMMAND_INT"])
def test_ardupilot_commands_and_acks(sitl: Any, use_int: bool) -> None:
    c = sitl(speed=5, autopilot="ardupilot", duration=60).client
    kw = {"use_int": use_int}
    assert c.set_interval(HEARTBEAT_ID, 100000, **kw) == ACCEPTED
    for mode in (AC_GUIDED, AC_GUIDED_NOGPS, AC_LAND, AC_LOITER, 3, 6, 21, AC_STABILIZE):
        assert c.set_mode(mode, **kw) == ACCEPTED, mode
        assert c.heartbeat_now().custom_mode == mode
    for bad in (8, 10, 12, 99):
        assert c.set_mode(bad, **kw) == FAILED, bad  # not an ArduCopter mode
    assert c.heartbeat_now().custom_mode == AC_STABILIZE
    assert c.set_mode(AC_GUIDED, base_mode=0, **kw) == DENIED
    assert c.arm(**kw) == ACCEPTED
    assert c.arm(False, **kw) == ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_LAND, **kw) == ACCEPTED
    assert c.heartbeat_now().custom_mode == AC_LAND
    assert c.command(mavlink.MAV_CMD_NAV_LOITER_UNLIM, **kw) == ACCEPTED
    assert c.heartbeat_now().custom_mode == AC_LOITER
    # no ODOMETRY on ArduCopter (tests/test_sitl_conformance.py has the details)
    assert c.set_interval(ODOMETRY_ID, 4000, **kw) == DENIED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2, **kw) == UNSUPPORTED


def test_disarm_refused_in_the_air(sitl: Any) -> None:
    c = sitl(lockstep=True, duration=60).client
    assert c.set_interval(HEARTBEAT_ID, 20000) == ACCEPTED
    c.takeoff_offboard(thrust=0.3, climb_s=0.1)
    c.setpoint = hover_sp(-1.0)
    c.run_sim(2.0)
    assert c.odometry().z < -0.7
    assert c.arm(False) == DENIED
    assert _armed(c.heartbeat_now())
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, use_int=True) == DENIED
    assert c.arm(False, force=True) == ACCEPTED  # the kill switch
    assert not _armed(c.heartbeat_now())
    c.run_sim(0.2)
    o = c.odometry()
    assert o.vz > 1.0 and o.z < -0.5  # falling
    assert c.arm() == DENIED  # not on the ground
    assert c.arm(force=True) == ACCEPTED


# ---------------------------------------------------------------------------- offboard
def test_offboard_needs_a_setpoint_stream(sitl: Any) -> None:
    """PX4 1.13 (the default version): OFFBOARD needs a setpoint younger than
    COM_OF_LOSS_T, armed or not; one is enough (no rate rule). The 1.14+ rules are in
    test_sitl_conformance.py."""
    c = sitl(lockstep=True, duration=60).client
    sp = rate_sp(0.0, 0.0, 0.0, 0.2, ATT_IGN | YAW_RATE_IGN)
    assert c.set_mode(*OFFBOARD) == TEMPORARILY_REJECTED  # no setpoint yet
    once = max(c.answered_us, 0) + 20_000
    c.setpoint = lambda odo: sp if odo.time_usec == once else None
    c.run_sim(1.2)  # the one setpoint is 1.18 s old now: > COM_OF_LOSS_T
    assert c.set_mode(*OFFBOARD) == TEMPORARILY_REJECTED
    once = max(c.answered_us, 0) + 20_000
    c.run_sim(0.3)  # one setpoint, 0.28 s old: enough
    assert c.set_mode(*OFFBOARD) == ACCEPTED
    m = c.heartbeat_now()
    assert px4_mode(m.custom_mode) == OFFBOARD and m.base_mode & GUIDED_ENABLED
    assert not _armed(m)
    assert c.arm() == ACCEPTED


def test_offboard_loss_failsafe_hold_then_land(sitl: Any) -> None:
    c = sitl(lockstep=True, duration=120).client
    hold_t = 2.0
    assert c.param_set("SIM_FS_HOLD_T", hold_t).param_value == hold_t
    loss_t = c.param_set("COM_OF_LOSS_T", 0.8).param_value
    assert loss_t == pytest.approx(0.8)
    assert c.set_interval(HEARTBEAT_ID, 20000) == ACCEPTED  # 50 Hz, to time the switch
    c.takeoff_offboard(thrust=0.3, climb_s=0.1)
    c.setpoint = hover_sp(-1.5)
    c.run_sim(3.0)
    assert c.odometry().z == pytest.approx(-1.5, abs=0.1)
    assert c.heartbeat_now().system_status == ACTIVE
    c.setpoint = None  # the stream stops; lockstep goes on with TIMESYNC tokens
    t_last = c.answered_us
    mark = c.mark
    fs = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) != OFFBOARD, timeout=20)
    dt = (fs.sim_us - t_last) / 1e6
    assert loss_t < dt <= loss_t + 0.05, dt
    assert px4_mode(fs.msg.custom_mode) == LOITER
    assert fs.msg.system_status == CRITICAL and _armed(fs.msg)
    assert all(px4_mode(r.msg.custom_mode) == OFFBOARD
               for r in c.collect("HEARTBEAT", since=mark, until=fs.seq))
    texts = [r.msg.text for r in c.collect("STATUSTEXT", since=mark)]
    assert any("no offboard" in t for t in texts), texts  # 1.13's "Failsafe enabled: ..."
    land = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) == LAND, timeout=20,
                  since=fs.seq)
    assert (land.sim_us - fs.sim_us) / 1e6 == pytest.approx(hold_t, abs=0.03)
    assert land.msg.system_status == CRITICAL
    # it held its altitude while in AUTO.LOITER
    zs = [r.msg.z for r in c.collect("ODOMETRY", since=fs.seq, until=land.seq)]
    assert max(abs(z + 1.5) for z in zs) < 0.3
    disarmed = c.wait("HEARTBEAT", lambda m: not _armed(m), timeout=30, since=land.seq)
    assert disarmed.msg.system_status == STANDBY
    assert disarmed.sim_us - land.sim_us < 8e6  # 1.5 m at 0.7 m/s, then 2 s on the ground
    states = [r.msg.landed_state for r in c.collect("EXTENDED_SYS_STATE", since=land.seq)]
    assert states[0] == 4 and states[-1] == ON_GROUND  # LANDING, then ON_GROUND
    c.run_sim(0.5)
    o = c.odometry()
    assert (o.z, o.vz) == (0.0, 0.0)


def test_lockstep_silence_counts_as_setpoint_loss(sitl: Any) -> None:
    """A lockstep companion that stops answering: real-time pacing, then the failsafe."""
    c = sitl(lockstep=True, lockstep_timeout=0.3, duration=60).client
    c.takeoff_offboard(thrust=0.3, climb_s=0.1)
    c.setpoint = hover_sp(-1.0)
    c.run_sim(1.5)
    stopped = c.answered_us
    c.lockstep, c.setpoint = False, None  # no answers at all now
    fs = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) == LOITER, timeout=10)
    assert fs.sim_us - stopped > 1.0e6
    c.wait("ODOMETRY", since=fs.seq, timeout=2)  # the SITL runs on without answers
    c.lockstep = True  # answers resume: lockstep again
    c.run_sim(0.5, timeout=10)
    assert px4_mode(c.heartbeat_now().custom_mode) == LOITER


# ---------------------------------------------------------------------------- PX4 paths
def test_px4_rate_path(sitl: Any) -> None:
    c = sitl(lockstep=True, duration=60).client
    c.takeoff_offboard(thrust=0.35, climb_s=1.0)  # rate path: attitude ignored
    o = c.odometry()
    assert o.z < -0.5 and o.vz < -1.0  # climbs with thrust above hover (~0.25)
    roll, pitch, _ = euler_from_q(o.q)
    assert abs(roll) < 0.02 and abs(pitch) < 0.02
    # the rates are tracked; the quaternion is ignored
    c.setpoint = lambda odo: (ATT_IGN, q_from_euler(0.5, 0.0, 0.0), (0.0, 0.4, 0.0), 0.3)
    c.run_sim(0.3)
    o = c.odometry()
    assert o.pitchspeed == pytest.approx(0.4, abs=0.05)
    assert abs(o.rollspeed) < 0.05
    assert c.latest("ATTITUDE_TARGET").body_pitch_rate == pytest.approx(0.4)
    # yaw rate ignored by the mask -> 0
    c.setpoint = lambda odo: (ATT_IGN | YAW_RATE_IGN, LEVEL_Q, (0.0, 0.0, 1.0), 0.3)
    c.run_sim(0.3)
    assert abs(c.odometry().yawspeed) < 0.05


def test_px4_attitude_path(sitl: Any) -> None:
    c = sitl(lockstep=True, duration=60).client
    c.prime(att_sp(LEVEL_Q, 0.2))
    assert c.set_mode(*OFFBOARD) == ACCEPTED and c.arm() == ACCEPTED
    # quaternion + thrust, rates ignored: climbs level
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.35)
    mark = c.mark
    c.run_sim(1.5)
    for r in c.collect("ODOMETRY", since=mark):
        roll, pitch, yaw = euler_from_q(r.msg.q)
        assert max(abs(roll), abs(pitch), abs(yaw)) < 0.01
    assert c.odometry().z < -1.0
    # a tilted quaternion is tracked (rates in the message ignored)
    q = q_from_euler(0.2, -0.1, 0.3)
    c.setpoint = lambda odo: (RATES_IGN, q, (3.0, 3.0, 3.0), 0.3)
    c.run_sim(1.5)
    roll, pitch, yaw = _attitude(c)
    assert (roll, pitch, yaw) == pytest.approx((0.2, -0.1, 0.3), abs=0.01)
    # both present (mask 0): still the attitude path, yaw rate as feed-forward
    c.setpoint = lambda odo: (0, LEVEL_Q, (0.0, 0.0, 0.0), 0.3)
    c.run_sim(1.5)
    assert max(abs(a) for a in _attitude(c)) < 0.01


def test_px4_rejected_type_masks_have_no_effect(sitl: Any) -> None:
    c = sitl(lockstep=True, duration=60).client
    assert c.param_set("COM_OF_LOSS_T", 1.0).param_value == 1.0
    assert c.set_interval(HEARTBEAT_ID, 20000) == ACCEPTED
    c.takeoff_offboard(thrust=0.35, climb_s=1.0)
    c.run_sim(0.2)
    last = c.answered_us
    # attitude ignored and the roll rate ignored: no rate setpoint, no attitude -> rejected
    # (THROTTLE_IGNORE counts on PX4: test_sitl_conformance.py)
    bad = (ATT_IGN | ROLL_RATE_IGN, LEVEL_Q, (0.0, 1.0, 1.0), 0.0)
    c.setpoint = lambda odo: bad
    mark = c.mark
    c.run_sim(0.8)
    for r in c.collect("ODOMETRY", since=mark):
        m = r.msg
        assert max(abs(m.rollspeed), abs(m.pitchspeed), abs(m.yawspeed)) < 0.01
        assert m.vz < -1.0  # still climbing on the last valid setpoint (0.35)
    assert px4_mode(c.heartbeat_now().custom_mode) == OFFBOARD
    # ... and they do not keep offboard alive: the loss failsafe fires 1 s after the last good
    fs = c.wait("HEARTBEAT", lambda m: px4_mode(m.custom_mode) == LOITER, timeout=10)
    assert 1.0 < (fs.sim_us - last) / 1e6 < 1.1


# ---------------------------------------------------------------------------- ArduPilot
def _ap_guided_nogps(sitl: Any, **params: float) -> MavClient:
    c = sitl(lockstep=True, autopilot="ardupilot", duration=60).client
    for name, value in params.items():
        assert c.param_set(name, value).param_value == value
    assert c.set_mode(AC_GUIDED_NOGPS) == ACCEPTED
    assert c.arm() == ACCEPTED
    c.run_sim(2.1)  # ArduCopter's arming delay (2 s): the motors wait before spooling
    return c


def _mean_vz(c: MavClient, since: int) -> float:
    vz = [r.msg.vz for r in c.collect(c.state_type, since=since)]
    return sum(vz) / len(vz)


def test_ardupilot_thrust_is_climb_rate(sitl: Any) -> None:
    c = _ap_guided_nogps(sitl)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.5)  # 0.5: hold (on the ground: stay)
    c.run_sim(1.0)
    assert c.odometry().z == 0.0
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.7)  # (0.7 - 0.5) * 2 * 2.5 m/s = 1 m/s up
    c.run_sim(1.5)
    mark = c.mark
    c.run_sim(1.0)
    assert _mean_vz(c, mark) == pytest.approx(-1.0, abs=0.05)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.5)  # hold: zero climb rate
    c.run_sim(2.0)
    z0, mark = c.odometry().z, c.mark
    c.run_sim(1.0)
    assert abs(_mean_vz(c, mark)) < 0.1 and abs(c.odometry().z - z0) < 0.1
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.3)  # (0.3 - 0.5) * 2 * 1.5 = 0.6 m/s down
    c.run_sim(1.5)
    mark = c.mark
    c.run_sim(0.5)
    assert _mean_vz(c, mark) == pytest.approx(0.6, abs=0.1)
    # the rate form is a climb rate too
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.0, 0.6)
    c.run_sim(1.5)
    mark = c.mark
    c.run_sim(0.5)
    assert _mean_vz(c, mark) == pytest.approx(-0.5, abs=0.1)


def test_ardupilot_guid_options_thrust_as_thrust(sitl: Any) -> None:
    c = _ap_guided_nogps(sitl, GUID_OPTIONS=8)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.24)  # 1.9 N < weight: stays down
    c.run_sim(1.0)
    assert c.odometry().z == 0.0
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.5)  # 4 N: accelerates up at ~10 m/s^2
    c.run_sim(0.5)
    o = c.odometry()
    assert o.vz < -3.0 and o.z < -0.5
    assert c.param_set("GUID_OPTIONS", 0).param_value == 0.0
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.5)  # a climb rate again: brakes to zero
    c.run_sim(0.5)
    mark = c.mark
    c.run_sim(0.5)
    assert abs(_mean_vz(c, mark)) < 0.5


def test_ardupilot_partial_rates_4_5(sitl: Any) -> None:
    """AC 4.5 (the default version): each ignored rate is 0, the others are flown (4.6+
    holds position instead: test_sitl_conformance.py)."""
    c = _ap_guided_nogps(sitl)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.7)
    c.run_sim(1.0)
    # roll+pitch present, yaw ignored: roll and pitch flown, yaw rate 0
    c.setpoint = lambda odo: rate_sp(0.3, -0.2, 0.5, 0.5, ATT_IGN | YAW_RATE_IGN)
    c.run_sim(0.3)
    o = c.odometry()
    assert o.rollspeed == pytest.approx(0.3, abs=0.03)
    assert o.pitchspeed == pytest.approx(-0.2, abs=0.03) and abs(o.yawspeed) < 0.01
    # all three present: the yaw rate is flown
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.8, 0.5, ATT_IGN)
    c.run_sim(0.5)
    assert c.odometry().yawspeed == pytest.approx(0.8, abs=0.05)


def test_ardupilot_guid_timeout(sitl: Any) -> None:
    c = _ap_guided_nogps(sitl, GUID_TIMEOUT=1.0)
    c.setpoint = lambda odo: att_sp(LEVEL_Q, 0.7)
    c.run_sim(1.5)
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.8, 0.7)  # yaw at 0.8 rad/s, climb 1 m/s
    c.run_sim(1.0)
    c.setpoint = None  # targets stop (lockstep goes on with TIMESYNC)
    last = c.answered_us
    c.run_sim(0.8)  # within GUID_TIMEOUT the last target stays in force
    o = c.odometry()
    assert o.yawspeed == pytest.approx(0.8, abs=0.05) and o.vz < -0.8
    c.wait_until(lambda: c.answered_us >= last + 1_500_000, timeout=10, what="timeout")
    yaw_then = _attitude(c)[2]
    mark = c.mark
    c.run_sim(1.5)
    # after it: level, zero yaw rate (heading held where it was), zero climb rate
    roll, pitch, yaw = _attitude(c)
    o = c.odometry()
    assert abs(roll) < 0.01 and abs(pitch) < 0.01
    assert abs(o.yawspeed) < 0.02 and abs(yaw - yaw_then) < 0.1
    assert abs(o.vz) < 0.1
    assert abs(c.collect(c.state_type, since=mark)[-1].msg.z
               - c.collect(c.state_type, since=mark)[10].msg.z) < 0.1
    assert c.heartbeat_now().custom_mode == AC_GUIDED_NOGPS


# ---------------------------------------------------------------------------- params
def _param_list(c: MavClient) -> list[Any]:
    mark = c.mark
    c.send(c.mav.param_request_list_encode(SITL_SYS, SITL_COMP))
    first = c.wait("PARAM_VALUE", since=mark, timeout=5).msg
    n = first.param_count
    c.wait_until(lambda: len(c.collect("PARAM_VALUE", since=mark)) >= n, timeout=5,
                 what=f"{n} PARAM_VALUE")
    c.run_sim(0.2)
    return [r.msg for r in c.collect("PARAM_VALUE", since=mark)]


def _read(c: MavClient, name: str = "", index: int = -1) -> Any:
    mark = c.mark
    c.send(c.mav.param_request_read_encode(SITL_SYS, SITL_COMP, name.encode(), index))
    return c.wait("PARAM_VALUE", since=mark, timeout=3).msg


@pytest.mark.parametrize(("dialect", "name", "good", "bad"), [
    ("px4", "COM_OF_LOSS_T", 2.5, 100.0),
    ("ardupilot", "GUID_TIMEOUT", 1.5, 10.0),
])
def test_parameter_protocol(sitl: Any, dialect: str, name: str, good: float,
                            bad: float) -> None:
    c = sitl(speed=5, autopilot=dialect, duration=60).client
    plist = _param_list(c)
    n = plist[0].param_count
    assert n >= 20 and len(plist) == n
    assert all(p.param_count == n for p in plist)
    assert sorted(p.param_index for p in plist) == list(range(n))
    names = [p.param_id for p in plist]
    assert len(set(names)) == n
    assert all(0 < len(x) <= 16 for x in names)
    by_name = {p.param_id: p for p in plist}
    for p in plist:
        assert p.param_type in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32)
        assert math.isfinite(p.param_value)
    # every name reads back by name (so none was cut to 16 chars), and by index
    for p in plist:
        r = _read(c, p.param_id)
        assert (r.param_id, r.param_index, r.param_value) == (p.param_id, p.param_index,
                                                             p.param_value)
    for i in (0, n // 2, n - 1):
        assert _read(c, index=i).param_index == i
    old = by_name[name].param_value
    echo = c.param_set(name, good)
    assert (echo.param_value, echo.param_index, echo.param_count) == (
        pytest.approx(good), by_name[name].param_index, n)
    for refused in (bad, -bad, math.nan, math.inf):
        assert c.param_set(name, refused).param_value == pytest.approx(good)  # echo: old
    assert _read(c, name).param_value == pytest.approx(good)
    assert old != good
    # an unknown name: no echo, nothing changes
    mark = c.mark
    c.send(c.mav.param_set_encode(SITL_SYS, SITL_COMP, b"NO_SUCH_PARAM", 1.0,
                                  mavlink.MAV_PARAM_TYPE_REAL32))
    c.send(c.mav.param_request_read_encode(SITL_SYS, SITL_COMP, b"NO_SUCH_PARAM", -1))
    c.run_sim(1.0)
    assert c.collect("PARAM_VALUE", since=mark) == []
    assert [p.param_value for p in _param_list(c)] == [
        good if p.param_id == name else p.param_value for p in plist]


def test_ardupilot_int_params(sitl: Any) -> None:
    c = sitl(speed=5, autopilot="ardupilot", duration=60).client
    p = _read(c, "GUID_OPTIONS")
    assert p.param_type == mavlink.MAV_PARAM_TYPE_INT32 and p.param_value == 0.0
    echo = c.param_set("GUID_OPTIONS", 8)
    assert echo.param_value == 8.0 and echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert c.param_set("DISARM_DELAY", 3.7).param_value == 3.0  # an integer parameter


def test_message_intervals_measured(sitl: Any) -> None:
    c = sitl(speed=4, duration=60).client
    assert c.set_interval(ODOMETRY_ID, 10000) == ACCEPTED  # 100 Hz
    assert c.set_interval(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 4000) == ACCEPTED  # 250 Hz
    assert c.set_interval(HEARTBEAT_ID, 200000) == ACCEPTED  # 5 Hz
    c.run_sim(0.1)
    mark = c.mark
    c.run_sim(2.05)
    odo = [r.msg.time_usec for r in c.collect("ODOMETRY", since=mark)]
    t0 = odo[0]
    assert len([t for t in odo if t < t0 + 2_000_000]) == 200
    assert {b - a for a, b in zip(odo, odo[1:])} == {10000}
    imu = [r.msg.time_usec for r in c.collect("HIGHRES_IMU", since=mark)]
    assert {b - a for a, b in zip(imu, imu[1:])} == {4000}
    hb = [r.sim_us for r in c.collect("HEARTBEAT", since=mark)]
    assert len(hb) in (10, 11)
    assert all(abs(b - a - 200000) <= 4000 for a, b in zip(hb, hb[1:]))  # 4 ms: IMU stamps
    # a rate above the physics rate is denied and changes nothing
    assert c.set_interval(ODOMETRY_ID, 999) == DENIED
    mark = c.mark
    c.run_sim(0.5)
    odo = [r.msg.time_usec for r in c.collect("ODOMETRY", since=mark)]
    assert {b - a for a, b in zip(odo, odo[1:])} == {10000}
    # the physics rate itself is allowed
    assert c.set_interval(ODOMETRY_ID, 1000) == ACCEPTED
    mark = c.mark
    c.run_sim(0.3)
    odo = [r.msg.time_usec for r in c.collect("ODOMETRY", since=mark)]
    assert {b - a for a, b in zip(odo, odo[1:])} == {1000}
    # -1 disables; 0 restores the default 50 Hz
    assert c.set_interval(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, -1) == ACCEPTED
    assert c.set_interval(ODOMETRY_ID, 0) == ACCEPTED
    c.run_sim(0.1)
    mark = c.mark
    c.run_sim(1.0)
    assert c.collect("HIGHRES_IMU", since=mark) == []
    odo = [r.msg.time_usec for r in c.collect("ODOMETRY", since=mark)]
    assert {b - a for a, b in zip(odo, odo[1:])} == {20000} and len(odo) >= 49


# ---------------------------------------------------------------------------- lockstep
class ScriptedCompanion:
    """A deterministic lockstep companion: everything is a function of ODOMETRY.time_usec.

    0 - 0.3 s: TIMESYNC tokens; 0.3 - 1.6 s: priming setpoints; at 1.6 s OFFBOARD + arm;
    then a closed-loop altitude hold to -1.2 m with an open-loop roll/yaw rate profile.
    """

    def __init__(self, c: MavClient) -> None:
        self.c = c
        c.on_odometry = self.on_odometry
        c.setpoint = self.setpoint

    def on_odometry(self, odo: Any) -> None:
        c, t = self.c, odo.time_usec
        if t == 0:
            c.send(c.mav.command_long_encode(SITL_SYS, SITL_COMP,
                                             mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             ODOMETRY_ID, 5000, 0, 0, 0, 0, 0))
        if t == 1_600_000:
            for cmd, p1, p2 in ((mavlink.MAV_CMD_DO_SET_MODE, 1, 6),
                                (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)):
                c.send(c.mav.command_long_encode(SITL_SYS, SITL_COMP, cmd, 0, p1, p2, 0, 0,
                                                 0, 0, 0))

    def setpoint(self, odo: Any) -> Any:
        t = odo.time_usec * 1e-6
        if t < 0.3:
            return None  # -> TIMESYNC token
        if t < 1.6:
            return rate_sp(0.0, 0.0, 0.0, 0.0)
        acc = 4.0 * (odo.z + 1.2) + 3.0 * odo.vz
        thrust = min(max(0.2 * (10.1 + acc) / 8.0, 0.0), 1.0)
        roll_rate = 0.4 * math.sin(2 * math.pi * (t - 1.6)) - 2.0 * euler_from_q(odo.q)[0]
        return rate_sp(roll_rate, -0.5 * euler_from_q(odo.q)[1], 0.3, thrust)


def _lockstep_run(sitl: Any, log: Path, duration: float) -> bytes:
    p = sitl(lockstep=True, duration=duration, log=log, wait_heartbeat=False)
    ScriptedCompanion(p.client)
    assert p.wait_exit(timeout=30) == 0
    return log.read_bytes()


def test_lockstep_truth_logs_are_identical(sitl: Any, tmp_path: Path) -> None:
    duration = 4.0
    a = _lockstep_run(sitl, tmp_path / "a" / "truth.csv", duration)
    b = _lockstep_run(sitl, tmp_path / "b" / "truth.csv", duration)
    rows = a.decode().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(",")))
    assert float(last["t_s"]) == pytest.approx(duration)
    assert len(rows) == 1 + int(duration * 100)  # 100 Hz truth
    zs = [float(r.split(",")[header.index("z_m")]) for r in rows[1:]]
    assert min(zs) < -0.8  # it flew
    assert last["armed"] == "1" and int(last["custom_mode"]) == px4_custom_mode(*OFFBOARD)
    assert a == b


# ---------------------------------------------------------------------------- ground
def test_ground_contact(sitl: Any) -> None:
    c = sitl(lockstep=True, duration=60).client
    c.run_sim(0.5)
    o = c.odometry()
    assert (o.z, o.vx, o.vy, o.vz) == (0.0, 0.0, 0.0, 0.0)
    assert c.latest("EXTENDED_SYS_STATE").landed_state == ON_GROUND
    c.prime(rate_sp(0.0, 0.0, 0.0, 0.24, ATT_IGN | YAW_RATE_IGN))  # 1.92 N < 2.02 N weight
    assert c.set_mode(*OFFBOARD) == ACCEPTED and c.arm() == ACCEPTED
    mark = c.mark
    c.run_sim(1.5)
    for r in c.collect("ODOMETRY", since=mark):
        assert (r.msg.z, r.msg.vz) == (0.0, 0.0)
    states = {r.msg.landed_state for r in c.collect("EXTENDED_SYS_STATE", since=mark)}
    assert states == {ON_GROUND}
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.0, 0.30, ATT_IGN | YAW_RATE_IGN)  # 2.4 N
    mark = c.mark
    c.run_sim(1.0)
    o = c.odometry()
    assert o.z < -0.3 and o.vz < 0.0
    assert c.latest("EXTENDED_SYS_STATE").landed_state == IN_AIR
    # back below the weight: it comes down and rests at z = 0 again
    c.setpoint = lambda odo: rate_sp(0.0, 0.0, 0.0, 0.15, ATT_IGN | YAW_RATE_IGN)
    c.run_sim(2.0)
    o = c.odometry()
    assert (o.z, o.vz) == (0.0, 0.0)
    assert c.latest("EXTENDED_SYS_STATE").landed_state == ON_GROUND


# ---------------------------------------------------------------------------- bad input
def _frame(c: MavClient, msg: Any) -> bytes:
    return bytes(msg.pack(c.mav))


def _v2_frame(msgid: int, payload: bytes, seq: int = 0) -> bytes:
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, 245, 191, msgid & 0xFFFF,
                      msgid >> 16)
    return hdr + payload + b"\x00\x00"


def test_bad_input_is_counted_and_survived(sitl: Any) -> None:
    p = sitl(speed=2, duration=60)
    c = p.client
    c.run_sim(1.1)
    base = c.latest("SYS_STATUS").errors_comm
    rng = random.Random(1234)
    hb = _frame(c, c.mav.heartbeat_encode(6, 8, 0, 0, 0))
    cmd = c.mav.command_long_encode(SITL_SYS, SITL_COMP, 31010, 0, 0, 0, 0, 0, 0, 0, 0)
    sent_errors = 0
    mark = c.mark
    for i in range(20):
        # valid frames with a bad CRC
        bad_crc = bytearray(hb)
        bad_crc[-1] ^= 0x5A
        c.send_raw(bytes(bad_crc))
        # unknown message ids (MAVLink 2, any CRC: the id is checked first)
        c.send_raw(_v2_frame(42000 + i, bytes(rng.randrange(256) for _ in range(9))))
        # NaN and inf in SET_ATTITUDE_TARGET
        c.send(c.mav.set_attitude_target_encode(0, SITL_SYS, SITL_COMP, ATT_IGN,
                                                [1, 0, 0, 0], math.nan, 0, 0, 0.5))
        c.send(c.mav.set_attitude_target_encode(0, SITL_SYS, SITL_COMP, RATES_IGN,
                                                [math.inf, 0, 0, 0], 0, 0, 0, math.nan))
        sent_errors += 4
        # random bytes, truncated frames, a lying length byte, bad incompat flags
        c.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        c.send_raw(hb[: rng.randrange(1, len(hb) - 1)])
        lying = bytearray(hb)
        lying[1] = 200
        c.send_raw(bytes(lying))
        flags = bytearray(hb)
        flags[2] = 0x80
        c.send_raw(bytes(flags))
        c.send_raw(b"\xfd")
        c.send_raw(b"")
        # ... and straight after the garbage, a command: it still gets its ACK
        assert c.command(31010) == UNSUPPORTED
        c.send(cmd)
    c.run_sim(0.3)
    assert len(c.collect("COMMAND_ACK", since=mark)) == 40
    assert p.proc.poll() is None
    # NaN in a COMMAND_LONG's parameters: a denial, not silence
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, math.nan, 1000) == DENIED
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, math.nan) == DENIED
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, math.inf) == DENIED
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, math.nan, 0) == DENIED
    # still alive: heartbeats continue in sim time, a command gets its ACK
    mark = c.mark
    c.run_sim(2.1)
    assert len(c.collect("HEARTBEAT", since=mark)) >= 2
    assert c.arm() == ACCEPTED and c.arm(False) == ACCEPTED
    c.wait("SYS_STATUS", lambda m: m.errors_comm >= base + sent_errors, timeout=5)
    errs = c.latest("SYS_STATUS").errors_comm
    assert base + sent_errors <= errs <= base + 20 * 40  # bounded: a few per garbage datagram
    assert p.proc.poll() is None
