"""The flight state machine.

One cohesive machine (about 1000 lines): every phase handler shares the retry, timeout and
failure bookkeeping below, so it stays in one file; its records are in
:mod:`offboard.mission.step`, its inputs in :mod:`offboard.mission.observe`, its outputs
in :mod:`offboard.mission.actions`, the plan in :mod:`offboard.mission.plan`.

Pure: no sockets, no clock. The runner owns the link and the clock;
once per loop iteration it gathers what it has observed into an
:class:`Observation` and calls :meth:`MissionFSM.step`, which returns a
:class:`Step`: the actions to send now, whether to stream setpoints, which
reference to fly, and, at the end, the exit code and reason.

How to drive it (the runner's contract)
---------------------------------------

1. ``fsm = MissionFSM(mission, preflight.check(mission, plant_thrust))``.
2. Every iteration (at least every 50 ms, also when no message arrived): read every
   message once and dispatch it, build an ``Observation`` and call
   ``step = fsm.step(obs)``. Then, in this order:

   * send each of ``step.actions`` to the target autopilot (``mission.link``):
     :class:`SendCommandLong`, :class:`SendSetMode`, :class:`RequestMessage` and
     :class:`SetMessageInterval` are COMMAND_LONGs (``a.command_long()`` gives
     ``(command, params)``; confirmation 0); :class:`SetParam` is PARAM_SET,
     :class:`RequestParam` is PARAM_REQUEST_READ (param_index -1). The FSM retries
     by itself: send every action exactly once.
   * for each state message that arrives while ``step.stream_setpoints`` is true:
     ``ref = step.plan.update(state.t_s)`` (vehicle clock), one controller step,
     one setpoint. While it is false, send no setpoint at all (there is no hidden
     resend: a hung companion stops commanding).
   * ``if step.done: return step.exit_code`` (print ``step.exit_reason``).
3. ``step.events`` are human-readable lines worth logging (phase changes, warnings).

Observation fields are of two kinds. *Latest* values, passed on every call:
``heartbeat`` (only the target autopilot component's) and ``heartbeat_rx_s``,
``autopilot_version``, ``state_time_s`` (the vehicle's timestamp of the latest state),
``state_rx_s``, ``pos_ned_m``, ``yaw_rad``, ``landed_state``, ``armed``,
``interrupt_requested`` (sticky once Ctrl-C was pressed), ``safety_violation``
(e.g. from :func:`check_safety` on the latest state, None when fine). *Since the last
call*: ``acks`` ((command, result) pairs of COMMAND_ACK) and ``param_values``
(PARAM_VALUE name -> value). ``now_s`` and every ``*_rx_s`` are on the runner's
monotonic clock; timeouts use them. Plan phases use ``state_time_s``.
:class:`ObservationBuilder` keeps this bookkeeping for a runner (``observe(msg, rx_s)``
for pymavlink-like messages, ``build(now_s, state)``).

The plan (``step.plan``, a :class:`ReferencePlan`) is built when PRIME starts, from
where the vehicle stands, and scheduled on the vehicle clock when the vehicle is
seen armed; before that it is the start rest point at every time, so the reference
never jumps. Use ``step.plan`` rather than building one: the machine's TAKEOFF /
TRACK / DESCEND boundaries are that plan's.

Phases
------

WAIT_HEARTBEAT -> DETECT (AUTOPILOT_VERSION, optional; with ``read_params``, then the
autopilot's parameters by name, :mod:`offboard.mission.params`) -> REQUEST_STREAMS
(SET_MESSAGE_INTERVAL, failures are warnings) -> WAIT_STATE -> PREFLIGHT -> CONFIGURE
(ArduPilot: GUID_OPTIONS bit 3) -> PRIME (``prime_s`` of setpoints) -> SET_MODE
(OFFBOARD / GUIDED_NOGPS) -> ARM -> TAKEOFF -> TRACK -> DESCEND -> LAND (the
autopilot's land mode) -> WAIT_DISARM -> RESTORE (GUID_OPTIONS back) -> DONE.
With ``landing.autopilot_land: false`` DESCEND ends on the ground and TOUCHDOWN
waits for ``landed_state`` ON_GROUND, then disarms. Side phases: REENTER (offboard
left on its own, ``safety.reenter_offboard``), HOLD and KILL (safety actions).
Every failure passes through RESTORE when a parameter was changed and the link is
up, and ends in FAILED with an :class:`Outcome`.

With ``read_params`` (the runner sets it) DETECT reads the dialect's parameters
(:func:`offboard.autopilot_params.names_to_read`) before any other command, keeps
:func:`offboard.autopilot_params.derive`'s facts in ``autopilot_facts``, refuses the
flight (exit 2) on their refusals (a failsafe where nothing happens when the companion
stops), and, with ``vehicle.thrust_calibration: hover``, replaces ``mission`` by the one with
the hover-derived maximum thrust and ``preflight`` by its check: a runner normalizes the
thrust with ``machine.mission`` from then on.

REQUEST_STREAMS asks for the dialect's state messages (``protocol.STATE_MESSAGES``) at the
controller's rate and EXTENDED_SYS_STATE at 10 Hz, and, with ``link.quiet_streams``,
switches off the streams the app does not read.

Abnormal ends (``Step.outcome``; exit codes 0 ok, 1 failure, 2 refused/config,
3 link, 130 interrupted): ``interrupt_requested`` in the air hands over to the
autopilot's land mode and still ends with 130 once disarmed (before takeoff it just
stops); nothing from the autopilot (no heartbeat, no state) for
``link.heartbeat_timeout_s`` ends at once with 3 (one best-effort land request if armed);
a state older than ``safety.state_timeout_s`` while streaming stops the setpoints at
once and ends with 3 "link lost" (the autopilot's own offboard-loss failsafe takes the
vehicle); a ``safety_violation`` in the air runs ``safety.action`` (hold / land / stop =
force disarm); the autopilot leaving offboard on its own stops the stream at once
and ends ("offboard lost") unless ``safety.reenter_offboard`` (never into a land /
RTL failsafe, at most ``max_reentries``).

Commands are retried (3 tries, 1 s apart by default). A COMMAND_ACK with
DENIED / FAILED / UNSUPPORTED / CANCELLED fails the phase, naming the result;
TEMPORARILY_REJECTED is retried; IN_PROGRESS waits. Mode and arm changes count
as done when the heartbeat shows them (an ACCEPTED ack alone waits for that up to
``confirm_timeout_s``).
"""


from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

from offboard.autopilot_params import AutopilotFacts, VehicleHint, derive, names_to_read
from offboard.link.protocol import (
    GUID_OPTIONS,
    GUID_OPTIONS_THRUST_AS_THRUST,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_LANDED_STATE_UNDEFINED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MSG_AUTOPILOT_VERSION,
    RESULT_NAMES,
    STATE_MESSAGES,
    Dialect,
    dialect_of,
    is_hold,
    is_land,
    is_land_like,
    is_offboard,
    mode_name,
    torque_output_unsupported,
    version_tuple,
)
from offboard.mission.actions import (
    NAV_LAND,
    Action,
    RequestMessage,
    RequestParam,
    SetMessageInterval,
    SetParam,
    arm_command,
    hold_mode,
    land_mode,
    offboard_mode,
)
from offboard.mission.observe import RATE_WINDOW, AutopilotVersion, Observation
from offboard.mission.params import ParamReader, calibrated, param_events
from offboard.mission.plan import ReferencePlan, build_reference_plan
from offboard.mission.step import EXIT_CODES, FsmOptions, Outcome, Phase, Step
from offboard.preflight import check, sampling_refusal

LIFTOFF_HEIGHT_M = 0.05  # this far above the start: lifted off (without EXTENDED_SYS_STATE)
CLIMB_CONFIRM_M = 0.02  # IN_AIR counts once the vehicle is this far above its start
REANCHOR_LEAD_M = 0.3  # the reference this far up at lift-off: the takeoff starts again there
RATE_WAIT_S = 2.0  # WAIT_STATE waits this long at most for the stream's measured rate
GRANTED_RATE_TOL = 0.9  # a stream below this share of the asked rate is a shortfall

if TYPE_CHECKING:
    from offboard.config import Mission
    from offboard.preflight import PreflightReport

class _Exchange:
    """One request with retries, answered by an ack and/or a confirming observation.

    ``ack_command`` None: no COMMAND_ACK (parameters); only ``confirmed`` ends it.
    ``needs_confirm``: an ACCEPTED ack alone is not enough; wait for ``confirmed``.
    """

    def __init__(self, action: Action, what: str, ack_command: int | None, needs_confirm: bool,
                 opts: FsmOptions, step_index: int) -> None:
        self.action, self.what = action, what
        self.ack_command, self.needs_confirm = ack_command, needs_confirm
        self.opts = opts
        self.created = step_index
        self.sent = 0
        self.last_s = -math.inf
        self.accepted_s: float | None = None
        self.in_progress_s: float | None = None
        self.last_result: int | None = None

    def update(self, now: float, acks: tuple[tuple[int, int], ...], confirmed: bool,
               step_index: int, out: list[Action]) -> tuple[str, str]:
        """('ok' | 'wait' | 'fail', why); appends what to send to ``out``."""
        if confirmed:
            return "ok", ""
        if step_index > self.created and self.ack_command is not None:
            for cmd, res in acks:
                if cmd != self.ack_command:
                    continue
                self.last_result = res
                if res == MAV_RESULT_ACCEPTED:
                    if self.accepted_s is None:
                        self.accepted_s = now
                elif res == MAV_RESULT_IN_PROGRESS:
                    self.in_progress_s = now
                elif res != MAV_RESULT_TEMPORARILY_REJECTED:
                    return "fail", f"{self.what}: {RESULT_NAMES.get(res, f'result {res}')}"
        if self.accepted_s is not None:
            if not self.needs_confirm:
                return "ok", ""
            if now - self.accepted_s > self.opts.confirm_timeout_s:
                return "fail", (f"{self.what}: ACCEPTED but not seen in effect within "
                                f"{self.opts.confirm_timeout_s:g} s")
            return "wait", ""
        if (self.in_progress_s is not None
                and now - self.in_progress_s < self.opts.in_progress_timeout_s):
            return "wait", ""
        if now - self.last_s >= self.opts.command_interval_s:
            if self.sent >= self.opts.command_tries:
                last = ("no answer" if self.last_result is None
                        else f"last answer {RESULT_NAMES.get(self.last_result, self.last_result)}")
                return "fail", (f"{self.what}: {last} after {self.sent} tries "
                                f"{self.opts.command_interval_s:g} s apart")
            out.append(self.action)
            self.sent += 1
            self.last_s = now
        return "wait", ""


_STREAMING = frozenset({Phase.PRIME, Phase.SET_MODE, Phase.ARM, Phase.TAKEOFF, Phase.TRACK,
                        Phase.DESCEND, Phase.TOUCHDOWN, Phase.REENTER})
_AIRBORNE = frozenset({Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND, Phase.TOUCHDOWN,
                       Phase.REENTER})
_FLYING_PLAN = {"hold_start": Phase.TAKEOFF, "takeoff": Phase.TAKEOFF, "track": Phase.TRACK,
                "descend": Phase.DESCEND}
_PRE_ARM = frozenset({Phase.PREFLIGHT, Phase.CONFIGURE, Phase.PRIME, Phase.SET_MODE})
_WRAP_UP = frozenset({Phase.LAND, Phase.WAIT_DISARM, Phase.HOLD, Phase.KILL, Phase.RESTORE})


class MissionFSM:
    """The flight state machine; see the module docstring for the runner's contract.

    Deterministic: the same observations give the same steps. Attributes worth
    reading: ``phase``, ``dialect``, ``autopilot_version``, ``plan``, ``outcome``.
    """

    def __init__(self, mission: Mission, preflight: PreflightReport | None = None,
                 options: FsmOptions | None = None, *, read_params: bool = False) -> None:
        if preflight is None:
            preflight = check(mission)
        self.mission = mission
        self.read_params = read_params
        self.autopilot_facts: AutopilotFacts | None = None
        self._reader: ParamReader | None = None
        self.preflight = preflight
        self.opts = options or FsmOptions()
        self.phase = Phase.WAIT_HEARTBEAT
        self.dialect: Dialect | None = None
        self.autopilot_version: AutopilotVersion | None = None
        self.plan: ReferencePlan | None = None
        self.outcome: Outcome | None = None
        self.reason = ""
        self.reentries = 0
        self._t_start: float | None = None
        self._since = 0.0
        self._k = 0  # step index
        self._ex: _Exchange | None = None
        self._stage = ""
        self._lifted = False  # lift-off seen (see _check_liftoff)
        self._lifted_now = False  # ... at this step
        self._noted: set[str] = set()
        self._states_seen = 0  # in WAIT_STATE: the granted rate is measured over these
        self.granted_rate_hz: float | None = None  # the state stream's rate, as measured
        self._last_state_t: float | None = None
        self._queue: list[tuple[int, float]] = []
        self._guid_old: int | None = None  # GUID_OPTIONS to restore
        self._guid_new = 0
        self._pending_old = 0
        self._param_seen: float | None = None  # last GUID_OPTIONS value the autopilot sent
        self._land_why = ""
        self._interrupt_seen = False
        self._safety_seen = False
        self._final: Step | None = None
        self._actions: list[Action] = []
        self._events: list[str] = []
        self._stream = False
        self._obs = Observation(0.0)
        self.phase_log: list[tuple[float, str]] = []
        self._last_step: Step | None = None

    # ---------------------------------------------------------------- public

    def step(self, obs: Observation) -> Step:
        """Advance with what was observed since the last call; see the module docstring."""
        st = self._step(obs)
        self._last_step = st
        return st

    update = step

    @property
    def done(self) -> bool:
        return self._final is not None

    @property
    def exit_code(self) -> int | None:
        return None if self._final is None else self._final.exit_code

    @property
    def exit_reason(self) -> str:
        return self.reason

    @property
    def streaming(self) -> bool:
        """Whether the last step asked for setpoints."""
        return self._last_step is not None and self._last_step.stream_setpoints

    @property
    def phase_name(self) -> str:
        return self.phase.value

    @property
    def autopilot_name(self) -> str | None:
        return self.dialect

    def _step(self, obs: Observation) -> Step:
        self._k += 1
        if self._final is not None:
            return self._final
        self._actions, self._events = [], []
        self._obs = obs
        if self._t_start is None:
            self._t_start = obs.now_s
            self._since = obs.now_s
            self.phase_log.append((obs.now_s, self.phase.value))
            self._events.append(f"waiting for a heartbeat on {self.mission.link.url}")
        if self.phase is not Phase.WAIT_HEARTBEAT:
            self._check_link()
        if self._final is None:
            self._check_interrupt()
        if self._final is None:
            self._check_safety()
        for _ in range(12):  # let a phase hand over to the next within one call
            if self._final is not None:
                break
            before = self.phase
            getattr(self, "_on_" + self.phase.value)()
            if self.phase is before:
                break
        if self._final is not None:
            final = self._final
            if self._actions or self._events:
                return replace(final, actions=tuple(self._actions), events=tuple(self._events))
            return final
        lifted_now, self._lifted_now = self._lifted_now, False
        return Step(phase=self.phase, actions=tuple(self._actions),
                    stream_setpoints=self._stream, reference_phase=self._ref_phase(),
                    plan=self.plan, on_ground=self._on_ground(), mass_ramp=self._mass_ramp(),
                    lifted_off=lifted_now, events=tuple(self._events))

    # ---------------------------------------------------------------- helpers

    @property
    def state_msg_ids(self) -> tuple[int, ...]:
        """The messages that carry the vehicle state on this autopilot."""
        if self.opts.state_msg_ids is not None:
            return self.opts.state_msg_ids
        return STATE_MESSAGES.get(self.dialect or "px4", STATE_MESSAGES["px4"])

    @property
    def _now(self) -> float:
        return self._obs.now_s

    def _enter(self, phase: Phase, note: str = "") -> None:
        self.phase = phase
        self._since = self._now
        self._ex = None
        self._stage = ""
        self.phase_log.append((self._now, phase.value))
        self._events.append(f"phase {phase.value}" + (f": {note}" if note else ""))

    def _exchange(self, action: Action, what: str, ack: int | None, confirm: bool,
                  confirmed: bool) -> tuple[str, str]:
        if self._ex is None:
            self._ex = _Exchange(action, what, ack, confirm, self.opts, self._k)
        return self._ex.update(self._now, self._obs.acks, confirmed, self._k, self._actions)

    def _mode(self) -> int | None:
        hb = self._obs.heartbeat
        return None if hb is None else hb.custom_mode

    def _mode_name(self) -> str:
        m = self._mode()
        return "unknown" if m is None or self.dialect is None else mode_name(self.dialect, m)

    def _in_offboard(self) -> bool:
        m = self._mode()
        return m is not None and self.dialect is not None and is_offboard(self.dialect, m)

    def _fresh(self) -> bool:
        o = self._obs
        return (o.state_rx_s is not None and o.state_time_s is not None
                and self._now - o.state_rx_s <= self.mission.safety.state_timeout_s)

    def _ref_phase(self) -> str | None:
        if not self._stream or self.plan is None:
            return None
        t = self._obs.state_time_s
        ph = "hold_start" if t is None else self.plan.phase_at(t)
        return "descend" if ph == "done" else ph

    def _fail(self, outcome: Outcome, why: str) -> None:
        """Record the failure (the first one wins) and wind down through RESTORE."""
        if self.outcome is None or self.outcome is Outcome.COMPLETED:
            self.outcome, self.reason = outcome, why
        else:
            self.reason += f"; then {why}"
        self._stream = False
        self._enter(Phase.RESTORE, why)

    def _terminate(self) -> None:
        outcome = self.outcome or Outcome.COMPLETED
        if outcome is Outcome.COMPLETED and not self.reason:
            self.reason = "completed: flew the mission, landed and disarmed"
        self.outcome = outcome
        self._stream = False
        phase = Phase.DONE if outcome is Outcome.COMPLETED else Phase.FAILED
        self.phase = phase
        self.phase_log.append((self._now, phase.value))
        self._events.append(f"phase {phase.value}: {self.reason}")
        self._final = Step(phase=phase, done=True, exit_code=EXIT_CODES[outcome],
                           exit_reason=self.reason, outcome=outcome, plan=self.plan)

    def _land(self, note: str) -> None:
        self._stream = True  # keep the vehicle on the reference until the autopilot has it
        self._enter(Phase.LAND, note)

    def _start_flight(self) -> None:
        t0 = self._obs.state_time_s
        assert self.plan is not None and t0 is not None
        self.plan = self.plan.at(t0)
        self._events.append(
            f"plan scheduled: hold from {t0:.3f} s, takeoff {self.plan.t_takeoff_s:.3f} s, "
            f"track {self.plan.t_track_s:.3f} s, descend {self.plan.t_descend_s:.3f} s, "
            f"end {self.plan.t_end_s:.3f} s (vehicle clock)")
        self._enter(Phase.TAKEOFF)

    # ---------------------------------------------------------------- global checks

    def _check_link(self) -> None:
        o, link = self._obs, self.mission.link
        age = math.inf if o.heartbeat_rx_s is None else self._now - o.heartbeat_rx_s
        if o.state_rx_s is not None:  # states from the autopilot prove the link alive too
            age = min(age, self._now - o.state_rx_s)
        if age <= link.heartbeat_timeout_s:
            return
        why = (f"link lost: no heartbeat for {age:.1f} s (link.heartbeat_timeout_s = "
               f"{link.heartbeat_timeout_s:g}) on {link.url} in phase {self.phase.value}")
        if o.is_armed() and self.dialect is not None:
            self._actions.append(land_mode(self.dialect))  # best effort; no answer expected
            why += "; sent a land request, the autopilot's failsafe has the vehicle"
        if self._guid_old is not None:
            why += f"; {GUID_OPTIONS} not restored to {self._guid_old}"
        if self.outcome not in (None, Outcome.COMPLETED):
            why = f"{why} (after {self.reason})"
        self.outcome, self.reason = Outcome.LINK_LOST, why
        self._terminate()

    def _check_interrupt(self) -> None:
        if not self._obs.interrupt_requested or self._interrupt_seen:
            return
        self._interrupt_seen = True
        ph = self.phase
        if ph in _AIRBORNE or (ph is Phase.ARM and self._obs.is_armed()):
            self.outcome = Outcome.INTERRUPTED
            self.reason = f"interrupted in phase {ph.value}: landed by the autopilot"
            self._land("interrupt requested")
        elif ph in _WRAP_UP:
            self._events.append(f"interrupt requested in phase {ph.value}: already winding down")
        else:
            self._fail(Outcome.INTERRUPTED, f"interrupted in phase {ph.value}, before takeoff")

    def _check_safety(self) -> None:
        if self._safety_seen:
            return
        ph = self.phase
        why = self._obs.safety_violation
        if why is None and ph in _STREAMING and not self._fresh():
            # Stale state while commanding: stop the setpoints so that the autopilot's own
            # offboard-loss failsafe takes over, and end with "link lost".
            o = self._obs
            age = math.inf if o.state_rx_s is None else self._now - o.state_rx_s
            self._safety_seen = True
            why = (f"link lost: no fresh state for {age:.2f} s (safety.state_timeout_s = "
                   f"{self.mission.safety.state_timeout_s:g}) in phase {ph.value}; stopped "
                   f"sending setpoints, the autopilot's failsafe has the vehicle")
            if self.outcome not in (None, Outcome.COMPLETED):
                why = f"{why} (after {self.reason})"
            self.outcome, self.reason = Outcome.LINK_LOST, why
            self._stream = False
            self._terminate()
            return
        if why is None:
            return
        armed = self._obs.is_armed()
        if ph in _PRE_ARM or (ph is Phase.ARM and not armed):
            self._safety_seen = True
            self._fail(Outcome.SAFETY, f"safety: {why}, in phase {ph.value} before takeoff")
            return
        if ph not in _AIRBORNE and ph is not Phase.ARM:
            return
        self._safety_seen = True
        act = self.mission.safety.action
        self.outcome = Outcome.SAFETY
        self.reason = f"safety: {why}, in phase {ph.value}; action {act}"
        if act == "hold":
            self._stream = True
            self._enter(Phase.HOLD, why)
        elif act == "stop":
            self._stream = False
            self._enter(Phase.KILL, why)
        else:
            self._land(why)

    # ---------------------------------------------------------------- phases

    def _on_wait_heartbeat(self) -> None:
        o = self._obs
        if o.heartbeat is not None and o.heartbeat_rx_s is not None:
            self._enter(Phase.DETECT, f"heartbeat from autopilot type {o.heartbeat.autopilot}")
            return
        link = self.mission.link
        limit = self.opts.connect_timeout_s or link.heartbeat_timeout_s
        assert self._t_start is not None
        if self._now - self._t_start > limit:
            self.outcome = Outcome.NO_HEARTBEAT
            self.reason = (f"no heartbeat on {link.url} within {limit:g} s (from sysid "
                           f"{link.target_sysid}, compid {link.target_compid}): is the "
                           f"autopilot running and sending to this address?")
            self._terminate()

    def _on_detect(self) -> None:
        o = self._obs
        assert o.heartbeat is not None
        if self._stage == "params":
            self._on_params()
            return
        hb_d = dialect_of(o.heartbeat.autopilot)
        want = self.mission.autopilot
        if want != "auto" and hb_d is not None and hb_d != want:
            self.outcome = Outcome.UNSUPPORTED_AUTOPILOT
            self.reason = (f"dialect mismatch: the mission says autopilot: {want}, but the "
                           f"heartbeat is {hb_d} (MAV_AUTOPILOT {o.heartbeat.autopilot}); "
                           f"refused before any command (the other dialect's mode numbers "
                           f"mean something else there)")
            self._terminate()
            return
        busy = self._busy_vehicle(hb_d or (want if want != "auto" else None))
        if busy:
            self._fail(Outcome.PREFLIGHT_REFUSED, f"preflight refused: {busy}; this app only "
                       f"takes off from a disarmed vehicle on the ground, and touches nothing "
                       f"(not even its stream rates) of one that is flying")
            return
        if o.autopilot_version is not None:
            self.autopilot_version = o.autopilot_version
        st, why = self._exchange(RequestMessage(MSG_AUTOPILOT_VERSION), "AUTOPILOT_VERSION",
                                 MAV_CMD_REQUEST_MESSAGE, True, o.autopilot_version is not None)
        if st == "wait":
            return
        if st == "fail":
            self._events.append(f"no AUTOPILOT_VERSION ({why}); using the heartbeat's type")
        if want != "auto":
            self.dialect = want
            if hb_d is None:
                self._events.append(f"mission sets autopilot: {want}; the heartbeat reports "
                                    f"autopilot type {o.heartbeat.autopilot}: using {want}")
        elif hb_d is None:
            self.outcome = Outcome.UNSUPPORTED_AUTOPILOT
            self.reason = (f"unsupported autopilot: the heartbeat reports MAV_AUTOPILOT "
                           f"{o.heartbeat.autopilot} (PX4 is {MAV_AUTOPILOT_PX4}, ArduPilot "
                           f"{MAV_AUTOPILOT_ARDUPILOTMEGA}); set autopilot: px4 or ardupilot "
                           f"in the mission to force a dialect")
            self._terminate()
            return
        else:
            self.dialect = hb_d
        if self.read_params:
            self._stage, self._ex = "params", None
            self._on_params()
            return
        self._streams_next()

    def _on_params(self) -> None:
        """DETECT's parameter stage: read, derive, refuse or calibrate, then the streams."""
        assert self.dialect is not None
        av = self.autopilot_version
        version = version_tuple(av.flight_sw_version) if av and av.flight_sw_version else None
        if self._reader is None:
            self._reader = ParamReader(names_to_read(self.dialect, version),
                                       tries=self.opts.command_tries,
                                       interval_s=min(0.5, self.opts.command_interval_s))
        o = self._obs
        if not self._reader.update(self._now, o.param_values, o.param_errors, self._actions):
            return
        facts = derive(self.dialect, self._reader.values, VehicleHint.of_mission(self.mission),
                       version, self._reader.names)
        self.autopilot_facts = facts
        self._events.extend(param_events(facts))
        if not facts.ok:
            self._fail(Outcome.PREFLIGHT_REFUSED, "preflight refused: autopilot parameters: "
                       + " ".join(x if x.endswith(".") else x + "." for x in facts.refusals))
            return
        cal = calibrated(self.mission, facts)
        if cal is not None:
            self.mission = cal
            self.preflight = check(cal)
            self._events.append(f"vehicle.thrust_max_n = {cal.vehicle.thrust_max_n:g} N from "
                                f"the hover throttle; pre-flight check again: "
                                f"{'OK' if self.preflight.ok else 'REFUSED'}")
        self._streams_next()

    def _streams_next(self) -> None:
        states = self.state_msg_ids
        self._queue = [(m, self.mission.rate_hz) for m in states]
        self._queue += list(self.opts.aux_streams)
        if self.mission.link.quiet_streams:  # quiet only what the app does not read
            self._queue += [(m, 0.0) for m in self.opts.quiet_streams if m not in states]
        self._enter(Phase.REQUEST_STREAMS, f"dialect {self.dialect}")

    def _on_request_streams(self) -> None:
        while self._queue:
            msg_id, hz = self._queue[0]
            interval = -1 if hz <= 0.0 else max(1, int(round(1e6 / hz)))
            what = "off" if hz <= 0.0 else f"at {hz:g} Hz"
            act = SetMessageInterval(msg_id, interval)
            st, why = self._exchange(act, f"SET_MESSAGE_INTERVAL {msg_id} {what}",
                                     MAV_CMD_SET_MESSAGE_INTERVAL, False, False)
            if st == "wait":
                return
            if st == "fail":
                self._events.append(f"warning: {why}; continuing")
            self._queue.pop(0)
            self._ex = None
        self._enter(Phase.WAIT_STATE)

    def _busy_vehicle(self, dialect: str | None) -> str:
        """Why the vehicle is someone else's flight (armed), or ''."""
        hb = self._obs.heartbeat
        if hb is None:
            return ""
        if hb.armed:
            mode = f" in {mode_name(dialect, hb.custom_mode)}" if dialect is not None else ""
            return f"the vehicle is already armed{mode}"
        if dialect is not None and is_offboard(dialect, hb.custom_mode):
            # disarmed in the offboard mode: PX4 stays there after a landing; say so, go on
            note = f"note: the vehicle is disarmed in {mode_name(dialect, hb.custom_mode)}"
            if note not in self._noted:
                self._noted.add(note)
                self._events.append(note)
        return ""

    def _on_wait_state(self) -> None:
        o = self._obs
        if o.state_time_s is not None and o.state_time_s != self._last_state_t:
            self._last_state_t = o.state_time_s
            self._states_seen += 1
        # wait for the stream's rate too: RATE_WINDOW intervals, all after the stream requests
        # took effect (the measurement ignores what came before), at most RATE_WAIT_S
        rate_known = o.state_rate_hz is not None and self._states_seen > RATE_WINDOW
        waited = self._now - self._since
        if self._fresh() and o.pos_ned_m is not None and (rate_known or waited > RATE_WAIT_S):
            # too few states for the median within RATE_WAIT_S: their count says the rate
            few = o.state_rate_hz is None and self._states_seen <= RATE_WINDOW
            self.granted_rate_hz = (self._states_seen / waited if few else o.state_rate_hz)
            self._enter(Phase.PREFLIGHT)
            return
        if self._now - self._since > self.opts.wait_state_timeout_s:
            ids = ", ".join(str(m) for m in self.state_msg_ids)
            self._fail(Outcome.NO_STATE,
                       f"no state: no fresh vehicle state (messages {ids}) within "
                       f"{self.opts.wait_state_timeout_s:g} s of requesting the streams")

    def _on_preflight(self) -> None:
        r, o = self.preflight, self._obs
        for w in r.warnings:
            self._events.append(f"preflight warning: {w}")
        if not r.ok:
            self._fail(Outcome.PREFLIGHT_REFUSED, "preflight refused: " + " ".join(
                x if x.endswith(".") else x + "." for x in r.reasons))
            return
        why = torque_output_unsupported(
            self.mission.controller.output, self.dialect,
            self.autopilot_version.flight_sw_version if self.autopilot_version else None)
        if why:
            self._fail(Outcome.PREFLIGHT_REFUSED, "preflight refused: " + why)
            return
        granted = self.granted_rate_hz
        if granted is not None and granted < GRANTED_RATE_TOL * self.mission.rate_hz:
            why = sampling_refusal(self.mission.controller, granted)
            if why:
                self._fail(Outcome.PREFLIGHT_REFUSED, f"preflight refused: the autopilot "
                           f"streams the state at {granted:.0f} Hz, not the "
                           f"{self.mission.rate_hz:g} Hz asked, and at {granted:.0f} Hz {why}")
                return
            self._events.append(f"warning: the autopilot streams the state at {granted:.0f} Hz, "
                                f"not the {self.mission.rate_hz:g} Hz asked; the controller "
                                f"runs at {granted:.0f} Hz (dt from the state times)")
        if o.is_armed():
            self._fail(Outcome.PREFLIGHT_REFUSED, "preflight refused: the vehicle is already "
                       "armed; this app only takes off from a disarmed vehicle on the ground")
            return
        if o.landed_state in (MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_TAKEOFF):
            self._fail(Outcome.PREFLIGHT_REFUSED, f"preflight refused: the vehicle reports "
                       f"landed_state {o.landed_state} (in the air), not on the ground")
            return
        self._enter(Phase.CONFIGURE if self.dialect == "ardupilot" else Phase.PRIME)

    def _on_configure(self) -> None:
        pv = self._obs.param_values
        if self._stage == "":
            self._stage = "read"
        if self._stage == "read":
            got = pv.get(GUID_OPTIONS)
            st, why = self._exchange(RequestParam(GUID_OPTIONS), f"read {GUID_OPTIONS}", None,
                                     True, got is not None)
            if st == "wait":
                return
            if st == "fail":
                self._fail(Outcome.CONFIGURE_FAILED, f"configure failed: {why}")
                return
            old = int(round(float(got)))  # type: ignore[arg-type]
            if old & GUID_OPTIONS_THRUST_AS_THRUST:
                self._events.append(f"{GUID_OPTIONS} = {old}: thrust already as thrust")
                self._enter(Phase.PRIME)
                return
            self._guid_new = old | GUID_OPTIONS_THRUST_AS_THRUST
            self._stage, self._ex = "write", None
            self._pending_old = old
        if self._stage == "write":
            ok = self._param_is(self._guid_new)
            st, why = self._exchange(SetParam(GUID_OPTIONS, float(self._guid_new)),
                                     f"set {GUID_OPTIONS} = {self._guid_new}", None, True, ok)
            if st == "wait":
                return
            if st == "fail":
                self._fail(Outcome.CONFIGURE_FAILED, f"configure failed: {why}"
                           + self._param_note())
                return
            self._guid_old = self._pending_old
            self._events.append(f"{GUID_OPTIONS} {self._guid_old} -> {self._guid_new} "
                                f"(thrust as thrust); restored at the end")
            self._enter(Phase.PRIME)

    def _param_is(self, want: int) -> bool:
        got = self._obs.param_values.get(GUID_OPTIONS)
        if got is None:
            return False
        self._param_seen = float(got)
        return int(round(float(got))) == want

    def _param_note(self) -> str:
        if self._param_seen is None:
            return ""
        return f" (the autopilot answers {GUID_OPTIONS} = {self._param_seen:g})"

    def _on_prime(self) -> None:
        o = self._obs
        if self.plan is None:
            assert o.pos_ned_m is not None
            self.plan = build_reference_plan(self.mission, o.pos_ned_m, start_yaw_rad=o.yaw_rad)
            p = self.plan.start.pos_ned_m
            self._events.append(f"start point [{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}] m NED")
        self._stream = True
        if self._now - self._since >= self.mission.prime_s:
            self._enter(Phase.SET_MODE)

    def _on_set_mode(self) -> None:
        assert self.dialect is not None
        act = offboard_mode(self.dialect)
        st, why = self._exchange(act, f"mode {act.name}", MAV_CMD_DO_SET_MODE, True,
                                 self._in_offboard())
        if st == "ok":
            self._enter(Phase.ARM, f"in {act.name}")
        elif st == "fail":
            self._fail(Outcome.MODE_REJECTED, f"mode rejected: {why} (vehicle in "
                       f"{self._mode_name()})")

    def _on_arm(self) -> None:
        armed = self._obs.is_armed()
        if not self._in_offboard():
            self._fail(Outcome.OFFBOARD_LOST, f"offboard lost: the autopilot left offboard for "
                       f"{self._mode_name()} before arming")
            return
        st, why = self._exchange(arm_command(True), "arm", MAV_CMD_COMPONENT_ARM_DISARM, True,
                                 armed)
        if st == "ok":
            self._start_flight()
        elif st == "fail":
            self._fail(Outcome.ARM_REJECTED, f"arm rejected: {why}")

    def _flight_checks(self, touchdown: bool = False) -> bool:
        """Disarm and offboard-loss checks in the air; False when the phase changed."""
        o = self._obs
        if not o.is_armed():
            if touchdown:
                self._enter(Phase.RESTORE, "disarmed on the ground")
                self._stream = False
                return False
            self._fail(Outcome.DISARMED, f"disarmed in flight: the autopilot disarmed the "
                       f"vehicle in phase {self.phase.value} (mode {self._mode_name()})")
            return False
        if self._in_offboard():
            return True
        name = self._mode_name()
        m = self._mode()
        land_like = m is not None and self.dialect is not None and is_land_like(self.dialect, m)
        s = self.mission.safety
        if s.reenter_offboard and not land_like and self.reentries < self.opts.max_reentries:
            self.reentries += 1
            self._stream = True
            self._enter(Phase.REENTER, f"the autopilot switched to {name}; re-entering "
                        f"(attempt {self.reentries} of {self.opts.max_reentries})")
            return False
        if not s.reenter_offboard:
            why = "not re-entering (safety.reenter_offboard is false)"
        elif land_like:
            why = "not re-entering a land/RTL failsafe"
        else:
            why = f"not re-entering: {self.opts.max_reentries} re-entries used"
        self._fail(Outcome.OFFBOARD_LOST, f"offboard lost: the autopilot switched to {name} "
                   f"on its own in phase {self.phase.value}; {why}")
        return False

    def _follow_plan(self) -> None:
        assert self.plan is not None
        t = self._obs.state_time_s
        ph = self.plan.phase_at(t) if t is not None else "takeoff"
        if ph == "done":
            if self.mission.landing.autopilot_land:
                self._land(f"{self.mission.landing.descend_to_m:g} m above the start: "
                           f"handing over to the autopilot's land mode")
            else:
                self._enter(Phase.TOUCHDOWN)
            return
        target = _FLYING_PLAN[ph]
        if target is not self.phase:
            self._enter(target)

    def _on_ground(self) -> bool:
        """Armed on the ground: before lift-off, and after touchdown (landed_state
        ON_GROUND while descending). The runner then freezes the estimates and sends zero
        body rates: an autopilot that integrates rate inputs into an attitude target even
        on the ground (ArduCopter) would otherwise tip the vehicle at lift-off, and the
        adaptation would wind up against the ground (or a spool-up with no thrust)."""
        if not self._stream or self.phase in (Phase.PRIME, Phase.SET_MODE, Phase.ARM):
            return self._stream
        if not self._lifted:
            return True
        return (self.phase in (Phase.DESCEND, Phase.TOUCHDOWN)
                and self._obs.landed_state == MAV_LANDED_STATE_ON_GROUND)

    def _lead_m(self) -> float | None:
        """How far the reference is above the vehicle (m, up positive), None unknown."""
        o, plan = self._obs, self.plan
        if plan is None or o.pos_ned_m is None or o.state_time_s is None:
            return None
        return o.pos_ned_m[2] - plan.update(o.state_time_s).pos_ned_m[2]

    def _mass_ramp(self) -> bool:
        """Still on the ground in TAKEOFF with the reference REANCHOR_LEAD_M above: the
        vehicle is heavier than the estimate lets the law lift (docs/takeoff.md)."""
        if self._lifted or self.phase is not Phase.TAKEOFF or not self._stream:
            return False
        lead = self._lead_m()
        return lead is not None and lead > REANCHOR_LEAD_M

    def _check_liftoff(self) -> None:
        """Lift-off: the autopilot says IN_AIR (EXTENDED_SYS_STATE) and the vehicle has risen
        CLIMB_CONFIRM_M (ArduCopter says IN_AIR once spooled, on the ground), or, from one that
        reports no landed state, the vehicle is LIFTOFF_HEIGHT_M above its start (a height
        estimate on the ground wanders: PX4's read 0.11 m at arming). Late (the reference
        already REANCHOR_LEAD_M ahead: a spool-up, a heavy vehicle), the takeoff is
        re-anchored at the state of lift-off."""
        o, plan = self._obs, self.plan
        if self._lifted or plan is None or o.pos_ned_m is None or o.state_time_s is None:
            return
        height = plan.ground_ned_m[2] - o.pos_ned_m[2]
        if o.landed_state is not None and o.landed_state != MAV_LANDED_STATE_UNDEFINED:
            # IN_AIR, and climbing: ArduCopter says IN_AIR once spooled, still on the ground
            if o.landed_state != MAV_LANDED_STATE_IN_AIR or height <= CLIMB_CONFIRM_M:
                return
        elif height <= LIFTOFF_HEIGHT_M:
            return
        self._lifted = self._lifted_now = True
        t = o.state_time_s
        lead = self._lead_m() or 0.0
        if lead > REANCHOR_LEAD_M and plan.phase_at(t) == "takeoff":
            self.plan = build_reference_plan(self.mission, plan.ground_ned_m, t,
                                             start_yaw_rad=plan.start.yaw_rad,
                                             start_ned_m=o.pos_ned_m, hold_s=0.0)
            self._events.append(f"lift-off at {t:.3f} s, {lead:.2f} m behind the reference: "
                                f"takeoff re-anchored at the state of lift-off (track "
                                f"{self.plan.t_track_s:.3f} s)")
        else:
            self._events.append(f"lift-off at {t:.3f} s ({height:.2f} m above the start)")

    def _on_takeoff(self) -> None:
        self._stream = True
        if self._flight_checks():
            self._check_liftoff()
            self._follow_plan()

    _on_track = _on_takeoff
    _on_descend = _on_takeoff

    def _on_touchdown(self) -> None:
        self._stream = True
        if not self._flight_checks(touchdown=True):
            return
        o = self._obs
        if self._stage == "" and o.landed_state == MAV_LANDED_STATE_ON_GROUND:
            self._stage = "disarm"
        if self._stage == "disarm":
            st, why = self._exchange(arm_command(False), "disarm", MAV_CMD_COMPONENT_ARM_DISARM,
                                     True, not o.is_armed())
            if st == "ok":
                self._stream = False
                self._enter(Phase.RESTORE, "disarmed on the ground")
            elif st == "fail":
                self._land(f"{why}; handing over to the autopilot's land mode")
            return
        if self._now - self._since > self.opts.touchdown_timeout_s:
            self._land(f"no touchdown (landed_state ON_GROUND) within "
                       f"{self.opts.touchdown_timeout_s:g} s; handing over to the autopilot")

    def _on_reenter(self) -> None:
        assert self.dialect is not None
        self._stream = True
        if not self._obs.is_armed():
            self._fail(Outcome.OFFBOARD_LOST, "offboard lost: the vehicle disarmed while "
                       "re-entering offboard")
            return
        if self._now - self._since < self.mission.prime_s and not self._in_offboard():
            return  # prime the setpoint stream first
        act = offboard_mode(self.dialect)
        st, why = self._exchange(act, f"re-enter {act.name}", MAV_CMD_DO_SET_MODE, True,
                                 self._in_offboard())
        if st == "ok":
            self._events.append(f"back in {act.name}")
            self._follow_plan()  # the flight phase of the plan's time (REENTER is none)
        elif st == "fail":
            self._fail(Outcome.OFFBOARD_LOST, f"offboard lost: {why}")

    def _on_hold(self) -> None:
        assert self.dialect is not None
        act = hold_mode(self.dialect)
        m = self._mode()
        st, why = self._exchange(act, f"mode {act.name}", MAV_CMD_DO_SET_MODE, True,
                                 m is not None and is_hold(self.dialect, m))
        if st == "ok":
            self._stream = False
            self.reason += f"; vehicle left holding in {act.name}"
            self._enter(Phase.RESTORE)
        elif st == "fail":
            self._land(f"{why}; landing instead")

    def _on_kill(self) -> None:
        self._stream = False
        st, why = self._exchange(arm_command(False, force=True), "kill (force disarm)",
                                 MAV_CMD_COMPONENT_ARM_DISARM, True, not self._obs.is_armed())
        if st == "ok":
            self.reason += "; motors stopped"
            self._enter(Phase.RESTORE)
        elif st == "fail":
            self._land(f"{why}; landing instead")

    def _on_land(self) -> None:
        assert self.dialect is not None
        o = self._obs
        m = self._mode()
        done = not o.is_armed() or (m is not None and is_land(self.dialect, m))
        if self._stage == "":
            self._stage = "mode"
        if self._stage == "mode":
            if (MAV_CMD_DO_SET_MODE, MAV_RESULT_ACCEPTED) in o.acks:
                # The autopilot took the land mode: stop commanding now (its heartbeat,
                # which confirms the mode, may be up to a second away).
                self._stream = False
            act = land_mode(self.dialect)
            st, why = self._exchange(act, f"mode {act.name}", MAV_CMD_DO_SET_MODE, True, done)
            if st == "fail":
                self._events.append(f"{why}; trying MAV_CMD_NAV_LAND")
                self._stage, self._ex = "nav_land", None
                self._land_why = why
            elif st == "ok":
                self._stream = False
                self._enter(Phase.WAIT_DISARM, f"autopilot landing in {self._mode_name()}")
                return
        if self._stage == "nav_land":
            st, why = self._exchange(NAV_LAND, "MAV_CMD_NAV_LAND", MAV_CMD_NAV_LAND, True,
                                     done or o.landed_state == MAV_LANDED_STATE_LANDING)
            if st == "ok":
                self._stream = False
                self._enter(Phase.WAIT_DISARM, f"autopilot landing in {self._mode_name()}")
            elif st == "fail":
                self._fail(Outcome.LAND_REJECTED, f"land rejected: {self._land_why}; {why}; "
                           f"stopped streaming, the autopilot's offboard-loss failsafe takes over")

    def _on_wait_disarm(self) -> None:
        self._stream = False
        if not self._obs.is_armed():
            self._enter(Phase.RESTORE, "disarmed")
            return
        if self._now - self._since > self.opts.disarm_timeout_s:
            why = (f"not disarmed: still armed {self.opts.disarm_timeout_s:g} s after the land "
                   f"mode took over (mode {self._mode_name()})")
            self._fail(Outcome.NOT_DISARMED, why)

    def _on_restore(self) -> None:
        self._stream = False
        if self._guid_old is None:
            self._terminate()
            return
        ok = self._param_is(self._guid_old)
        st, why = self._exchange(SetParam(GUID_OPTIONS, float(self._guid_old)),
                                 f"restore {GUID_OPTIONS} = {self._guid_old}", None, True, ok)
        if st == "wait":
            return
        why += self._param_note()
        if st == "ok":
            self._events.append(f"{GUID_OPTIONS} restored to {self._guid_old}")
        else:
            if self.outcome in (None, Outcome.COMPLETED):
                self.outcome = Outcome.RESTORE_FAILED
                self.reason = f"restore failed: {why}; {GUID_OPTIONS} left at {self._guid_new}"
            else:
                self.reason += f"; {GUID_OPTIONS} not restored ({why})"
        self._guid_old = None
        self._terminate()
