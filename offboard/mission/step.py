"""What one call of the state machine returns, why a flight ends, and the options."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from offboard.link.protocol import MSG_EXTENDED_SYS_STATE
from offboard.mission.actions import Action
from offboard.mission.plan import ReferencePlan


class Phase(str, Enum):
    """Where the flight is."""

    WAIT_HEARTBEAT = "wait_heartbeat"
    DETECT = "detect"
    REQUEST_STREAMS = "request_streams"
    WAIT_STATE = "wait_state"
    PREFLIGHT = "preflight"
    CONFIGURE = "configure"
    PRIME = "prime"
    SET_MODE = "set_mode"
    ARM = "arm"
    TAKEOFF = "takeoff"
    TRACK = "track"
    DESCEND = "descend"
    TOUCHDOWN = "touchdown"
    REENTER = "reenter"
    HOLD = "hold"
    KILL = "kill"
    LAND = "land"
    WAIT_DISARM = "wait_disarm"
    RESTORE = "restore"
    DONE = "done"
    FAILED = "failed"


class Outcome(str, Enum):
    """Why the flight ended; ``value`` starts the exit reason."""

    COMPLETED = "completed"
    NO_HEARTBEAT = "no heartbeat"
    UNSUPPORTED_AUTOPILOT = "unsupported autopilot"
    NO_STATE = "no state"
    PREFLIGHT_REFUSED = "preflight refused"
    CONFIGURE_FAILED = "configure failed"
    MODE_REJECTED = "mode rejected"
    ARM_REJECTED = "arm rejected"
    LAND_REJECTED = "land rejected"
    DISARMED = "disarmed in flight"
    NOT_DISARMED = "not disarmed"
    RESTORE_FAILED = "restore failed"
    LINK_LOST = "link lost"
    INTERRUPTED = "interrupted"
    SAFETY = "safety"
    OFFBOARD_LOST = "offboard lost"


EXIT_CODES = {
    Outcome.COMPLETED: 0, Outcome.NO_HEARTBEAT: 3, Outcome.UNSUPPORTED_AUTOPILOT: 2,
    Outcome.NO_STATE: 1, Outcome.PREFLIGHT_REFUSED: 2, Outcome.CONFIGURE_FAILED: 1,
    Outcome.MODE_REJECTED: 1, Outcome.ARM_REJECTED: 1, Outcome.LAND_REJECTED: 1,
    Outcome.DISARMED: 1, Outcome.NOT_DISARMED: 1, Outcome.RESTORE_FAILED: 1,
    Outcome.LINK_LOST: 3, Outcome.INTERRUPTED: 130, Outcome.SAFETY: 1, Outcome.OFFBOARD_LOST: 1,
}


@dataclass(frozen=True)
class Step:
    """What the runner does after one call. ``exit_code`` is None until ``done``."""

    phase: Phase
    actions: tuple[Action, ...] = ()
    stream_setpoints: bool = False
    reference_phase: str | None = None  # 'hold_start' | 'takeoff' | 'track' | 'descend'
    plan: ReferencePlan | None = None
    on_ground: bool = False  # armed on the ground: estimates frozen, body rates zero
    mass_ramp: bool = False  # on the ground, the takeoff well above: ramp the mass estimate
    lifted_off: bool = False  # lift-off detected at this step
    done: bool = False
    exit_code: int | None = None
    exit_reason: str = ""
    outcome: Outcome | None = None
    events: tuple[str, ...] = ()


@dataclass(frozen=True)
class FsmOptions:
    """Timeouts and stream choices of the state machine (defaults fit PX4 and ArduPilot)."""

    command_tries: int = 3
    command_interval_s: float = 1.0
    confirm_timeout_s: float = 3.0  # after ACCEPTED, for the heartbeat to show the change
    in_progress_timeout_s: float = 10.0
    connect_timeout_s: float | None = None  # None: link.heartbeat_timeout_s
    wait_state_timeout_s: float = 5.0
    state_msg_ids: tuple[int, ...] | None = None  # None: the dialect's STATE_MESSAGES
    aux_streams: tuple[tuple[int, float], ...] = ((MSG_EXTENDED_SYS_STATE, 10.0),)
    # streams the app does not read, switched off when ``link.quiet_streams`` (interval -1)
    # (33 GLOBAL_POSITION_INT and 24 GPS_RAW_INT: PX4 streams them by default)
    quiet_streams: tuple[int, ...] = (30, 31, 32, 105, 83, 33, 24)
    touchdown_timeout_s: float = 10.0
    disarm_timeout_s: float = 60.0
    max_reentries: int = 3
