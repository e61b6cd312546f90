"""The take-off's mass ramp (``docs/takeoff.md``): a vehicle heavier than the estimate lets
the law lift.

While the vehicle sits on the ground under a takeoff reference well above it (the state
machine's ``Step.mass_ramp``), ``m_hat`` ramps up, sweeping the mission's mass range in
``takeoff.mass_ramp_s``; at lift-off (``Step.lifted_off``) it takes the thrust that lifted
the vehicle, ``T / g`` (a little high: the vehicle is already climbing), and the law's
adaptation (16) goes on from there. Pure: no clock, no I/O.
"""

from __future__ import annotations

from typing import Any

from offboard.control.base import Controller
from offboard.mission.fsm import REANCHOR_LEAD_M
from offboard.mission.step import Step


class MassRamp:
    """Applies the ramp to a controller, tick by tick; returns what to log."""

    def __init__(self, mission: Any) -> None:
        c = mission.controller
        self.ramp_s: float = mission.takeoff.mass_ramp_s
        self.rate_kg_s = (c.m_max_kg - c.m_min_kg) / self.ramp_s if self.ramp_s > 0 else 0.0
        self.g_m_s2: float = c.g_m_s2
        self.m_min_kg: float = c.m_min_kg
        self.m_max_kg: float = c.m_max_kg
        self.started_at_kg: float | None = None  # m_hat when the ramp began
        self.last_thrust_n: float | None = None  # the last command's (the runner sets it)

    def apply(self, step: Step, dt_s: float, ctrl: Controller) -> str:
        """Raise ``ctrl``'s mass for this step; the event text, or ``""``."""
        if self.rate_kg_s <= 0.0 or not (step.mass_ramp or step.lifted_off):
            return ""
        m_hat_kg = 1.0 / ctrl.est[0] if ctrl.est[0] > 0.0 else self.m_max_kg
        m_hat_kg = min(max(m_hat_kg, self.m_min_kg), self.m_max_kg)
        if step.mass_ramp:
            ctrl.raise_mass(m_hat_kg + dt_s * self.rate_kg_s)
            if self.started_at_kg is None:
                self.started_at_kg = m_hat_kg
                return (f"still on the ground {REANCHOR_LEAD_M:g} m under the takeoff "
                        f"reference: ramping the mass estimate up from {m_hat_kg:.4g} kg")
            return ""
        if step.lifted_off and self.started_at_kg is not None and self.last_thrust_n:
            t = self.last_thrust_n
            ctrl.raise_mass(t / self.g_m_s2)
            m_new = 1.0 / ctrl.est[0] if ctrl.est[0] > 0.0 else float("nan")
            return (f"lifted off at {t:.4g} N: mass estimate {m_new:.4g} kg (from "
                    f"{self.started_at_kg:.4g} kg before the ramp)")
        return ""
