"""Reading the autopilot's parameters by name, and what the flight takes from them. Pure.

:class:`ParamReader` asks for a list of names with PARAM_REQUEST_READ (``param_index``
-1) and collects the PARAM_VALUE answers; a PARAM_ERROR (PX4 ``MavlinkParametersManager``
and ArduPilot ``GCS_MAVLINK::send_param_error`` send MAV_PARAM_ERROR_DOES_NOT_EXIST for an
unknown name) ends a name at once. Each unanswered name is asked again, ``tries`` times in
all, ``interval_s`` apart, at most ``burst`` requests per call (ArduPilot queues 20), on
the caller's one monotonic clock; then the reader is done, with what it has.

:func:`calibrated` is the mission with the hover-derived maximum thrust in place, when
the mission asks for it (``vehicle.thrust_calibration: hover``); :func:`param_events` the
lines the flight log gets. Used by the state machine (DETECT, before any command but the
AUTOPILOT_VERSION request) and by ``offboard check --connect``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from offboard.autopilot_params import AutopilotFacts
from offboard.mission.actions import Action, RequestParam
from offboard.thrustcurve import ThrustCurve

__all__ = ["ParamReader", "calibrated", "param_events"]


class ParamReader:
    """Reads ``names``; ``update`` once per loop iteration until it returns True."""

    def __init__(self, names: tuple[str, ...], tries: int = 3, interval_s: float = 0.5,
                 burst: int = 8) -> None:
        self.names = tuple(dict.fromkeys(names))
        self.tries, self.interval_s, self.burst = max(1, tries), interval_s, max(1, burst)
        self.values: dict[str, float] = {}
        self.errors: dict[str, int] = {}
        self._sent: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self.requests = 0  # PARAM_REQUEST_READs sent in all

    @property
    def missing(self) -> tuple[str, ...]:
        """The names without a value (no answer, or a PARAM_ERROR)."""
        return tuple(n for n in self.names if n not in self.values)

    def _open(self, n: str) -> bool:
        return n not in self.values and n not in self.errors

    def update(self, now_s: float, values: Mapping[str, float], errors: Mapping[str, int],
               out: list[Action]) -> bool:
        """Take the answers since the last call, ask again what is due (appended to
        ``out``); True once every name is answered or has had its tries."""
        for n, v in values.items():
            if n in self._sent and math.isfinite(v):
                self.values[n] = float(v)
        for n, e in errors.items():
            if n in self._sent and n not in self.values:
                self.errors[n] = int(e)
        room = self.burst
        waiting = False
        for n in self.names:
            if not self._open(n):
                continue
            sent = self._sent.get(n, 0)
            due = now_s - self._last.get(n, -math.inf) >= self.interval_s
            if sent >= self.tries:
                waiting = waiting or not due  # the last try's answer may still come
                continue
            waiting = True
            if due and room > 0:
                out.append(RequestParam(n))
                self._sent[n] = sent + 1
                self._last[n] = now_s
                self.requests += 1
                room -= 1
        return not waiting


def calibrated(mission: Any, facts: AutopilotFacts) -> Any | None:
    """``mission`` with ``vehicle.thrust_max_n`` (and the thrust curve on it) replaced by
    the hover-derived ``facts.thrust_max_n``, or None when it does not calibrate."""
    if not facts.calibrated or facts.thrust_max_n is None:
        return None
    v = mission.vehicle
    t = round(facts.thrust_max_n, 4)
    curve = ThrustCurve(t, v.thrust_curve_kind, v.thrust_curve_quad_a)
    vehicle = replace(v, thrust_max_n=t, thrust_curve=curve)
    return replace(mission, vehicle=vehicle, thrust_max_n=t, thrust_curve=curve)


def param_events(facts: AutopilotFacts) -> list[str]:
    """What the flight log says of the parameters read."""
    tm = "unknown" if facts.thrust_max_n is None else f"{facts.thrust_max_n:.4g} N"
    tau = "unknown" if facts.rate_loop_tau_s is None else f"{facts.rate_loop_tau_s:.4f} s"
    ev = [f"autopilot parameters: {len(facts.params)} read"
          + (f" ({', '.join(facts.missing)} not there)" if facts.missing else "")
          + f"; thrust_max_n from the hover throttle {tm}"
          + (" (used)" if facts.calibrated else "") + f"; rate_loop_tau_s {tau}",
          f"failsafe: {facts.failsafe.summary}"]
    ev += [f"autopilot warning: {w}" for w in facts.warnings]
    return ev
