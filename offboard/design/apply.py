"""Where the design meets a mission: ``gains: auto`` at load, the stability check before
flight. Pure: no clock, no I/O."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from offboard.control.backstepping import ControllerParams
from offboard.design.gains import (
    Design,
    InnerLoop,
    design,
    loop_models,
    required_margin_s,
)
from offboard.design.linear import delay_margin_s, linearize
from offboard.types import Vec3

__all__ = [
    "StabilityReport",
    "design_for",
    "inner_loop",
    "plan_peak_acc",
    "prepare_auto",
    "stability",
]


def prepare_auto(c: dict[str, Any], m_nominal_kg: float, m_max_kg: float) -> dict[str, Any]:
    """The controller section with what ``gains: auto`` sets before the design: the mass
    estimate starts at the nominal mass, the projection layer is 3 % of ``1 / m_max``."""
    c = dict(c)
    c["initial"] = dict(c["initial"], m_hat_kg=m_nominal_kg, b_hat_m_s2=(0.0, 0.0, 0.0))
    c["projection"] = dict(c["projection"], eps_delta=0.03 / m_max_kg)
    return c


def inner_loop(vehicle: Any, latency_s: float, rate_hz: float, output: str,
               predictor_horizon_s: float = 0.0) -> InnerLoop | str:
    """The inner chain from the vehicle section, or why it is not known."""
    if vehicle.actuator_tau_s is None:
        return "vehicle.actuator_tau_s is not set (the motors' time constant; 0 for ideal)"
    pid: tuple[float, float, float]
    if vehicle.rate_loop_pid is not None:
        pid = tuple(vehicle.rate_loop_pid)
        if pid[0] <= 0.0:
            return "vehicle.rate_loop_pid[0] (kp) must be > 0"
    elif vehicle.rate_loop_tau_s is not None:
        pid = (1.0 / vehicle.rate_loop_tau_s, 0.0, 0.0)
    elif output == "rate":
        return ("neither vehicle.rate_loop_pid nor vehicle.rate_loop_tau_s is set (the "
                "autopilot's rate loop, needed for rate output)")
    else:
        pid = (200.0, 0.0, 0.0)  # unused in torque output
    return InnerLoop(rate_hz=rate_hz, actuator_tau_s=vehicle.actuator_tau_s, rate_pid=pid,
                     latency_s=latency_s, predictor_horizon_s=predictor_horizon_s)


def plan_peak_acc(traj: Any, t0_s: float, t1_s: float, g: float, n: int = 2000) -> Vec3:
    """The reference acceleration where the reference needs the largest tilt."""
    best, acc = -1.0, (0.0, 0.0, 0.0)
    for i in range(n):
        a = traj.update(t0_s + (t1_s - t0_s) * i / (n - 1)).acc_ned_m_s2
        tilt = math.atan2(math.hypot(a[0], a[1]), g - a[2])
        if tilt > best:
            best, acc = tilt, a
    return acc


def plan_speed(traj: Any, t0_s: float, t1_s: float, n: int = 2000) -> float:
    """The reference's largest speed over ``[t0_s, t1_s]``."""
    return max(math.hypot(*traj.update(t0_s + (t1_s - t0_s) * i / (n - 1)).vel_ned_m_s)
               for i in range(n))


def predictor_horizon(compensation: str, fixed_s: float, link_latency_s: float) -> float:
    """The latency predictor's horizon the loop will run with (0: none)."""
    if compensation == "fixed":
        return fixed_s
    if compensation == "auto":
        return link_latency_s
    return 0.0


def design_for(params: ControllerParams, vehicle: Any, *, link_latency_s: float,
               rate_hz: float, traj: Any, duration_s: float, max_rate_rad_s: float,
               adaptation: dict[str, Any], horizon_s: float) -> Design | str:
    """``gains: auto`` for one mission (or why it cannot run)."""
    inner = inner_loop(vehicle, link_latency_s, rate_hz, params.output, horizon_s)
    if isinstance(inner, str):
        return inner
    return design(
        params, inner, m_min_kg=vehicle.m_min_kg, m_max_kg=vehicle.m_max_kg,
        m_nominal_kg=vehicle.m_nominal_kg, bbar_m_s2=vehicle.bbar_m_s2,
        j_nominal_kg_m2=vehicle.j_nominal_kg_m2,
        acc_peak_ned_m_s2=plan_peak_acc(traj, 0.0, duration_s, params.g_m_s2),
        max_rate_rad_s=max_rate_rad_s, mass_tau_s=adaptation.get("mass_tau_s"),
        disturbance_tau_s=adaptation.get("disturbance_tau_s"),
        drag_max_1_s=vehicle.drag_max_1_s, speed_m_s=plan_speed(traj, 0.0, duration_s))


@dataclass(frozen=True)
class StabilityReport:
    """The linearised closed loop at each corner, and the verdict."""

    checked: bool
    why_not: str = ""
    corners: list[dict[str, Any]] = field(default_factory=list)
    worst_rho: float = math.nan
    worst_delay_margin_s: float = math.nan
    required_margin_s: float = math.nan
    stable: bool = True
    thin: bool = False

    def to_dict(self) -> dict[str, Any]:
        def clean(v: Any) -> Any:
            return None if isinstance(v, float) and not math.isfinite(v) else v
        return {"checked": self.checked, "why_not": self.why_not, "corners": self.corners,
                "worst_rho": clean(self.worst_rho),
                "worst_delay_margin_s": clean(self.worst_delay_margin_s),
                "required_margin_s": clean(self.required_margin_s), "stable": self.stable,
                "thin": self.thin}


def stability(mission: Any) -> StabilityReport:
    """Linearise ``mission``'s loop at hover and at the plan's peak acceleration, each mass
    bound (and inertia bound, torque output); the delay margin of each corner."""
    from offboard.trajectory import from_config

    p: ControllerParams = mission.controller
    if getattr(mission, "controller_kind", "backstepping") not in ("backstepping",
                                                                    "nonadaptive"):
        return StabilityReport(False, f"controller.kind {mission.controller_kind}: the "
                                      f"linearised check covers the paper's law only")
    v = mission.vehicle
    link_lat = getattr(mission.link, "latency_s", 0.0)
    h = predictor_horizon(mission.latency_compensation, mission.latency_s, link_lat) \
        if p.output == "rate" else 0.0
    inner = inner_loop(v, link_lat, mission.rate_hz, p.output, h)
    if isinstance(inner, str):
        return StabilityReport(False, inner)
    traj = from_config(mission.trajectory)
    acc = plan_peak_acc(traj, 0.0, mission.duration_s, p.g_m_s2)
    need = required_margin_s(inner, p.output)
    corners = []
    worst_rho, worst_dm = 0.0, math.inf
    for lm in loop_models(p, inner, (v.m_min_kg, v.m_max_kg), v.j_nominal_kg_m2, acc,
                          p.g_m_s2):
        lin = linearize(p, lm)
        dm = delay_margin_s(p, lm, max_extra_s=max(4.0 * need, 0.05)) if lin.stable else 0.0
        # a delay can stabilise a lightly damped loop: a margin counts only where the
        # loop is stable at no extra delay too (delay_margin_s starts there)
        corners.append({"mass_kg": lm.mass_kg, "j_kg_m2": list(lm.j_kg_m2),
                        "acc_ned_m_s2": list(lm.acc_ned_m_s2),
                        "actuator_tau_s": lm.actuator_tau_s, "rate_kp": lm.rate_kp,
                        "rho": lin.rho,
                        "neutral": lin.neutral, "stable": lin.stable,
                        "delay_margin_s": dm})
        worst_rho = max(worst_rho, lin.rho)
        worst_dm = min(worst_dm, dm)
    stable = all(c["stable"] for c in corners)
    tol = max(0.25 / mission.rate_hz, 0.001)  # delay_margin_s's bisection tolerance
    return StabilityReport(True, "", corners, worst_rho, worst_dm, need, stable,
                           stable and worst_dm < need - tol)


def with_design(params: ControllerParams, d: Design) -> ControllerParams:
    """The designed parameters (``params`` itself when the design failed)."""
    return d.params if d.params is not None else replace(params)


def auto_params(params: ControllerParams, vehicle: Any, d: dict[str, Any], traj_cfg: Any,
                file: str) -> tuple[ControllerParams, Design]:
    """``gains: auto`` at load: the designed parameters and the design (its ``params`` None
    when no candidate passes: then the pre-flight check refuses with ``why``)."""
    from offboard.config.schema import ConfigError
    from offboard.trajectory import from_config

    c = d["controller"]
    ro = c["rate_output"]
    link_lat = d["link"]["latency_s"]
    h = predictor_horizon(ro["latency_compensation"], ro["latency_s"], link_lat) \
        if params.output == "rate" else 0.0
    res = design_for(params, vehicle, link_latency_s=link_lat, rate_hz=c["rate_hz"],
                     traj=from_config(traj_cfg), duration_s=d["duration_s"],
                     max_rate_rad_s=d["safety"]["max_rate_rad_s"],
                     adaptation=c["adaptation"], horizon_s=h)
    if isinstance(res, str):
        raise ConfigError(file, "controller.gains", "auto", f"needs the vehicle's inner loop: "
                                                             f"{res}")
    return with_design(params, res), res
