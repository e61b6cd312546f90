"""The offboard loop: vehicle state in, controller, setpoints out, on the vehicle's clock.

The runner is only the loop (PX4's module around the library): it owns the link, the
clock and the signals, and hands off to small pieces: the flight logic is
:mod:`offboard.mission.fsm`, the law :mod:`offboard.control.backstepping`, the setpoint
encoding :mod:`offboard.runtime.setpoints`, the round-trip probe
:mod:`offboard.runtime.latency`, ``flight.csv`` and its statistics
:mod:`offboard.runtime.flightlog`, the status line :mod:`offboard.runtime.status`, and
the summary :mod:`offboard.summary`.

* Each tick is one state message (ODOMETRY). ``dt`` comes from the state timestamps and
  is clamped; a duplicate or reordered state is skipped.
* Setpoints are sent only while the state machine says to stream them, one per state,
  stamped with that state's time; nothing is ever re-sent in the background. With
  ``lockstep`` the runner answers every state, with a TIMESYNC token when it has no
  setpoint to send (see ``sitl/server.py``).
* Latency is measured from the state's arrival to its setpoint's send.
* ``flight.csv`` is flushed at least 10 times a second; every exit path writes
  ``summary.json``.
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from offboard.config import Mission
from offboard.control.base import finite_command
from offboard.control.factory import make_controller
from offboard.control.predictor import LatencyPredictor, VelocityBias
from offboard.link.connection import (
    Link,
    LinkError,
    default_busy_poll_s,
    mavlink,
    signing_state_path,
)
from offboard.link.messages import StatePairer, odometry_to_state
from offboard.link.protocol import MAV_LANDED_STATE_IN_AIR, MSG_ATTITUDE_QUATERNION
from offboard.log import write_json
from offboard.mission.actions import Action
from offboard.mission.fsm import MissionFSM
from offboard.mission.observe import ObservationBuilder
from offboard.mission.safety import check_safety
from offboard.mission.step import Step
from offboard.preflight import PreflightReport
from offboard.record import thrust_bounds
from offboard.runtime.flightlog import FlightLog
from offboard.runtime.latency import RttProbe
from offboard.runtime.setpoints import SetpointSender
from offboard.runtime.stategate import StateGate
from offboard.runtime.status import StatusLine
from offboard.runtime.takeoff import MassRamp
from offboard.summary import FlightStats, expected_offset_m, flight_summary
from offboard.types import RateCommand, TorqueCommand, VehicleState

NVF_PERIOD_S = 0.1  # NAMED_VALUE_FLOAT m_hat / z1_norm to the ground station


@dataclass
class RunOptions:
    """How the runner runs (the mission YAML says what it flies)."""

    url: str | None = None
    out_dir: str = "out/run"
    lockstep: bool = False
    status_line: bool = True
    signing_key: bytes | None = None
    max_wall_s: float | None = None
    busy_poll_s: float | None = None  # lockstep only; None: default_busy_poll_s()


@dataclass
class LinkStats:
    """Counters of one flight."""

    missed_ticks: int = 0
    states_received: int = 0
    setpoints_sent: int = 0
    tokens_sent: int = 0
    thrust_clips: int = 0
    torque_clips: int = 0


class Runner:
    """Fly one mission over one link. ``run()`` returns the process exit code."""

    def __init__(self, mission: Mission, opts: RunOptions,
                 preflight: PreflightReport | None = None) -> None:
        self.url = opts.url or mission.link.url
        if self.url != mission.link.url:  # one URL everywhere: the one flown (--connect)
            mission = replace(mission, link=replace(mission.link, url=self.url))
        self.mission = mission
        self.opts = opts
        self.last_statustext = ""
        self.out = Path(opts.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.ctrl = make_controller(mission)
        self.stats = LinkStats()
        self.machine = MissionFSM(mission, preflight, read_params=True)
        self.flightlog: FlightLog | None = None
        self.link: Link | None = None
        self.setpoints: SetpointSender | None = None
        self.state: VehicleState | None = None
        self.state_rx_wall: float | None = None
        self.plan: Any = None
        self.exit_reason = "not started"
        self.exit_code = 1
        self.events: list[tuple[float, str]] = []
        self.signals: list[str] = []
        self.safety_trips: list[tuple[float, str]] = []
        self.interrupts = 0
        self.status_line = StatusLine(opts.status_line)
        own_sysid = mission.link.sysid if mission.link.sysid is not None else \
            mission.link.target_sysid
        self.own_ids = (own_sysid, mission.link.compid)
        self.obs = ObservationBuilder(mission.link.target_sysid, mission.link.target_compid,
                                      self.own_ids)
        self._last_hb = 0.0
        self._last_nvf_t = -1.0
        self.mass_ramp = MassRamp(mission)  # the take-off's (docs/takeoff.md)
        self._wall0 = time.monotonic()
        # latency compensation (rate output): the predictor and the round-trip probe
        c = mission.controller
        mode = getattr(mission, "latency_compensation", "off")
        self.latency_mode = mode if c.output == "rate" else "off"
        self.predictor = (LatencyPredictor(c.g_m_s2, rate_tau_s=c.tau_ff_s)
                          if self.latency_mode != "off" else None)
        self.rtt = RttProbe()
        self.horizon_s = 0.0  # the horizon of the last tick
        self._lock0: tuple[float, float] | None = None  # lockstep: (clock, vehicle time)
        self.gate = StateGate()
        self.velbias = VelocityBias.make(mission.link.velocity_bias_tau_s)
        self.pairer = StatePairer()  # the state where ODOMETRY is not streamed (ArduCopter)

    # ------------------------------------------------------------------ setup
    def _open(self) -> None:
        # pinned to the autopilot's address (its first valid frame); with a key, the last
        # signing timestamp used with it is kept across runs
        key = self.opts.signing_key
        ml = self.mission.link
        self.link = Link(self.url, self.own_ids[0], self.own_ids[1],
                         tlog_path=str(self.out / "telemetry.tlog"), signing_key=key,
                         peer=(ml.target_sysid, ml.target_compid),
                         signing_state=signing_state_path(key, "app") if key else None)
        self.setpoints = SetpointSender(self.link, self.mission)
        c = self.mission.controller
        self.flightlog = FlightLog(self.out / "flight.csv", FlightStats(
            m_bounds_kg=(c.m_min_kg, c.m_max_kg),
            rate_clip_rad_s=c.rate_clip_rad_s if c.output == "rate" else None))

    def _install_signals(self) -> None:
        def on_signal(signum: int, _frame: Any) -> None:
            self.interrupts += 1
            self.obs.interrupt_requested = True
            self.signals.append(signal.Signals(signum).name)
            if self.interrupts >= 2:
                raise KeyboardInterrupt

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)

    # ------------------------------------------------------------------ loop
    def run(self) -> int:
        """Fly, then write the summary whatever happened."""
        with contextlib.suppress(ValueError):  # not in the main thread: no handlers
            self._install_signals()
        try:
            self._open()
            self._loop()
        except LinkError as exc:
            self.exit_reason = f"link error: {exc}"
            self.exit_code = 2
            print(f"error: {exc}", file=sys.stderr)
        except KeyboardInterrupt:
            self.exit_reason = "interrupted"
            self.exit_code = 130
        except Exception as exc:
            self.exit_reason = f"exception: {type(exc).__name__}: {exc}"
            self.exit_code = 1
            import traceback

            traceback.print_exc(file=sys.stderr)
        finally:
            self._finish()
        return self.exit_code

    def _loop(self) -> None:
        assert self.link is not None
        link = self.link
        spin_s = 0.0
        if self.opts.lockstep:
            spin_s = default_busy_poll_s() if self.opts.busy_poll_s is None \
                else max(0.0, self.opts.busy_poll_s)
        while True:
            now = time.monotonic()
            if now - self._last_hb >= 1.0:
                self._send_heartbeat()
                self._last_hb = now
            if self.opts.max_wall_s is not None and now - self._wall0 > self.opts.max_wall_s:
                self.obs.interrupt_requested = True
            msgs = link.poll(0.0, until_state=True) if spin_s else None
            if spin_s and not msgs:  # lockstep: spin a little before blocking
                until = time.perf_counter() + spin_s
                while not msgs and time.perf_counter() < until:
                    msgs = link.poll(0.0, until_state=True)
            if not msgs:
                msgs = link.poll(0.02)
            t_rx = time.perf_counter()
            ticked = False
            for m in msgs:
                if self._handle(m, t_rx):
                    ticked = True
                    if self.machine.done:
                        break
            if not ticked:
                self._step_machine(None)  # let timeouts progress without state
            if self.machine.done:
                self.exit_code = self.machine.exit_code or 0
                self.exit_reason = self.machine.exit_reason
                self.exit_reason += self.gate.note()
                if self.exit_reason.startswith(("no state", "link lost")) and self.last_statustext:
                    self.exit_reason += f"; the autopilot said: {self.last_statustext!r}"
                return
            self._maybe_flush()

    def _handle(self, m: Any, t_rx: float) -> bool:
        """Dispatch one message; returns True when it was a state tick."""
        t = m.get_type()
        if m.get_srcSystem() != self.mission.link.target_sysid:
            return False
        pair = MSG_ATTITUDE_QUATERNION in self.machine.state_msg_ids
        if t == "ODOMETRY" and not pair:
            st = odometry_to_state(m)
            if st is None:
                self._reject("invalid: a non-finite field, an unknown frame or a bad quaternion")
                return False
            self.stats.states_received += 1
            self._tick(st, t_rx, m.time_usec)
            return True
        if pair and t in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
            bad = self.pairer.invalid
            st = self.pairer.add(m)
            if st is None:
                if self.pairer.invalid > bad:
                    self._reject("invalid: a non-finite field or a bad quaternion")
                return False
            self.stats.states_received += 1
            self._tick(st, t_rx, int(round(st.t_s * 1e6)))
            return True
        if t == "TIMESYNC":
            self.rtt.answer(getattr(m, "tc1", 0), m.ts1, time.monotonic_ns())
        self.obs.observe(m, self._clock())
        if t == "STATUSTEXT":
            self.last_statustext = m.text
            self._event(f"autopilot: {m.text}")
        return False

    def _clock(self) -> float:
        """The one clock of every timeout and interval, whatever the vehicle's clock reads:
        monotonic wall time since the start. In lockstep, time is the simulator's: from the
        first state on the clock advances by the vehicle's time (continuous, offset to the
        wall time of that first state) plus the wall time since the latest state."""
        now = time.monotonic()
        if self._lock0 is None or self.state is None or self.state_rx_wall is None:
            return now - self._wall0
        return self._lock0[0] + (self.state.t_s - self._lock0[1]) + (now - self.state_rx_wall)

    def _step_machine(self, st: VehicleState | None) -> Step:
        now = self._clock()
        state_age = (time.monotonic() - self.state_rx_wall) if self.state_rx_wall else None
        step = self.machine.step(self.obs.build(now, st, state_age))
        if self.machine.mission is not self.mission and self.setpoints is not None:
            self.mission = self.machine.mission  # thrust_max_n from the hover throttle
            self.setpoints.use(self.mission)
        for action in step.actions:
            self._do(action)
        for ev in step.events:
            self._event(ev)
        return step

    def _reject(self, why: str) -> None:
        if self.gate.reject(why):
            self._event(f"state rejected ({why}); counted in summary.json states_rejected")

    def _tick(self, st: VehicleState, t_rx: float, stamp_us: int) -> None:
        now = time.monotonic()
        why = self.gate.check(st, now)
        if why is not None:
            if why != "duplicate":
                self._reject(why)
            return
        if self.opts.lockstep and self._lock0 is None:
            self._lock0 = (self._clock(), st.t_s)
        step_s = self.gate.accept(st, now)
        st = self.velbias.update(st) if self.velbias is not None else st
        period = 1.0 / min(self.mission.rate_hz, self.obs.state_rate_hz or math.inf)
        dt = period if step_s is None else step_s
        if step_s is not None and dt > 1.5 * period and self.machine.streaming:
            self.stats.missed_ticks += int(round(dt / period)) - 1
        dt = min(max(dt, 0.1 * period), 4.0 * period)
        self.state = st
        self.state_rx_wall = now
        if self.latency_mode == "auto" and not self.opts.lockstep and self.rtt.due(now):
            self._probe_rtt(now)  # only while states flow: a silent link gets nothing but HB
        if self.machine.streaming and self.obs.safety_violation is None:
            why = check_safety(self.mission.safety, st)
            if why is not None:
                self._trip(why)
        step = self._step_machine(st)
        if step.stream_setpoints:
            self._control_tick(st, dt, step, stamp_us, t_rx)
        elif self.opts.lockstep:
            assert self.link is not None
            self.link.send(self.link.mav.timesync_encode(0, stamp_us * 1000))
            self.stats.tokens_sent += 1

    def _command(self, st: VehicleState, dt: float, step: Step
                 ) -> tuple[RateCommand | TorqueCommand, Any, Any]:
        """The controller's command for this state (zero at idle), its status, the reference."""
        phase = step.reference_phase
        rate = self.mission.controller.output == "rate"
        zero: RateCommand | TorqueCommand = (RateCommand(0.0, (0.0, 0.0, 0.0)) if rate
                                             else TorqueCommand(0.0, (0.0, 0.0, 0.0)))
        if phase in (None, "idle") or step.plan is None:
            return zero, None, None
        if self.plan is None and self.flightlog is not None:
            self.flightlog.stats.ground_z = step.plan.ground_ned_m[2]
        self.plan = step.plan
        ref = step.plan.update(st.t_s)
        h = self.horizon_s = self._horizon() if self._airborne(phase) else 0.0
        adapt = not step.on_ground
        self._event(self.mass_ramp.apply(step, dt, self.ctrl))
        if self.predictor is not None and h > 0.0:
            # evaluate the law at the state the setpoint will meet, one round trip on
            sp = self.predictor.predict(st, h, *self._model_estimates())
            cmd, status = self.ctrl.step(sp, step.plan.update(sp.t_s), dt, adapt)
        else:
            cmd, status = self.ctrl.step(st, ref, dt, adapt)
        if not adapt and isinstance(cmd, RateCommand):  # on the ground: no body rates
            cmd = RateCommand(cmd.thrust_n, (0.0, 0.0, 0.0))
        if not finite_command(cmd) or not all(math.isfinite(x) for x in self.ctrl.est):
            self._trip(f"non-finite command {tuple(cmd)} or estimate {self.ctrl.est}")
            cmd = zero
        self.mass_ramp.last_thrust_n = cmd.thrust_n
        return cmd, status, ref

    def _control_tick(self, st: VehicleState, dt: float, step: Step, stamp_us: int,
                      t_rx: float) -> None:
        assert self.setpoints is not None and self.flightlog is not None
        cmd, status, ref = self._command(st, dt, step)
        if self.predictor is not None and isinstance(cmd, RateCommand):
            self.predictor.record(st.t_s, cmd.thrust_n, cmd.omega_frd_rad_s)
        clipped, other_clipped = self.setpoints.send(cmd, stamp_us)
        latency_ms = (time.perf_counter() - t_rx) * 1e3
        self.stats.setpoints_sent += 1
        if status is not None:
            self.stats.thrust_clips += clipped
            self.stats.torque_clips += other_clipped
            self.flightlog.write(st, ref.pos_ned_m, cmd, status, step.reference_phase or "idle",
                                 latency_ms, dt, self.horizon_s * 1e3)
            self._maybe_flush()
            self._named_values(st.t_s, self.flightlog.last_err_m, status)
        assert self.link is not None
        self.status_line.update(st.t_s, self.machine.phase_name, self.link.counters, status,
                                self.flightlog.last_err_m, self.horizon_s)

    def _maybe_flush(self) -> None:
        if self.flightlog is not None and self.flightlog.flush_due() and self.link is not None:
            self.link.flush_log()

    def _named_values(self, t_s: float, err_m: float, status: Any) -> None:
        if t_s - self._last_nvf_t < NVF_PERIOD_S:
            return
        self._last_nvf_t = t_s
        assert self.link is not None
        t_ms = int(t_s * 1000) & 0xFFFFFFFF
        self.link.send(self.link.mav.named_value_float_encode(t_ms, b"m_hat", status.m_hat_kg))
        self.link.send(self.link.mav.named_value_float_encode(t_ms, b"z1_norm", err_m))

    def _probe_rtt(self, now: float) -> None:
        """TIMESYNC request (tc1 = 0, ts1 = our clock in ns); the answer gives a round trip."""
        assert self.link is not None
        ns = time.monotonic_ns()
        self.rtt.sent(now, ns)
        self.link.send(self.link.mav.timesync_encode(0, ns))

    def _horizon(self) -> float:
        """The prediction horizon: fixed, or auto (measured; 0 in lockstep, where a
        setpoint meets the very state it answers)."""
        if self.latency_mode == "fixed":
            return float(self.mission.latency_s)
        if self.latency_mode == "auto" and not self.opts.lockstep:
            return self.rtt.horizon_s
        return 0.0

    def _airborne(self, phase: str | None) -> bool:
        """Whether to predict: the model has no ground, so only in the air (the autopilot's
        EXTENDED_SYS_STATE says IN_AIR; without it, while tracking)."""
        ls = self.obs.landed_state
        if ls is None:
            return phase == "track"
        return ls == MAV_LANDED_STATE_IN_AIR

    def _model_estimates(self) -> tuple[float, tuple[float, float, float]]:
        """m_hat and b1_hat for the predictor, inside their known bounds."""
        c = self.mission.controller
        e = self.ctrl.est
        m_hat = 1.0 / e[0] if e[0] > 0.0 else c.m_max_kg
        m_hat = min(max(m_hat, c.m_min_kg), c.m_max_kg)
        bb = c.bbar_m_s2
        return m_hat, (min(max(e[1], -bb), bb), min(max(e[2], -bb), bb),
                       min(max(e[3], -bb), bb))

    def _send_heartbeat(self) -> None:
        assert self.link is not None
        self.link.send(self.link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE))

    def _do(self, a: Action) -> None:
        """Carry out one action of the state machine on the link."""
        assert self.setpoints is not None
        self.setpoints.send_action(a)

    def _trip(self, why: str) -> None:
        """A safety limit tripped: hand it to the state machine (once) and log it."""
        if self.obs.safety_violation is None:
            self.obs.safety_violation = why
            self.safety_trips.append((self.state.t_s if self.state else 0.0, why))
            self._event(f"SAFETY: {why}")

    def _event(self, text: str) -> None:
        if not text:
            return
        t = self.state.t_s if self.state is not None else 0.0
        self.events.append((round(t, 3), text))
        self.status_line.event(t, text)

    # ------------------------------------------------------------------ finish
    def _finish(self) -> None:
        self.status_line.close()
        try:
            summary = self.summary()
        except Exception as exc:
            summary = {"exit_reason": self.exit_reason, "summary_error": repr(exc)}
        write_json(self.out / "summary.json", summary)
        if self.flightlog is not None:
            self.flightlog.close()
        if self.link is not None:
            self.link.close()

    def summary(self) -> dict[str, Any]:
        """The flight summary (:func:`offboard.summary.flight_summary`) plus the link's."""
        m = self.mission
        if (self.plan is not None and math.isfinite(self.plan.t0_s)
                and math.isfinite(self.plan.t_end_s)):
            bp, br = thrust_bounds(m.controller, self.plan, self.plan.t0_s, self.plan.t_end_s)
        else:
            bp = br = math.nan
        s: dict[str, Any] = {"exit_reason": self.exit_reason}
        fl = self.flightlog
        if fl is not None and fl.stats.rows:
            s.update(flight_summary(fl.stats, duration_planned_s=m.duration_s,
                                    rate_hz=m.rate_hz, output=m.controller.output,
                                    bound_paper_n=bp, bound_rigorous_n=br,
                                    thrust_clips=self.stats.thrust_clips,
                                    exit_reason=self.exit_reason, limits=m.verdict,
                                    offset_m=expected_offset_m(m.controller)))
            if self.exit_code == 0 and not s["flown"]:
                self.exit_code, self.exit_reason = 1, s["exit_reason"]
        lat = fl.stats.latency_ms if fl is not None else None
        hor = fl.stats.horizon_ms if fl is not None else None
        st = self.stats
        s.update({
            "exit_reason": self.exit_reason,
            "exit_code": self.exit_code,
            "url": self.url,
            "autopilot": self.machine.autopilot_name,
            "autopilot_version": list(self.machine.autopilot_version or ()) or None,
            "tick_latency_p50_ms": lat.quantile(0.50) if lat else None,
            "tick_latency_p99_ms": lat.quantile(0.99) if lat else None,
            "tick_latency_max_ms": lat.max if lat else None,
            "missed_ticks": st.missed_ticks,
            "setpoints_sent": st.setpoints_sent,
            "states_received": st.states_received,
            "states_skipped": self.gate.skipped,
            "states_rejected": self.gate.rejected,
            "state_pairs_skewed": self.pairer.skewed,
            "state_rate_requested_hz": m.rate_hz,
            "state_rate_hz": self.machine.granted_rate_hz,
            "tokens_sent": st.tokens_sent,
            "thrust_clips": st.thrust_clips,
            "torque_clips": st.torque_clips,
            "latency_compensation": self.latency_mode,
            "rtt_samples": self.rtt.rtt_ms.n,
            "rtt_p50_ms": _round3(self.rtt.rtt_ms.quantile(0.50)),
            "rtt_p90_ms": _round3(self.rtt.rtt_ms.quantile(0.90)),
            "horizon_p50_ms": hor.quantile(0.50) if hor else None,
            "horizon_max_ms": hor.max if hor else None,
            "link_counters": dict(self.link.counters) if self.link else {},
            "phases": self.machine.phase_log,
            "preflight": self.machine.preflight.to_dict(),
            "autopilot_params": (self.machine.autopilot_facts.to_dict()
                                 if self.machine.autopilot_facts else None),
            "events": self.events,
            "signals": self.signals,
            "safety_trips": self.safety_trips,
        })
        return s


def _round3(x: float | None) -> float | None:
    return None if x is None else round(x, 3)
