"""What the runner has observed, as the state machine reads it.

:class:`ObservationBuilder` keeps the latest heartbeat, version, landed state and state,
and the acks, parameter values and parameter errors since the last call;
:meth:`ObservationBuilder.build` turns them into one immutable :class:`Observation`.
Pure: every time is given by the caller; messages are duck-typed (anything with
``get_type()`` and pymavlink's fields).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

from offboard.geometry import yaw_of
from offboard.link.protocol import (
    MAV_AUTOPILOT_INVALID,
    MAV_AUTOPILOT_PX4,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    param_from_wire,
)
from offboard.types import Vec3, VehicleState

RATE_WINDOW = 20  # state intervals behind the measured stream rate


@dataclass(frozen=True)
class Heartbeat:
    """The target autopilot's HEARTBEAT."""

    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int = 3
    type: int = 2

    @property
    def armed(self) -> bool:
        """MAV_MODE_FLAG_SAFETY_ARMED."""
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


class AutopilotVersion(NamedTuple):
    """The parts of AUTOPILOT_VERSION we keep (a NamedTuple: JSON-able as a list)."""

    flight_sw_version: int = 0
    capabilities: int = 0


@dataclass(frozen=True)
class Observation:
    """What the runner has seen; see the module docstring for which fields are latest."""

    now_s: float
    heartbeat: Heartbeat | None = None
    heartbeat_rx_s: float | None = None
    autopilot_version: AutopilotVersion | None = None
    acks: tuple[tuple[int, int], ...] = ()
    param_values: Mapping[str, float] = field(default_factory=dict)
    param_errors: Mapping[str, int] = field(default_factory=dict)  # PARAM_ERROR name -> error
    state_time_s: float | None = None
    state_rx_s: float | None = None
    pos_ned_m: Vec3 | None = None
    yaw_rad: float | None = None
    landed_state: int | None = None
    armed: bool | None = None  # None: from heartbeat.base_mode
    state_rate_hz: float | None = None  # the state stream's rate, measured (vehicle clock)
    interrupt_requested: bool = False
    safety_violation: str | None = None

    def is_armed(self) -> bool:
        """``armed`` if given, else the heartbeat's armed flag (False without a heartbeat)."""
        if self.armed is not None:
            return self.armed
        return self.heartbeat is not None and self.heartbeat.armed


class ObservationBuilder:
    """Keeps what the runner reads and turns it into :class:`Observation` s.

    Latest values stay until replaced; acks, parameter values and parameter errors are
    handed out once (``build`` drains them). An integer PARAM_VALUE is decoded bytewise
    when the autopilot says so (AUTOPILOT_VERSION's PARAM_ENCODE_BYTEWISE; before a
    version, a PX4 heartbeat), else read as cast (ArduPilot). Pure: every time is given
    by the caller. Set ``interrupt_requested`` (sticky) and ``safety_violation`` directly.
    ``observe(msg, rx_s)`` takes a pymavlink-like message (``get_type()`` and its
    fields, duck-typed: nothing here imports pymavlink) and keeps HEARTBEAT (of the
    target only, and never one with MAV_AUTOPILOT_INVALID), COMMAND_ACK,
    PARAM_VALUE, PARAM_ERROR, AUTOPILOT_VERSION and EXTENDED_SYS_STATE; state messages go
    through ``on_state`` (or ``build(now, state)``).
    """

    def __init__(self, target_sysid: int | None = None,
                 target_compid: int | None = None,
                 own_ids: tuple[int, int] | None = None) -> None:
        self.target_sysid, self.target_compid = target_sysid, target_compid
        self.own_ids = own_ids  # COMMAND_ACKs addressed elsewhere are not ours
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_rx_s: float | None = None
        self.autopilot_version: AutopilotVersion | None = None
        self.state: VehicleState | None = None
        self.state_rx_s: float | None = None
        self.landed_state: int | None = None
        self.interrupt_requested = False
        self.safety_violation: str | None = None
        self._state_dts: deque[float] = deque(maxlen=RATE_WINDOW)
        self.state_rate_hz: float | None = None
        self._acks: list[tuple[int, int]] = []
        self._params: dict[str, float] = {}
        self._param_errors: dict[str, int] = {}

    def on_heartbeat(self, hb: Heartbeat, rx_s: float) -> None:
        self.heartbeat, self.heartbeat_rx_s = hb, rx_s

    def on_ack(self, command: int, result: int) -> None:
        self._acks.append((int(command), int(result)))

    def on_param(self, name: str, value: float) -> None:
        self._params[name] = float(value)

    def on_param_error(self, name: str, error: int) -> None:
        self._param_errors[name] = int(error)

    @property
    def params_bytewise(self) -> bool:
        """Whether integer parameters come bytewise (see the class docstring)."""
        if self.autopilot_version is not None:
            return bool(self.autopilot_version.capabilities
                        & MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        return self.heartbeat is not None and self.heartbeat.autopilot == MAV_AUTOPILOT_PX4

    def on_autopilot_version(self, v: AutopilotVersion) -> None:
        self.autopilot_version = v

    def on_landed_state(self, landed_state: int) -> None:
        self.landed_state = int(landed_state)

    def on_state(self, state: VehicleState, rx_s: float) -> None:
        """A new state; its vehicle time also measures the stream's rate: the median of the
        last :data:`RATE_WINDOW` intervals, once there are that many."""
        if self.state is not None and state.t_s > self.state.t_s:
            self._state_dts.append(state.t_s - self.state.t_s)
            if len(self._state_dts) == RATE_WINDOW:
                self.state_rate_hz = 1.0 / sorted(self._state_dts)[RATE_WINDOW // 2]
        self.state, self.state_rx_s = state, rx_s

    def observe(self, msg: object, rx_s: float) -> bool:
        """Keep what matters of one message; True if it was used."""
        t = msg.get_type()  # type: ignore[attr-defined]
        src = getattr(msg, "get_srcSystem", None)
        if self.target_sysid is not None and src is not None and src() != self.target_sysid:
            return False
        if t == "HEARTBEAT":
            comp = getattr(msg, "get_srcComponent", None)
            if self.target_compid and comp is not None and comp() != self.target_compid:
                return False
            if msg.autopilot == MAV_AUTOPILOT_INVALID:  # type: ignore[attr-defined]
                return False
            self.on_heartbeat(Heartbeat(msg.autopilot, msg.base_mode,  # type: ignore[attr-defined]
                                        msg.custom_mode, msg.system_status,  # type: ignore[attr-defined]
                                        msg.type), rx_s)  # type: ignore[attr-defined]
        elif t == "COMMAND_ACK":
            if self.own_ids is not None:
                ts = getattr(msg, "target_system", 0) or 0
                tc = getattr(msg, "target_component", 0) or 0
                if (ts and ts != self.own_ids[0]) or (tc and tc != self.own_ids[1]):
                    return False  # an answer to somebody else's command
            self.on_ack(msg.command, msg.result)  # type: ignore[attr-defined]
        elif t == "PARAM_VALUE":
            value = param_from_wire(msg.param_value,  # type: ignore[attr-defined]
                                    getattr(msg, "param_type", 0), self.params_bytewise)
            self.on_param(_name(msg.param_id), value)  # type: ignore[attr-defined]
        elif t == "PARAM_ERROR":
            self.on_param_error(_name(msg.param_id), msg.error)  # type: ignore[attr-defined]
        elif t == "AUTOPILOT_VERSION":
            self.on_autopilot_version(AutopilotVersion(
                msg.flight_sw_version, msg.capabilities))  # type: ignore[attr-defined]
        elif t == "EXTENDED_SYS_STATE":
            self.on_landed_state(msg.landed_state)  # type: ignore[attr-defined]
        else:
            return False
        return True

    def build(self, now_s: float, state: VehicleState | None = None,
              state_age_s: float | None = None) -> Observation:
        """The observation at ``now_s``; a ``state`` given here was received
        ``state_age_s`` ago (default: now)."""
        if state is not None:
            self.on_state(state, now_s - (state_age_s or 0.0))
        st = self.state
        yaw = None
        if st is not None:
            yaw = yaw_of(st.rot_body_to_ned)
        obs = Observation(
            now_s=now_s, heartbeat=self.heartbeat, heartbeat_rx_s=self.heartbeat_rx_s,
            autopilot_version=self.autopilot_version, acks=tuple(self._acks),
            param_values=dict(self._params), param_errors=dict(self._param_errors),
            state_time_s=None if st is None else st.t_s, state_rx_s=self.state_rx_s,
            pos_ned_m=None if st is None else st.pos_ned_m, yaw_rad=yaw,
            landed_state=self.landed_state, interrupt_requested=self.interrupt_requested,
            state_rate_hz=self.state_rate_hz,
            safety_violation=self.safety_violation,
        )
        self._acks.clear()
        self._params.clear()
        self._param_errors.clear()
        return obs


def _name(raw: object) -> str:
    """A MAVLink param_id (bytes or str, NUL padded) as text."""
    name = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return name.rstrip("\x00")
