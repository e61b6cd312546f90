"""A real MAVLink client flies the SITL: MAVSDK (the ``mavsdk`` package, 4.x).

``mavsdk`` 4.x is the native binding: it loads ``libcmavsdk.so`` in-process (there
is no ``mavsdk_server`` and no gRPC port any more), is set up with
``Mavsdk(Configuration)`` and ``add_any_connection("udpin://host:port")``, and
finds the vehicle with ``first_autopilot``. The SITL runs as a separate process
(``--connect udpout:`` to MAVSDK's port) at ``--speed 2``.

The flights: see a PX4 quadrotor, arm, set an attitude-rate setpoint and start
offboard at once (MAVSDK's canonical flow: one setpoint is enough, as PX4's
offboardCheck has it), see it climb, stop offboard (hold), land until disarmed on the
ground. Then MAVSDK's example flows (takeoff_and_land.py, offboard_attitude.py, RTL):
wait for ``health_all_ok`` and ``is_armable`` (HOME_POSITION, GPS_RAW_INT,
GLOBAL_POSITION_INT, SYS_STATUS with PREARM_CHECK), arm, take off (NAV_TAKEOFF, AUTO.TAKEOFF
to MIS_TAKEOFF_ALT, then HOLD), offboard attitude rates and attitude, hold, return to
launch (climb, return, land) and land.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from sitl_helpers import SitlProcess, free_udp_ports

SPEED = 2.0


def _load_mavsdk() -> Any:
    try:
        import mavsdk
        from mavsdk import asyncio as mavsdk_asyncio
    except ImportError as exc:  # not installed, or the gRPC-based mavsdk < 4
        pytest.skip(f"needs the native mavsdk package (>= 4): {exc}")
    except OSError as exc:  # libcmavsdk.so cannot be loaded on this machine
        pytest.skip(f"mavsdk's native library cannot run here: {exc}")
    return mavsdk, mavsdk_asyncio


@pytest.fixture
def sitl_proc(tmp_path: Path) -> Any:
    procs: list[SitlProcess] = []

    def start(port: int) -> SitlProcess:
        p = SitlProcess(tmp_path, speed=SPEED, duration=240, mavsdk_port=port)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop()


async def _until(what: str, probe: Callable[[], Awaitable[Any]],
                 ok: Callable[[Any], bool], timeout: float, log: list[str]) -> Any:
    """Poll ``probe()`` (every 50 ms wall) until ``ok(value)``; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    value = None
    while time.monotonic() < deadline:
        value = await asyncio.wait_for(probe(), timeout=5)
        if ok(value):
            return value
        await asyncio.sleep(0.05)
    tail = "\n".join(log[-25:])
    raise AssertionError(f"timed out after {timeout} s waiting for {what}; last {value!r}\n"
                         f"MAVSDK log:\n{tail}")


def test_mavsdk_flies_the_sitl(sitl_proc: Any) -> None:
    mavsdk, ma = _load_mavsdk()
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

    log: list[str] = []

    def on_log(level: Any, message: str, file: str | None, line: int) -> bool:
        log.append(f"[{level.name}] {message}")
        return True  # keep MAVSDK quiet

    mavsdk.log_subscribe(on_log)
    (port,) = free_udp_ports(1)

    async def fly() -> None:
        config = ma.Configuration.create_with_component_type(ma.ComponentType.GROUND_STATION)
        drone = ma.Mavsdk(config)
        try:
            await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
            sitl = sitl_proc(port)
            system = await asyncio.wait_for(drone.first_autopilot(timeout_s=20.0), 25)
            assert system is not None, "MAVSDK found no autopilot" + sitl.diagnostics()
            assert await system.autopilot_type() == ma.Autopilot.PX4
            assert await system.vehicle_type() == ma.Vehicle.MULTICOPTER
            assert await system.get_system_id() == 1
            tel, action, offboard = (TelemetryAsync(system), ActionAsync(system),
                                     OffboardAsync(system))

            await _until("on the ground, disarmed", tel.landed_state,
                         lambda s: s == LandedState.ON_GROUND, 10, log)
            assert not await tel.armed()
            await action.arm()
            await _until("armed", tel.armed, bool, 5, log)

            # an attitude-rate setpoint (MAVSDK streams it at 20 Hz), then offboard
            await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.32))
            await offboard.start()  # at once: one setpoint is a signal
            await _until("OFFBOARD", tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, 5,
                         log)
            assert await offboard.is_active()
            pv = await _until("a climb through 1 m", tel.position_velocity_ned,
                              lambda p: p.position.down_m < -1.0, 10, log)
            assert pv.velocity.down_m_s < -0.5  # still going up
            await _until("IN_AIR", tel.landed_state, lambda s: s == LandedState.IN_AIR, 5, log)
            odo = await tel.odometry()
            assert odo.position_body.z_m < -1.0

            # stop offboard (MAVSDK switches to hold), then land
            await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.25))
            await offboard.stop()
            await _until("HOLD", tel.flight_mode, lambda m: m == FlightMode.HOLD, 5, log)
            top = await tel.position_velocity_ned()
            assert top.position.down_m < -1.0
            await action.land()
            await _until("LAND", tel.flight_mode, lambda m: m == FlightMode.LAND, 5, log)
            await _until("disarmed after landing", tel.armed, lambda a: not a,
                         30 / SPEED + 10, log)
            await _until("ON_GROUND", tel.landed_state, lambda s: s == LandedState.ON_GROUND,
                         5, log)
            end = await tel.position_velocity_ned()
            assert math.isclose(end.position.down_m, 0.0, abs_tol=1e-6)
            assert sitl.proc.poll() is None, "the SITL died" + sitl.diagnostics()
        finally:
            drone.destroy()

    try:
        asyncio.run(asyncio.wait_for(fly(), timeout=75))
    finally:
        with contextlib.suppress(Exception):
            mavsdk.log_unsubscribe()


def test_mavsdk_example_flows(sitl_proc: Any) -> None:
    """MAVSDK's example flows, their API calls unchanged (thrusts sized for the demo plant,
    hover about 0.25)."""
    mavsdk, ma = _load_mavsdk()
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, AttitudeRate, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

    log: list[str] = []

    def on_log(level: Any, message: str, file: str | None, line: int) -> bool:
        log.append(f"[{level.name}] {message}")
        return True

    mavsdk.log_subscribe(on_log)
    (port,) = free_udp_ports(1)

    async def fly() -> None:
        config = ma.Configuration.create_with_component_type(ma.ComponentType.GROUND_STATION)
        drone = ma.Mavsdk(config)
        try:
            await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
            sitl = sitl_proc(port)
            system = await asyncio.wait_for(drone.first_autopilot(timeout_s=20.0), 25)
            assert system is not None, "MAVSDK found no autopilot" + sitl.diagnostics()
            tel, action, offboard = (TelemetryAsync(system), ActionAsync(system),
                                     OffboardAsync(system))
            # takeoff_and_land.py: wait for the health, arm, take off, hold
            await _until("health_all_ok", tel.health_all_ok, bool, 15, log)
            health = await tel.health()
            assert health.is_armable and health.is_home_position_ok
            assert health.is_global_position_ok and health.is_local_position_ok
            home = await tel.home()
            assert (home.latitude_deg, home.longitude_deg) == pytest.approx(
                (47.397742, 8.545594))
            await action.set_takeoff_altitude(3.0)
            await action.arm()
            await action.takeoff()
            await _until("HOLD after the takeoff", tel.flight_mode,
                         lambda m: m == FlightMode.HOLD, 20, log)
            pv = await tel.position_velocity_ned()
            assert pv.position.down_m == pytest.approx(-3.0, abs=0.3)
            # offboard_attitude.py / offboard_body_rate: set, then start at once
            await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.27))
            await offboard.start()
            await _until("OFFBOARD", tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, 5,
                         log)
            await asyncio.sleep(0.5 / SPEED)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.26))
            await asyncio.sleep(0.5 / SPEED)
            await offboard.set_attitude(Attitude(10.0, 0.0, 0.0, 0.26))  # roll right
            await _until("a roll of 10 deg", tel.attitude_euler,
                         lambda e: abs(e.roll_deg - 10.0) < 1.0, 5, log)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.26))
            await asyncio.sleep(0.5 / SPEED)
            await offboard.stop()
            await action.hold()
            await _until("HOLD", tel.flight_mode, lambda m: m == FlightMode.HOLD, 5, log)
            # return to launch: home (it drifted off in the roll), land, disarmed
            await action.return_to_launch()
            await _until("RETURN_TO_LAUNCH", tel.flight_mode,
                         lambda m: m == FlightMode.RETURN_TO_LAUNCH, 5, log)
            await _until("disarmed after the return", tel.armed, lambda a: not a,
                         60 / SPEED + 10, log)
            end = await tel.position_velocity_ned()
            assert math.hypot(end.position.north_m, end.position.east_m) < 1.0
            assert math.isclose(end.position.down_m, 0.0, abs_tol=1e-6)
            # land: take off again and land
            await action.arm()
            await action.takeoff()
            await _until("HOLD after the second takeoff", tel.flight_mode,
                         lambda m: m == FlightMode.HOLD, 20, log)
            await action.land()
            await _until("LAND", tel.flight_mode, lambda m: m == FlightMode.LAND, 5, log)
            await _until("disarmed after landing", tel.armed, lambda a: not a,
                         30 / SPEED + 10, log)
            await _until("ON_GROUND", tel.landed_state, lambda s: s == LandedState.ON_GROUND,
                         5, log)
            assert sitl.proc.poll() is None, "the SITL died" + sitl.diagnostics()
        finally:
            drone.destroy()

    try:
        asyncio.run(asyncio.wait_for(fly(), timeout=150))
    finally:
        with contextlib.suppress(Exception):
            mavsdk.log_unsubscribe()
