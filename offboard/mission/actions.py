"""What the state machine asks the runner to send: commands, mode changes, parameters.

Each action is a plain record; the runner encodes it (COMMAND_LONG, PARAM_SET,
PARAM_REQUEST_READ) on the link. The numbers are :mod:`offboard.link.protocol`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

from offboard.link.protocol import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_PARAM_TYPE_INT32,
    Dialect,
    Mode,
    hold_mode_of,
    land_mode_of,
    offboard_mode_of,
    pack_mode,
)

_NAN = float("nan")
Params7 = tuple[float, float, float, float, float, float, float]


_ZEROS7: Params7 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SendCommandLong:
    """A COMMAND_LONG to the target autopilot (``confirmation`` as sent: 0)."""

    command: int
    params: Params7 = _ZEROS7
    label: str = ""
    confirmation: int = 0

    def command_long(self) -> tuple[int, Params7]:
        """(command, params) of the COMMAND_LONG to send."""
        return self.command, self.params


@dataclass(frozen=True, init=False)
class SendSetMode(SendCommandLong):
    """MAV_CMD_DO_SET_MODE: params PX4 (1, main, sub), ArduPilot (1, mode number, 0).

    A :class:`SendCommandLong` like the others; ``custom_mode`` is the packed
    HEARTBEAT value, should a runner prefer the legacy SET_MODE message.
    """

    name: str = ""
    custom_main_mode: int = 0
    custom_sub_mode: int = 0
    base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    custom_mode: int = 0

    def __init__(self, name: str, custom_main_mode: int, custom_sub_mode: int = 0,
                 base_mode: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                 custom_mode: int = 0) -> None:
        for k, v in (("name", name), ("custom_main_mode", custom_main_mode),
                     ("custom_sub_mode", custom_sub_mode), ("base_mode", base_mode),
                     ("custom_mode", custom_mode)):
            object.__setattr__(self, k, v)
        SendCommandLong.__init__(
            self, MAV_CMD_DO_SET_MODE,
            (float(base_mode), float(custom_main_mode), float(custom_sub_mode),
             0.0, 0.0, 0.0, 0.0), f"mode {name}")


@dataclass(frozen=True, init=False)
class RequestMessage(SendCommandLong):
    """MAV_CMD_REQUEST_MESSAGE (512), param1 = msg_id."""

    msg_id: int = 0

    def __init__(self, msg_id: int) -> None:
        object.__setattr__(self, "msg_id", msg_id)
        SendCommandLong.__init__(self, MAV_CMD_REQUEST_MESSAGE,
                                 (float(msg_id), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                                 f"request message {msg_id}")


@dataclass(frozen=True, init=False)
class SetMessageInterval(SendCommandLong):
    """MAV_CMD_SET_MESSAGE_INTERVAL (511), param1 = msg_id, param2 = interval in us."""

    msg_id: int = 0
    interval_us: int = 0

    def __init__(self, msg_id: int, interval_us: int) -> None:
        object.__setattr__(self, "msg_id", msg_id)
        object.__setattr__(self, "interval_us", interval_us)
        SendCommandLong.__init__(self, MAV_CMD_SET_MESSAGE_INTERVAL,
                                 (float(msg_id), float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0),
                                 f"message {msg_id} every {interval_us} us")


@dataclass(frozen=True)
class SetParam:
    """PARAM_SET; the autopilot answers with a PARAM_VALUE echo."""

    name: str
    value: float
    param_type: int = MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class RequestParam:
    """PARAM_REQUEST_READ by name (param_index = -1)."""

    name: str


Action = SendCommandLong | SetParam | RequestParam
"""Everything the machine asks for. SendSetMode, RequestMessage and SetMessageInterval
are SendCommandLongs: a runner sends every command the same way."""


def _set_mode(d: Dialect, named: tuple[str, Mode]) -> SendSetMode:
    name, mode = named
    return SendSetMode(name, mode[0], mode[1], custom_mode=pack_mode(d, mode))


def offboard_mode(d: Dialect) -> SendSetMode:
    """The mode that takes our setpoints: PX4 OFFBOARD (6), ArduCopter GUIDED_NOGPS (20)."""
    return _set_mode(d, offboard_mode_of(d))


def land_mode(d: Dialect) -> SendSetMode:
    """The autopilot's land mode: PX4 AUTO.LAND (4, 6), ArduCopter LAND (9)."""
    return _set_mode(d, land_mode_of(d))


def hold_mode(d: Dialect) -> SendSetMode:
    """The autopilot's hold: PX4 AUTO.LOITER (4, 3), ArduCopter LOITER (5)."""
    return _set_mode(d, hold_mode_of(d))


def arm_command(arm: bool, force: bool = False) -> SendCommandLong:
    """MAV_CMD_COMPONENT_ARM_DISARM; ``force`` (disarm in the air) sends the magic param2."""
    return SendCommandLong(MAV_CMD_COMPONENT_ARM_DISARM,
                           (1.0 if arm else 0.0, float(ARM_FORCE_MAGIC) if force else 0.0,
                            0.0, 0.0, 0.0, 0.0, 0.0),
                           "arm" if arm else ("kill" if force else "disarm"))


NAV_LAND = SendCommandLong(MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, _NAN, _NAN, _NAN, _NAN), "land")
"""MAV_CMD_NAV_LAND here (yaw, lat, lon, alt NaN: where the vehicle is)."""
