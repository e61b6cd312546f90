"""The offboard loop: vehicle state in, controller, setpoints out, on the vehicle's clock.

The runner is the module around the pure pieces (PX4's split): it owns the link,
the clock and the files; the flight logic is :mod:`offboard.mission`'s state
machine and the control law is :mod:`offboard.control.backstepping`.

* Each tick is one state message (ODOMETRY). ``dt`` comes from the state
  timestamps and is clamped; a duplicate or reordered state is skipped.
* Setpoints are sent only while the state machine says to stream them, one per
  state, stamped with that state's time; nothing is ever re-sent in the
  background. With ``lockstep`` set the runner answers every state, with a
  TIMESYNC token when it has no setpoint to send (see ``sitl/server.py``).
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
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.config import Mission
from offboard.control.backstepping import BacksteppingController
from offboard.control.predictor import LatencyPredictor
from offboard.link.connection import Link, LinkError, default_busy_poll_s, mavlink
from offboard.link.messages import RATES_ONLY_MASK, actuator_setpoint, odometry_to_state
from offboard.log import CsvLogWriter, write_json
from offboard.mission import fsm
from offboard.mission.actions import RequestParam, SendCommandLong, SetParam
from offboard.mission.observe import ObservationBuilder
from offboard.mission.safety import check_safety
from offboard.mission.step import Step
from offboard.preflight import PreflightReport
from offboard.record import (
    CSV_COLUMNS,
    FlightRecord,
    columns_from_rows,
    make_row,
    summarize,
    thrust_bounds,
)
from offboard.thrustcurve import ThrustCurve
from offboard.types import RateCommand, TorqueCommand, VehicleState

LINK_COLUMNS = ("phase", "latency_ms", "dt_s", "horizon_ms")
TIMESYNC_PERIOD_S = 0.1  # round-trip probes for latency_compensation: auto (real time)
RTT_WINDOW = 50  # the horizon comes from the last RTT_WINDOW round trips
STATE_MSGS = ("ODOMETRY", "EXTENDED_SYS_STATE", "ATTITUDE_TARGET")


@dataclass
class RunOptions:
    """How the runner runs (the mission YAML says what it flies)."""

    url: str | None = None
    out_dir: str = "out/run"
    lockstep: bool = False
    status_line: bool = True
    signing_key: bytes | None = None
    max_wall_s: float | None = None
    log_every: int = 1
    busy_poll_s: float | None = None  # lockstep only; None: default_busy_poll_s()


@dataclass
class LinkStats:
    """Counters and latency samples of one flight."""

    latencies_ms: list[float] = field(default_factory=list)
    missed_ticks: int = 0
    states_received: int = 0
    states_skipped: int = 0
    setpoints_sent: int = 0
    tokens_sent: int = 0
    thrust_clips: int = 0
    torque_clips: int = 0


class Runner:
    """Fly one mission over one link. ``run()`` returns the process exit code."""

    def __init__(self, mission: Mission, opts: RunOptions,
                 preflight: PreflightReport | None = None) -> None:
        self.mission = mission
        self.opts = opts
        self.url = opts.url or mission.link.url
        self.out = Path(opts.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.ctrl = BacksteppingController(mission.controller)
        self.rows: list[tuple] = []  # flight.csv rows; columns are built at the end
        self.last_err_m = math.nan
        self.stats = LinkStats()
        self.machine = fsm.MissionFSM(mission, preflight)
        self.csv: CsvLogWriter | None = None
        self.link: Link | None = None
        self.state: VehicleState | None = None
        self.state_rx_wall: float | None = None
        self.prev_state_t: float | None = None
        self.plan: Any = None
        self.plan_t0: float | None = None
        self.exit_reason = "not started"
        self.events: list[tuple[float, str]] = []
        self.signals: list[str] = []
        self.safety_trips: list[tuple[float, str]] = []
        self.exit_code = 1
        self.interrupts = 0
        self.curve = mission.vehicle.thrust_curve or ThrustCurve(
            max(mission.vehicle.thrust_max_n or 0.0, 1e-3))
        own_sysid = mission.link.sysid if mission.link.sysid is not None else \
            mission.link.target_sysid
        self.obs = ObservationBuilder(mission.link.target_sysid, mission.link.target_compid,
                                          (own_sysid, mission.link.compid))
        self._last_flush = time.monotonic()
        self._last_hb = 0.0
        self._last_status = 0.0
        self._last_nvf_t = -1.0
        self._wall0 = time.monotonic()
        self._status_tty = sys.stderr.isatty()
        # latency compensation (rate output): the predictor, the round trips measured
        c = mission.controller
        mode = getattr(mission, "latency_compensation", "off")
        self.latency_mode = mode if c.output == "rate" else "off"
        self.predictor = (LatencyPredictor(c.g_m_s2, rate_tau_s=c.tau_ff_s)
                          if self.latency_mode != "off" else None)
        self.rtt_s: list[float] = []  # every round trip measured (TIMESYNC)
        self._ts_out: deque[int] = deque(maxlen=20)  # outstanding probe stamps (ns)
        self._last_ts_probe = 0.0
        self._auto_horizon_s = 0.0  # from the round trips, updated as they arrive
        self.horizon_s = 0.0  # the horizon of the last tick

    # ------------------------------------------------------------------ setup
    def _open(self) -> None:
        m = self.mission
        own_sysid = m.link.sysid if m.link.sysid is not None else m.link.target_sysid
        self.link = Link(self.url, own_sysid, m.link.compid,
                         tlog_path=str(self.out / "telemetry.tlog"),
                         signing_key=self.opts.signing_key)
        self.csv = CsvLogWriter(self.out / "flight.csv", (*CSV_COLUMNS, *LINK_COLUMNS))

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
                self.exit_code = self.machine.exit_code
                self.exit_reason = self.machine.exit_reason
                return
            self._maybe_flush()

    def _handle(self, m: Any, t_rx: float) -> bool:
        """Dispatch one message; returns True when it was a state tick."""
        t = m.get_type()
        ls = self.mission.link
        if m.get_srcSystem() != ls.target_sysid:
            return False
        if t == "ODOMETRY":
            st = odometry_to_state(m)
            if st is None:
                self.stats.states_skipped += 1
                return False
            self.stats.states_received += 1
            self._tick(st, t_rx, m.time_usec)
            return True
        if t == "TIMESYNC":
            self._on_timesync(m)
        self.obs.observe(m, self._clock())
        if t == "STATUSTEXT":
            self._event(f"autopilot: {m.text}")
        return False

    def _clock(self) -> float:
        """The machine's clock: the vehicle's state time once it flows, else wall time."""
        if self.state is not None:
            return self.state.t_s + (time.monotonic() - (self.state_rx_wall or 0.0))
        return time.monotonic() - self._wall0

    def _step_machine(self, st: VehicleState | None) -> Step:
        now = st.t_s if st is not None else self._clock()
        state_age = (time.monotonic() - self.state_rx_wall) if self.state_rx_wall else None
        obs = self.obs.build(now, st, state_age)
        step = self.machine.step(obs)
        for action in step.actions:
            self._do(action)
        for ev in step.events:
            self._event(ev)
        return step

    def _tick(self, st: VehicleState, t_rx: float, stamp_us: int) -> None:
        if self.prev_state_t is not None and st.t_s <= self.prev_state_t:
            self.stats.states_skipped += 1
            return
        period = 1.0 / self.mission.rate_hz
        dt = period if self.prev_state_t is None else st.t_s - self.prev_state_t
        if self.prev_state_t is not None and dt > 1.5 * period and self.machine.streaming:
            self.stats.missed_ticks += int(round(dt / period)) - 1
        dt = min(max(dt, 0.1 * period), 4.0 * period)
        self.prev_state_t = st.t_s
        self.state = st
        self.state_rx_wall = time.monotonic()
        if (self.latency_mode == "auto" and not self.opts.lockstep
                and self.state_rx_wall - self._last_ts_probe >= TIMESYNC_PERIOD_S):
            self._probe_rtt()  # only while states flow: a silent link gets nothing but HB
            self._last_ts_probe = self.state_rx_wall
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

    def _control_tick(self, st: VehicleState, dt: float, step: Step, stamp_us: int,
                      t_rx: float) -> None:
        assert self.link is not None
        m = self.mission
        target = (m.link.target_sysid, m.link.target_compid)
        phase = step.reference_phase
        if phase in (None, "idle"):
            cmd: RateCommand | TorqueCommand
            if m.controller.output == "rate":
                cmd = RateCommand(0.0, (0.0, 0.0, 0.0))
            else:
                cmd = TorqueCommand(0.0, (0.0, 0.0, 0.0))
            status = None
        else:
            self.plan = step.plan
            ref = step.plan.update(st.t_s)
            h = self.horizon_s = self._horizon() if self._airborne(phase) else 0.0
            if self.predictor is not None and h > 0.0:
                # evaluate the law at the state the setpoint will meet, one round trip on
                sp = self.predictor.predict(st, h, *self._model_estimates())
                cmd, status = self.ctrl.step(sp, step.plan.update(sp.t_s), dt)
            else:
                cmd, status = self.ctrl.step(st, ref, dt)
            if not _finite_cmd(cmd) or not all(math.isfinite(x) for x in self.ctrl.est):
                self._trip(f"non-finite command {tuple(cmd)} or estimate {self.ctrl.est}")
                cmd = RateCommand(0.0, (0.0, 0.0, 0.0)) if m.controller.output == "rate" \
                    else TorqueCommand(0.0, (0.0, 0.0, 0.0))
        if isinstance(cmd, RateCommand):
            if self.predictor is not None:
                self.predictor.record(st.t_s, cmd.thrust_n, cmd.omega_frd_rad_s)
            u, clipped = self.curve.to_normalized(cmd.thrust_n)
            other_clipped = False  # rates go as computed (the controller clips them itself)
            self.link.send_attitude_target((stamp_us // 1000) & 0xFFFFFFFF, target,
                                           RATES_ONLY_MASK, _Q_IGNORED, cmd.omega_frd_rad_s, u)
        else:
            tmax = m.vehicle.torque_max_nm or (1.0, 1.0, 1.0)
            msg, clipped, other_clipped = actuator_setpoint(self.link.mav, cmd, self.curve,
                                                            tmax, stamp_us, target)
            self.link.send(msg)
        latency_ms = (time.perf_counter() - t_rx) * 1e3
        self.stats.setpoints_sent += 1
        if status is not None:
            self.stats.latencies_ms.append(latency_ms)
            if clipped:
                self.stats.thrust_clips += 1
            if other_clipped:
                self.stats.torque_clips += 1
            self._log(st, ref.pos_ned_m, cmd, status, phase, latency_ms, dt)
            self._named_values(st.t_s, self.last_err_m, status)
        self._status(st, phase, status)

    def _log(self, st: VehicleState, ref_pos: Any, cmd: Any, status: Any, phase: str,
             latency_ms: float, dt: float) -> None:
        row = (*make_row(st, ref_pos, cmd, status, math.nan), _PHASE_CODES.get(phase, -1),
               latency_ms, dt, self.horizon_s * 1e3)
        self.rows.append(row)
        self.last_err_m = row[7]
        if self.csv is not None:
            self.csv.write(row)
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= 0.08:
            if self.csv is not None:
                self.csv.flush()
            if self.link is not None:
                self.link.flush_log()
            self._last_flush = now

    def _named_values(self, t_s: float, err_m: float, status: Any) -> None:
        if t_s - self._last_nvf_t < 0.1:
            return
        self._last_nvf_t = t_s
        assert self.link is not None
        t_ms = int(t_s * 1000) & 0xFFFFFFFF
        self.link.send(self.link.mav.named_value_float_encode(t_ms, b"m_hat", status.m_hat_kg))
        self.link.send(self.link.mav.named_value_float_encode(t_ms, b"z1_norm", err_m))

    def _probe_rtt(self) -> None:
        """TIMESYNC request (tc1 = 0, ts1 = our clock in ns); the answer gives a round trip."""
        assert self.link is not None
        ns = time.monotonic_ns()
        self._ts_out.append(ns)  # the oldest unanswered probe is forgotten
        self.link.send(self.link.mav.timesync_encode(0, ns))

    def _on_timesync(self, m: Any) -> None:
        """An answer to one of our probes (tc1 != 0, ts1 one of our stamps): a round trip,
        and the auto horizon: the 90th percentile of the last RTT_WINDOW round trips (a
        late setpoint hurts more than an early one), once there are 5."""
        if getattr(m, "tc1", 0) == 0 or m.ts1 not in self._ts_out:
            return
        self._ts_out.remove(m.ts1)
        self.rtt_s.append((time.monotonic_ns() - m.ts1) * 1e-9)
        if len(self.rtt_s) >= 5:
            w = sorted(self.rtt_s[-RTT_WINDOW:])
            self._auto_horizon_s = min(w[min(len(w) - 1, int(0.9 * len(w)))], 0.2)

    def _horizon(self) -> float:
        """The prediction horizon: fixed, or auto (measured; 0 in lockstep, where a
        setpoint meets the very state it answers)."""
        if self.latency_mode == "fixed":
            return self.mission.latency_s
        if self.latency_mode == "auto" and not self.opts.lockstep:
            return self._auto_horizon_s
        return 0.0

    def _airborne(self, phase: str | None) -> bool:
        """Whether to predict: the model has no ground, so only in the air (the autopilot's
        EXTENDED_SYS_STATE says IN_AIR; without it, while tracking)."""
        ls = self.obs.landed_state
        if ls is None:
            return phase == "track"
        return ls == mavlink.MAV_LANDED_STATE_IN_AIR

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

    def _do(self, a: Any) -> None:
        """Carry out one action of the state machine on the link."""
        assert self.link is not None
        mav = self.link.mav
        ts, tc = self.mission.link.target_sysid, self.mission.link.target_compid
        if isinstance(a, SendCommandLong):
            command, params = a.command_long()
            p = [float(x) for x in params] + [0.0] * (7 - len(params))
            self.link.send(mav.command_long_encode(ts, tc, command, a.confirmation, *p[:7]))
        elif isinstance(a, SetParam):
            self.link.send(mav.param_set_encode(ts, tc, a.name.encode(), float(a.value),
                                                a.param_type))
        elif isinstance(a, RequestParam):
            self.link.send(mav.param_request_read_encode(ts, tc, a.name.encode(), -1))
        else:
            raise TypeError(f"unknown action {a!r}")

    def _trip(self, why: str) -> None:
        """A safety limit tripped: hand it to the state machine (once) and log it."""
        if self.obs.safety_violation is None:
            self.obs.safety_violation = why
            self.safety_trips.append((self.state.t_s if self.state else 0.0, why))
            self._event(f"SAFETY: {why}")

    def _event(self, text: str) -> None:
        t = self.state.t_s if self.state is not None else 0.0
        self.events.append((round(t, 3), text))
        if self.opts.status_line:
            if self._status_tty:
                sys.stderr.write("\r\033[K")
            print(f"offboard: [{t:7.2f} s] {text}", file=sys.stderr, flush=True)

    def _status(self, st: VehicleState, phase: str | None, status: Any) -> None:
        if not self.opts.status_line:
            return
        now = time.monotonic()
        if now - self._last_status < (0.1 if self._status_tty else 1.0):
            return
        dt_wall = now - self._last_status if self._last_status else 1.0
        self._last_status = now
        assert self.link is not None
        lc = self.link.counters
        rx = lc["rx_msgs"] - getattr(self, "_rx_prev", 0)
        tx = lc["tx_msgs"] - getattr(self, "_tx_prev", 0)
        self._rx_prev, self._tx_prev = lc["rx_msgs"], lc["tx_msgs"]
        if status is not None:
            err = self.last_err_m
            bound = status.thrust_bound_rigorous_n
            line = (f"t {st.t_s:7.2f} s  {self.machine.phase_name:9s} |z1| {err:6.3f} m  "
                    f"m_hat {status.m_hat_kg:5.3f} kg  T/Tb {status.thrust_n / bound:4.2f}  "
                    f"rx {rx / dt_wall:5.0f}/s tx {tx / dt_wall:5.0f}/s")
            if self.horizon_s > 0.0:
                line += f"  predict {self.horizon_s * 1e3:3.0f} ms"
        else:
            line = (f"t {st.t_s:7.2f} s  {self.machine.phase_name:9s} "
                    f"rx {rx / dt_wall:5.0f}/s tx {tx / dt_wall:5.0f}/s")
        if self._status_tty:
            sys.stderr.write("\r" + line + "\033[K")
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    # ------------------------------------------------------------------ finish
    def _finish(self) -> None:
        if self._status_tty and self.opts.status_line:
            sys.stderr.write("\n")
        try:
            summary = self.summary()
        except Exception as exc:
            summary = {"exit_reason": self.exit_reason, "summary_error": repr(exc)}
        write_json(self.out / "summary.json", summary)
        if self.csv is not None:
            self.csv.close()
        if self.link is not None:
            self.link.close()

    def summary(self) -> dict[str, Any]:
        """The flight summary plus link statistics."""
        m = self.mission
        if (self.plan is not None and math.isfinite(self.plan.t0_s)
                and math.isfinite(self.plan.t_end_s)):
            bp, br = thrust_bounds(m.controller, self.plan, self.plan.t0_s, self.plan.t_end_s)
        else:
            bp = br = math.nan
        s: dict[str, Any] = {"exit_reason": self.exit_reason}
        if self.rows:
            rec = FlightRecord(columns_from_rows((*CSV_COLUMNS, *LINK_COLUMNS), self.rows))
            s.update(summarize(rec, m.duration_s, m.rate_hz, m.controller.output, bp, br,
                               self.stats.thrust_clips, self.exit_reason))
            s.update(self._track_stats(rec))
        lat = sorted(self.stats.latencies_ms)
        rtt = sorted(self.rtt_s)
        horizons = sorted(r[-1] for r in self.rows)  # flight.csv's horizon_ms
        s.update({
            "exit_reason": self.exit_reason,
            "exit_code": self.exit_code,
            "url": self.url,
            "autopilot": self.machine.autopilot_name,
            "autopilot_version": (list(self.machine.autopilot_version)
                                  if self.machine.autopilot_version else None),
            "tick_latency_p50_ms": _pct(lat, 0.50),
            "tick_latency_p99_ms": _pct(lat, 0.99),
            "tick_latency_max_ms": lat[-1] if lat else None,
            "missed_ticks": self.stats.missed_ticks,
            "setpoints_sent": self.stats.setpoints_sent,
            "states_received": self.stats.states_received,
            "states_skipped": self.stats.states_skipped,
            "tokens_sent": self.stats.tokens_sent,
            "thrust_clips": self.stats.thrust_clips,
            "torque_clips": self.stats.torque_clips,
            "latency_compensation": self.latency_mode,
            "rtt_samples": len(rtt),
            "rtt_p50_ms": _ms(_pct(rtt, 0.50)),
            "rtt_p90_ms": _ms(_pct(rtt, 0.90)),
            "horizon_p50_ms": _pct(horizons, 0.50),
            "horizon_max_ms": horizons[-1] if horizons else None,
            "link_counters": dict(self.link.counters) if self.link else {},
            "phases": self.machine.phase_log,
            "preflight": self.machine.preflight.to_dict(),
            "events": self.events,
            "signals": self.signals,
            "safety_trips": self.safety_trips,
        })
        return s

    def _track_stats(self, rec: FlightRecord) -> dict[str, Any]:
        """Error statistics of the tracking phase alone (the last 10 s of it)."""
        c = rec.columns
        code = _PHASE_CODES["track"]
        t = [tt for tt, ph in zip(c["t_s"], c["phase"]) if ph == code]
        e = [ee for ee, ph in zip(c["err_m"], c["phase"]) if ph == code]
        if not t:
            return {}
        tail = [ee for tt, ee in zip(t, e) if tt >= t[-1] - 10.0]
        mh = [mm for mm, ph in zip(c["m_hat_kg"], c["phase"]) if ph == code]
        return {"track_ss_mean_err_m": sum(tail) / len(tail), "track_ss_max_err_m": max(tail),
                "track_max_err_m": max(e), "track_duration_s": t[-1] - t[0],
                "m_hat_final_kg": mh[-1]}


_Q_IGNORED = (1.0, 0.0, 0.0, 0.0)  # the attitude field of a rates-only SET_ATTITUDE_TARGET
_PHASE_CODES = {"hold_start": 0, "takeoff": 1, "track": 2, "descend": 3, "idle": -1}


def _finite_cmd(cmd: Any) -> bool:
    vals = (cmd.thrust_n, *(cmd.omega_frd_rad_s if isinstance(cmd, RateCommand)
                            else cmd.torque_frd_nm))
    return all(math.isfinite(v) for v in vals)


def _ms(x: float | None) -> float | None:
    return None if x is None else round(x * 1e3, 3)


def _pct(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    return xs[min(len(xs) - 1, int(q * len(xs)))]
