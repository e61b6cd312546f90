"""The MAVLink protocol facts both the app and the bundled SITL use: one table each.

Numbers come from pymavlink's generated ``common`` dialect and its ``mavutil`` mode maps
wherever they exist, so nothing here can drift from the protocol definition:

* MAV_* enums, command and message ids: ``pymavlink.dialects.v20.common``;
* PX4 custom modes: ``mavutil.PX4_CUSTOM_MAIN_MODE_*`` / ``PX4_CUSTOM_SUB_MODE_*`` (PX4's
  ``src/modules/commander/px4_custom_mode.h``), plus the numbers pymavlink does not
  name (main SIMPLE 9, TERMINATION 10; AUTO sub FOLLOW_TARGET 8, PRECLAND 9,
  VTOL_TAKEOFF 10: the same header);
* ArduCopter mode numbers: ``mavutil.mode_mapping_acm`` less POSITION (8) and OF_LOITER
  (10), which ArduCopter's ``ArduCopter/mode.h`` (``Mode::Number``) no longer has.

A dialect is ``"px4"`` or ``"ardupilot"``. A PX4 mode is a (main, sub) pair, packed into
HEARTBEAT.custom_mode as ``main << 16 | sub << 24``; an ArduCopter mode is its number
(sub 0 here). :func:`mode_name`, :func:`is_offboard` and friends take either the
dialect name or a MAV_AUTOPILOT number.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

Dialect = str  # "px4" | "ardupilot"
Mode = tuple[int, int]  # (main, sub) for PX4, (number, 0) for ArduCopter

# --------------------------------------------------------------------------- enums
MAV_AUTOPILOT_ARDUPILOTMEGA: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4: int = mavlink.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_INVALID: int = mavlink.MAV_AUTOPILOT_INVALID
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED: int = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

MAV_CMD_NAV_LAND: int = mavlink.MAV_CMD_NAV_LAND
MAV_CMD_NAV_LOITER_UNLIM: int = mavlink.MAV_CMD_NAV_LOITER_UNLIM
MAV_CMD_DO_SET_MODE: int = mavlink.MAV_CMD_DO_SET_MODE
MAV_CMD_COMPONENT_ARM_DISARM: int = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_SET_MESSAGE_INTERVAL: int = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_GET_MESSAGE_INTERVAL: int = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE: int = mavlink.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: int = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
ARM_FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM: force (disarm in the air)

MSG_HEARTBEAT: int = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ATTITUDE: int = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_ATTITUDE_QUATERNION: int = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_LOCAL_POSITION_NED: int = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_ATTITUDE_TARGET: int = mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET
MSG_HIGHRES_IMU: int = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
MSG_AUTOPILOT_VERSION: int = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
MSG_EXTENDED_SYS_STATE: int = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_ODOMETRY: int = mavlink.MAVLINK_MSG_ID_ODOMETRY
MSG_SET_ATTITUDE_TARGET: int = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
MSG_RADIO_STATUS: int = mavlink.MAVLINK_MSG_ID_RADIO_STATUS

MAV_TYPE_QUADROTOR: int = mavlink.MAV_TYPE_QUADROTOR
MAV_FRAME_LOCAL_NED: int = mavlink.MAV_FRAME_LOCAL_NED
MAV_FRAME_BODY_FRD: int = mavlink.MAV_FRAME_BODY_FRD
MAV_ESTIMATOR_TYPE_NAIVE: int = mavlink.MAV_ESTIMATOR_TYPE_NAIVE

MAV_SEVERITY_ERROR: int = mavlink.MAV_SEVERITY_ERROR
MAV_SEVERITY_WARNING: int = mavlink.MAV_SEVERITY_WARNING
MAV_SEVERITY_INFO: int = mavlink.MAV_SEVERITY_INFO

# AUTOPILOT_VERSION.capabilities bits
MAV_PROTOCOL_CAPABILITY_MAVLINK2: int = mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET: int = \
    mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT: int = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
MAV_PROTOCOL_CAPABILITY_COMMAND_INT: int = mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
# MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET (1024): current common.xml calls the bit
# RESERVED3 and pymavlink no longer names it, so it is spelled out here.
MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET = 1024

# SYS_STATUS sensor bits and HIGHRES_IMU.fields_updated bits
MAV_SYS_STATUS_SENSOR_3D_GYRO: int = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
MAV_SYS_STATUS_SENSOR_3D_ACCEL: int = mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
MAV_SYS_STATUS_SENSOR_3D_MAG: int = mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE: int = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
MAV_SYS_STATUS_SENSOR_GPS: int = mavlink.MAV_SYS_STATUS_SENSOR_GPS
MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL: int = \
    mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS: int = mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
HIGHRES_IMU_UPDATED_ACCEL_GYRO: int = (
    mavlink.HIGHRES_IMU_UPDATED_XACC | mavlink.HIGHRES_IMU_UPDATED_YACC
    | mavlink.HIGHRES_IMU_UPDATED_ZACC | mavlink.HIGHRES_IMU_UPDATED_XGYRO
    | mavlink.HIGHRES_IMU_UPDATED_YGYRO | mavlink.HIGHRES_IMU_UPDATED_ZGYRO)
HIGHRES_IMU_UPDATED_ABS_PRESSURE: int = mavlink.HIGHRES_IMU_UPDATED_ABS_PRESSURE

MAV_RESULT_ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: int = mavlink.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: int = mavlink.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS: int = mavlink.MAV_RESULT_IN_PROGRESS
MAV_RESULT_CANCELLED: int = getattr(mavlink, "MAV_RESULT_CANCELLED", 6)
RESULT_NAMES: dict[int, str] = {
    k: e.name.removeprefix("MAV_RESULT_")
    for k, e in mavlink.enums["MAV_RESULT"].items() if not e.name.endswith("ENUM_END")}
RESULT_NAMES.setdefault(MAV_RESULT_CANCELLED, "CANCELLED")

MAV_LANDED_STATE_UNDEFINED: int = mavlink.MAV_LANDED_STATE_UNDEFINED
MAV_LANDED_STATE_ON_GROUND: int = mavlink.MAV_LANDED_STATE_ON_GROUND
MAV_LANDED_STATE_IN_AIR: int = mavlink.MAV_LANDED_STATE_IN_AIR
MAV_LANDED_STATE_TAKEOFF: int = mavlink.MAV_LANDED_STATE_TAKEOFF
MAV_LANDED_STATE_LANDING: int = mavlink.MAV_LANDED_STATE_LANDING

MAV_STATE_STANDBY: int = mavlink.MAV_STATE_STANDBY
MAV_STATE_ACTIVE: int = mavlink.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL: int = mavlink.MAV_STATE_CRITICAL

MAV_PARAM_TYPE_INT32: int = mavlink.MAV_PARAM_TYPE_INT32
MAV_PARAM_TYPE_REAL32: int = mavlink.MAV_PARAM_TYPE_REAL32
# the integer MAV_PARAM_TYPEs (UINT8 .. INT64); REAL32 / REAL64 are the others
MAV_PARAM_INT_TYPES: frozenset[int] = frozenset(
    getattr(mavlink, f"MAV_PARAM_TYPE_{k}") for k in
    ("UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "UINT64", "INT64"))
# AUTOPILOT_VERSION.capabilities: INT parameters carried bytewise in PARAM_VALUE's float
# (PX4 sets it: 0xe8ff measured on main; ArduPilot casts and sets neither bit)
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: int = \
    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
MSG_PARAM_VALUE: int = mavlink.MAVLINK_MSG_ID_PARAM_VALUE
MSG_PARAM_ERROR: int = getattr(mavlink, "MAVLINK_MSG_ID_PARAM_ERROR", 345)

# SET_ATTITUDE_TARGET type_mask bits
TM_ROLL_RATE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
TM_PITCH_RATE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
TM_YAW_RATE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
TM_THROTTLE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
TM_ATTITUDE_IGNORE: int = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
RATES_ONLY_MASK = TM_ATTITUDE_IGNORE  # attitude ignored; body rates and thrust used

# ArduPilot GUIDED: GUID_OPTIONS bit 3 makes SET_ATTITUDE_TARGET thrust a thrust, not a
# climb rate (ArduCopter/mode_guided.cpp, ModeGuided::set_angle's use_thrust).
GUID_OPTIONS = "GUID_OPTIONS"
GUID_OPTIONS_THRUST_AS_THRUST = 8

# --------------------------------------------------------------------------- PX4 modes
PX4_MAIN_MANUAL: int = mavutil.PX4_CUSTOM_MAIN_MODE_MANUAL
PX4_MAIN_ALTCTL: int = mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL
PX4_MAIN_POSCTL: int = mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL
PX4_MAIN_AUTO: int = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
PX4_MAIN_ACRO: int = mavutil.PX4_CUSTOM_MAIN_MODE_ACRO
PX4_MAIN_OFFBOARD: int = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
PX4_MAIN_STABILIZED: int = mavutil.PX4_CUSTOM_MAIN_MODE_STABILIZED
PX4_MAIN_RATTITUDE: int = mavutil.PX4_CUSTOM_MAIN_MODE_RATTITUDE
PX4_AUTO_READY: int = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY
PX4_AUTO_TAKEOFF: int = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF
PX4_AUTO_LOITER: int = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER
PX4_AUTO_MISSION: int = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION
PX4_AUTO_RTL: int = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL
PX4_AUTO_LAND: int = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND

PX4_MAIN_MODES: dict[int, str] = {
    PX4_MAIN_MANUAL: "MANUAL", PX4_MAIN_ALTCTL: "ALTCTL", PX4_MAIN_POSCTL: "POSCTL",
    PX4_MAIN_AUTO: "AUTO", PX4_MAIN_ACRO: "ACRO", PX4_MAIN_OFFBOARD: "OFFBOARD",
    PX4_MAIN_STABILIZED: "STABILIZED", PX4_MAIN_RATTITUDE: "RATTITUDE",
    9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB_MODES: dict[int, str] = {
    PX4_AUTO_READY: "READY", PX4_AUTO_TAKEOFF: "TAKEOFF", PX4_AUTO_LOITER: "LOITER",
    PX4_AUTO_MISSION: "MISSION", PX4_AUTO_RTL: "RTL", PX4_AUTO_LAND: "LAND",
    8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}

PX4_OFFBOARD: Mode = (PX4_MAIN_OFFBOARD, 0)
PX4_HOLD: Mode = (PX4_MAIN_AUTO, PX4_AUTO_LOITER)
PX4_LAND: Mode = (PX4_MAIN_AUTO, PX4_AUTO_LAND)
PX4_RTL: Mode = (PX4_MAIN_AUTO, PX4_AUTO_RTL)
PX4_POSCTL: Mode = (PX4_MAIN_POSCTL, 0)
PX4_LAND_LIKE: frozenset[Mode] = frozenset({PX4_RTL, PX4_LAND})

# --------------------------------------------------------------------------- ArduCopter
COPTER_MODES: dict[int, str] = {
    n: name for n, name in mavutil.mode_mapping_acm.items() if n not in (8, 10)}
COPTER_NUMBERS: dict[str, int] = {name: n for n, name in COPTER_MODES.items()}
COPTER_STABILIZE = COPTER_NUMBERS["STABILIZE"]
COPTER_GUIDED = COPTER_NUMBERS["GUIDED"]
COPTER_LOITER = COPTER_NUMBERS["LOITER"]
COPTER_RTL = COPTER_NUMBERS["RTL"]
COPTER_LAND = COPTER_NUMBERS["LAND"]
COPTER_GUIDED_NOGPS = COPTER_NUMBERS["GUIDED_NOGPS"]
COPTER_OFFBOARD_LIKE = frozenset({COPTER_GUIDED, COPTER_GUIDED_NOGPS})
COPTER_LAND_LIKE = frozenset(
    COPTER_NUMBERS[n] for n in ("RTL", "LAND", "SMART_RTL", "AUTO_RTL"))


# What each autopilot streams as the vehicle state: PX4 has ODOMETRY (one message, one
# timestamp); ArduCopter has none (its GCS_MAVLink ap_message table has no ODOMETRY: a
# SET_MESSAGE_INTERVAL for 331 is DENIED), so its state is ATTITUDE_QUATERNION (attitude,
# body rates) with LOCAL_POSITION_NED (position, velocity), paired on time_boot_ms.
STATE_MESSAGES: dict[str, tuple[int, ...]] = {
    "px4": (MSG_ODOMETRY,),
    "ardupilot": (MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED),
}


# --------------------------------------------------------------------------- functions
def dialect_of(autopilot: int | str) -> Dialect | None:
    """``"px4"`` / ``"ardupilot"`` from a MAV_AUTOPILOT number or a name; None if neither."""
    if isinstance(autopilot, str):
        return autopilot if autopilot in ("px4", "ardupilot") else None
    if autopilot == MAV_AUTOPILOT_PX4:
        return "px4"
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return None


def autopilot_id(dialect: Dialect) -> int:
    """The MAV_AUTOPILOT number a dialect's HEARTBEAT carries."""
    return MAV_AUTOPILOT_PX4 if dialect == "px4" else MAV_AUTOPILOT_ARDUPILOTMEGA


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode: ``main << 16 | sub << 24``."""
    return ((main & 0xFF) << 16) | ((sub & 0xFF) << 24)


def px4_decode(custom_mode: int) -> Mode:
    """(main, sub) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def pack_mode(dialect: Dialect, mode: Mode) -> int:
    """HEARTBEAT.custom_mode of a mode in a dialect."""
    return px4_custom_mode(*mode) if dialect == "px4" else mode[0]


def decode_mode(autopilot: int | str, custom_mode: int) -> Mode:
    """The (main, sub) / (number, 0) mode of a HEARTBEAT.custom_mode."""
    if dialect_of(autopilot) == "px4":
        return px4_decode(custom_mode)
    return custom_mode, 0


def is_known_mode(dialect: Dialect, mode: Mode) -> bool:
    """Whether a mode exists in the dialect's table."""
    if dialect == "px4":
        main, sub = mode
        return main in PX4_MAIN_MODES and (main != PX4_MAIN_AUTO or sub in PX4_AUTO_SUB_MODES)
    return mode[0] in COPTER_MODES


def mode_name(autopilot: int | str, custom_mode: int) -> str:
    """Human name of a mode: ``OFFBOARD``, ``AUTO.LAND``, ``GUIDED_NOGPS``, ``MODE42``..."""
    d = dialect_of(autopilot)
    if d == "px4":
        main, sub = px4_decode(custom_mode)
        name = PX4_MAIN_MODES.get(main, f"MAIN{main}")
        if main == PX4_MAIN_AUTO:
            return f"{name}.{PX4_AUTO_SUB_MODES.get(sub, f'SUB{sub}')}"
        return name
    if d == "ardupilot":
        return COPTER_MODES.get(custom_mode, f"MODE{custom_mode}")
    return f"custom mode {custom_mode}"


def is_offboard(autopilot: int | str, custom_mode: int) -> bool:
    """Whether the mode takes our setpoints: PX4 OFFBOARD, ArduCopter GUIDED / GUIDED_NOGPS."""
    d = dialect_of(autopilot)
    if d == "px4":
        return px4_decode(custom_mode)[0] == PX4_MAIN_OFFBOARD
    if d == "ardupilot":
        return custom_mode in COPTER_OFFBOARD_LIKE
    return False


def is_land_like(autopilot: int | str, custom_mode: int) -> bool:
    """Land or return-to-launch modes (an autopilot failsafe we must not fight)."""
    d = dialect_of(autopilot)
    if d == "px4":
        main, sub = px4_decode(custom_mode)
        return main == PX4_MAIN_AUTO and sub in (PX4_AUTO_RTL, PX4_AUTO_LAND)
    if d == "ardupilot":
        return custom_mode in COPTER_LAND_LIKE
    return False


def is_land(d: Dialect, custom_mode: int) -> bool:
    """The dialect's land mode (PX4 AUTO.LAND, ArduCopter LAND)."""
    if d == "px4":
        return px4_decode(custom_mode) == PX4_LAND
    return custom_mode == COPTER_LAND


def is_hold(d: Dialect, custom_mode: int) -> bool:
    """The dialect's hold (PX4 AUTO.LOITER, ArduCopter LOITER)."""
    if d == "px4":
        return px4_decode(custom_mode) == PX4_HOLD
    return custom_mode == COPTER_LOITER


def offboard_mode_of(d: Dialect) -> tuple[str, Mode]:
    """The mode that takes our setpoints: PX4 OFFBOARD, ArduCopter GUIDED_NOGPS."""
    return ("OFFBOARD", PX4_OFFBOARD) if d == "px4" else \
        ("GUIDED_NOGPS", (COPTER_GUIDED_NOGPS, 0))


def land_mode_of(d: Dialect) -> tuple[str, Mode]:
    """The autopilot's land mode: PX4 AUTO.LAND, ArduCopter LAND."""
    return ("AUTO.LAND", PX4_LAND) if d == "px4" else ("LAND", (COPTER_LAND, 0))


def hold_mode_of(d: Dialect) -> tuple[str, Mode]:
    """The autopilot's hold: PX4 AUTO.LOITER, ArduCopter LOITER."""
    return ("AUTO.LOITER", PX4_HOLD) if d == "px4" else ("LOITER", (COPTER_LOITER, 0))


def param_from_wire(value: float, param_type: int, bytewise: bool) -> float:
    """PARAM_VALUE.param_value as the number it stands for. With ``bytewise`` (PX4's
    MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) an integer parameter's bits sit in the
    float (``mavlink_parameters.cpp``: COM_OBL_RC_ACT 5 reads 7.0e-45); otherwise
    (ArduPilot's ``GCS_Param.cpp``, a C cast) the float is the value."""
    if not bytewise or param_type not in MAV_PARAM_INT_TYPES:
        return float(value)
    raw = struct.pack("<f", float(value))
    signed = param_type in (mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16,
                            mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_INT64)
    return float(struct.unpack("<i" if signed else "<I", raw)[0])


def param_to_wire(value: float, param_type: int, bytewise: bool) -> float:
    """The PARAM_SET / PARAM_VALUE float that carries ``value`` (see :func:`param_from_wire`)."""
    if not bytewise or param_type not in MAV_PARAM_INT_TYPES:
        return float(value)
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def version_int(major: int, minor: int, patch: int, kind: int = 255) -> int:
    """AUTOPILOT_VERSION.flight_sw_version: ``major<<24 | minor<<16 | patch<<8 | kind``
    (kind 255: FIRMWARE_VERSION_TYPE_OFFICIAL)."""
    return (major << 24) | (minor << 16) | (patch << 8) | kind


def version_tuple(flight_sw_version: int) -> tuple[int, int, int]:
    """(major, minor, patch) of AUTOPILOT_VERSION.flight_sw_version."""
    v = flight_sw_version
    return (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF


def torque_output_unsupported(output: str, dialect: str | None,
                              flight_sw_version: int | None) -> str | None:
    """Why torque output cannot fly on this autopilot, or None.

    Torque output needs SET_ACTUATOR_CONTROL_TARGET, which PX4 dropped in 1.14 and
    ArduPilot never took. Rate output (SET_ATTITUDE_TARGET) flies on both.
    """
    if output != "torque":
        return None
    if dialect == "ardupilot":
        return ("torque output needs SET_ACTUATOR_CONTROL_TARGET, which ArduPilot does not "
                "accept; use controller.output: rate")
    if dialect == "px4" and flight_sw_version:
        major, minor, patch = version_tuple(flight_sw_version)
        if (major, minor) >= (1, 14):
            return (f"torque output needs SET_ACTUATOR_CONTROL_TARGET, which PX4 dropped in "
                    f"1.14 (this vehicle runs {major}.{minor}.{patch}); use controller.output: "
                    f"rate")
    return None
