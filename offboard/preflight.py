"""The pre-flight check: can this mission be flown as configured? Pure, no I/O.

:func:`check` evaluates the mission's trajectory over ``[0, duration_s]`` and, for
the takeoff and landing transitions around it, the whole reference plan of
:func:`offboard.mission.build_reference_plan`, and refuses the flight (``ok =
False``, one human sentence with the numbers per reason) when:

* the thrust the plan needs (``plan_thrust_need_n``: ``m_max (max |g u3 - a_d| + bbar)``
  over the whole plan, times ``1 + THRUST_MARGIN``) exceeds the vehicle's maximum thrust;
  the rigorous bound (``docs/controller.md``, "Thrust bounds") and (28) are reported
  beside it, and a warning says when the rigorous bound is above the maximum;
* the closed loop linearised at hover and at the plan's most demanding point
  (:func:`offboard.design.apply.stability`: the sample hold, the actuator lag, the rate
  loop, the link latency and the predictor, at each mass bound) is unstable; a delay
  margin below the required one is a warning; ``gains: auto`` that found no design is
  refused with the design's reason;
* ``controller.delta`` is below the sampling limit with margin:
  ``delta < 1.5 * 0.69 g / f_c`` (a sampled loop that holds its command is stable
  only above ``0.69 g / f_c``, and blows up within a second below it);
* the reference itself breaks a safety limit the monitor would trip on in flight:
  speed above ``safety.max_speed_m_s``, the tilt its acceleration needs above
  ``safety.max_tilt_deg``, or the trajectory leaving the geofence.

* the vehicle's maximum thrust is unknown (no ``vehicle.thrust_max_n`` and no plant): the
  thrust command could not be normalised for the autopilot.

The paper's bound (28) is reported next to the rigorous one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from offboard.config import Mission
from offboard.mission.plan import build_reference_plan
from offboard.trajectory import derivative_maxima, from_config, max_gravity_minus_acc
from offboard.types import Vec3

__all__ = ["SAMPLING_MARGIN", "THRUST_MARGIN", "PreflightReport", "check"]

THRUST_MARGIN = 0.2
"""Headroom on the planned thrust for the feedback's transients."""

SAMPLING_MARGIN = 1.5
"""Required ratio ``delta / delta_min`` (``docs/controller.md``, "Sampled controller, actuators
and the rate output": keep a margin of at least 1.5)."""

_SAMPLING_WHY = (
    "a controller sampling at f_c holding its command is stable only for "
    "delta > 0.69 g / f_c; below it the loop blows up within a second"
)


@dataclass(frozen=True)
class PreflightReport:
    """The verdict and the numbers behind it. Accelerations in m/s^2, thrust in N.

    ``traj_*`` / unprefixed numbers cover the trajectory over ``[0, duration_s]``;
    ``plan_*`` cover the whole reference (hold, takeoff, trajectory, landing) from
    ``plan_start_ned_m`` (given, or assumed on the ground below the trajectory's start).
    ``thrust_max_n`` is the plant's when given, else ``vehicle.thrust_max_n``, else None
    (``thrust_max_source`` says which: "plant", "mission" or "unknown").
    """

    ok: bool
    reasons: list[str]
    warnings: list[str]
    mission: str
    output: str
    rate_hz: float
    duration_s: float
    g_m_s2: float
    max_vel_m_s: float
    max_acc_m_s2: float
    max_jerk_m_s3: float
    max_snap_m_s4: float
    gravity_minus_acc_inf_m_s2: float
    gravity_minus_acc_two_m_s2: float
    max_tilt_ref_deg: float
    thrust_bound_paper_n: float
    thrust_bound_rigorous_n: float
    plan_start_ned_m: Vec3
    plan_start_assumed: bool
    plan_duration_s: float
    plan_max_vel_m_s: float
    plan_max_acc_m_s2: float
    plan_gravity_minus_acc_two_m_s2: float
    plan_max_tilt_ref_deg: float
    plan_thrust_bound_rigorous_n: float
    thrust_max_n: float | None
    thrust_max_source: str
    delta_m_s: float
    delta_min_m_s: float
    delta_margin: float
    delta_margin_required: float
    steady_offset_m: float
    plan_thrust_need_n: float = math.nan
    stability: dict[str, Any] | None = None
    design: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict; non-finite floats become None."""

        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            return v

        return {k: clean(v) for k, v in asdict(self).items()}

    def format(self) -> str:
        """A readable multi-line table for the terminal."""
        tmax = self.thrust_max_n
        if tmax is None:
            tmax_s = "unknown"
        else:
            tmax_s = "unlimited" if math.isinf(tmax) else f"{tmax:.4g} N"

        def cmp(v: float, lim: float | None) -> str:
            if lim is None or math.isinf(lim):
                return "-"
            return "ok" if v <= lim else "EXCEEDS"

        need = self.delta_margin_required * self.delta_min_m_s
        rows: list[tuple[str, str, str, str]] = [
            ("max speed (trajectory)", f"{self.max_vel_m_s:.4g} m/s", "", ""),
            ("max acceleration", f"{self.max_acc_m_s2:.4g} m/s^2", "", ""),
            ("max jerk", f"{self.max_jerk_m_s3:.4g} m/s^3", "", ""),
            ("max snap", f"{self.max_snap_m_s4:.4g} m/s^4", "", ""),
            ("max |g u3 - a_d|, inf-norm", f"{self.gravity_minus_acc_inf_m_s2:.4g} m/s^2", "", ""),
            ("max |g u3 - a_d|, 2-norm", f"{self.gravity_minus_acc_two_m_s2:.4g} m/s^2", "", ""),
            ("max tilt needed", f"{self.max_tilt_ref_deg:.3g} deg", "", ""),
            ("thrust bound (28), paper", f"{self.thrust_bound_paper_n:.4g} N", tmax_s,
             cmp(self.thrust_bound_paper_n, tmax)),
            ("thrust bound, rigorous", f"{self.thrust_bound_rigorous_n:.4g} N", tmax_s,
             cmp(self.thrust_bound_rigorous_n, tmax)),
            ("whole plan: max speed", f"{self.plan_max_vel_m_s:.4g} m/s", "", ""),
            ("whole plan: max tilt needed", f"{self.plan_max_tilt_ref_deg:.3g} deg", "", ""),
            ("whole plan: rigorous bound", f"{self.plan_thrust_bound_rigorous_n:.4g} N", tmax_s,
             cmp(self.plan_thrust_bound_rigorous_n, tmax)),
            (f"whole plan: thrust needed (+{THRUST_MARGIN:.0%})",
             f"{self.plan_thrust_need_n:.4g} N", tmax_s, cmp(self.plan_thrust_need_n, tmax)),
            ("sampling: delta", f"{self.delta_m_s:.4g} m/s",
             f">= {self.delta_margin_required:g} x {self.delta_min_m_s:.4g} = {need:.4g}",
             "ok" if self.delta_m_s >= need else "TOO SMALL"),
            ("sampling: delta / delta_min", f"{self.delta_margin:.3g}",
             f">= {self.delta_margin_required:g}", ""),
            ("hover offset (steady error)", f"{self.steady_offset_m:.3g} m", "", ""),
        ]
        w0 = max(len(r[0]) for r in rows)
        w1 = max(len(r[1]) for r in rows)
        w2 = max(len(r[2]) for r in rows)
        start = ", ".join(f"{x:.2f}" for x in self.plan_start_ned_m)
        lines = [
            f"preflight: {self.mission} ({self.output} output at {self.rate_hz:g} Hz, "
            f"{self.duration_s:g} s; plan {self.plan_duration_s:g} s from "
            f"[{start}]{' (assumed)' if self.plan_start_assumed else ''})",
            f"  {'quantity':<{w0}}  {'value':>{w1}}  {'limit':<{w2}}  check",
        ]
        lines += [f"  {a:<{w0}}  {b:>{w1}}  {c:<{w2}}  {d}".rstrip() for a, b, c, d in rows]
        lines.append(f"  maximum thrust from: {self.thrust_max_source}")
        lines += _stability_lines(self.stability, self.design)
        lines.append("verdict: " + ("OK" if self.ok else "REFUSED"))
        lines += [f"  - {r}" for r in self.reasons]
        if self.warnings:
            lines.append("warnings:")
            lines += [f"  - {w}" for w in self.warnings]
        return "\n".join(lines)


def _reference_scan(traj: Any, t0: float, t1: float, g: float, n: int,
                    fence: Any = None) -> tuple[float, float, str | None]:
    """(max tilt the reference needs in deg, time of that max, first geofence breach)."""
    tilt, t_tilt, breach = 0.0, t0, None
    dt = (t1 - t0) / (n - 1)
    for i in range(n):
        t = t0 + i * dt
        r = traj.update(t)
        a = r.acc_ned_m_s2
        ex, ey, ez = -a[0], -a[1], g - a[2]
        th = math.degrees(math.atan2(math.hypot(ex, ey), ez))
        if th > tilt:
            tilt, t_tilt = th, t
        if breach is None and fence is not None:
            why = fence.violation(r.pos_ned_m)
            if why is not None:
                p = r.pos_ned_m
                breach = (f"the trajectory leaves the geofence at t = {t:.2f} s, at "
                          f"[{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}] m ({why})")
    return tilt, t_tilt, breach


def sampling_refusal(p: Any, rate_hz: float) -> str | None:
    """Why ``controller.delta`` is below the sampling limit with margin at ``rate_hz``
    (``delta < SAMPLING_MARGIN x 0.69 g / f_c``), or None. The one place of the rule: the
    check before flight uses the mission's rate, the state machine the rate the autopilot
    actually grants."""
    g = p.g_m_s2
    delta_min = p.sampling_delta_min(rate_hz)
    need = SAMPLING_MARGIN * delta_min
    if p.delta >= need:
        return None
    rate_need = SAMPLING_MARGIN * 0.69 * g / p.delta
    return (f"controller.delta = {p.delta:g} m/s is below the sampling limit with margin "
            f"{SAMPLING_MARGIN:g} x 0.69 g / f_c = {SAMPLING_MARGIN:g} x 0.69 x {g:g} / "
            f"{rate_hz:g} Hz = {need:.4f} m/s (delta_min = {delta_min:.4f}): "
            f"{_SAMPLING_WHY}; raise delta to at least {need:.4f} or the rate to at least "
            f"{rate_need:.0f} Hz")


def check(mission: Mission, plant_thrust_max_n: float | None = None, *,
          start_pos_ned_m: Vec3 | None = None, n_samples: int | None = None) -> PreflightReport:
    """Evaluate ``mission`` before flight; see the module docstring for the rules.

    ``plant_thrust_max_n``: the vehicle's true maximum thrust when known (a simulation);
    it takes precedence over ``vehicle.thrust_max_n``; ``math.inf`` means unlimited.
    ``start_pos_ned_m``: where the vehicle stands, for the takeoff/landing part of the
    plan (default: on the ground, z = 0, below the trajectory's start).
    ``n_samples``: samples over ``[0, duration_s]`` (default: 50 per second, 2000..20000).
    """

    p = mission.controller
    g = p.g_m_s2
    dur = mission.duration_s
    n = n_samples or min(max(2000, int(dur * 50)), 20000)
    traj = from_config(mission.trajectory)
    reasons: list[str] = []
    warnings: list[str] = []
    safety = mission.safety

    dm = derivative_maxima(traj, 0.0, dur, n)
    gm = max_gravity_minus_acc(traj, 0.0, dur, g, n)
    fence = safety.geofence if safety.geofence.kind != "none" else None
    tilt, t_tilt, breach = _reference_scan(traj, 0.0, dur, g, n, fence)
    bound_paper = p.thrust_bound_paper_n(gm["inf_norm"])
    bound_rig = p.thrust_bound_rigorous_n(gm["two_norm"])

    # The whole plan: hold, takeoff transition, trajectory, landing transition.
    assumed = start_pos_ned_m is None
    if start_pos_ned_m is None:
        p0 = traj.update(0.0).pos_ned_m
        start_pos_ned_m = (p0[0], p0[1], 0.0)
    plan = build_reference_plan(mission, start_pos_ned_m, 0.0)
    plan_n = n + int(n * (plan.t_end_s - dur) / dur) + 2
    pdm = derivative_maxima(plan, 0.0, plan.t_end_s, plan_n)
    pgm = max_gravity_minus_acc(plan, 0.0, plan.t_end_s, g, plan_n)
    ptilt, _, pbreach = _reference_scan(plan, 0.0, plan.t_end_s, g, plan_n,
                                              None if assumed else fence)
    plan_bound_rig = p.thrust_bound_rigorous_n(pgm["two_norm"])

    # Maximum thrust of the vehicle.
    if plant_thrust_max_n is not None:
        tmax: float | None = float(plant_thrust_max_n)
        source = "plant"
        mt = mission.vehicle.thrust_max_n
        if mt is not None and mt != tmax:
            warnings.append(
                f"vehicle.thrust_max_n = {mt:g} N differs from the plant's maximum thrust "
                f"{tmax:g} N; the check uses the plant's, but the thrust command is "
                f"normalized with the mission's")
    elif mission.vehicle.thrust_max_n is not None:
        tmax, source = mission.vehicle.thrust_max_n, "mission"
    elif getattr(mission.vehicle, "thrust_calibration", "none") == "hover":
        tmax, source = None, "the autopilot's hover throttle, at connection"
        warnings.append(
            "vehicle.thrust_calibration: hover: vehicle.thrust_max_n comes from the "
            "autopilot's hover throttle when it connects (offboard check --connect shows it); "
            "the thrust checks run then")
    else:
        tmax, source = None, "unknown"
        reasons.append(
            f"vehicle.thrust_max_n is not set: the thrust command cannot be normalized to "
            f"the autopilot's 0..1 (it would go out as full throttle) and the rigorous "
            f"thrust bound {bound_rig:.3g} N cannot be checked against the vehicle; set it "
            f"(offline, `offboard simulate` and `check --plant` use the plant's)")

    need = p.m_max_kg * (max(gm["two_norm"], pgm["two_norm"]) + mission.vehicle.bbar_m_s2) \
        * (1.0 + THRUST_MARGIN)
    if tmax is not None:
        if need > tmax:
            reasons.append(
                f"the plan needs up to {need:.3f} N of thrust (m_max_kg = {p.m_max_kg:g} x "
                f"(max |g u3 - a_d| = {max(gm['two_norm'], pgm['two_norm']):.3f} + bbar = "
                f"{mission.vehicle.bbar_m_s2:g} m/s^2) x {1 + THRUST_MARGIN:g}), above the "
                f"vehicle's maximum thrust {tmax:.3f} N ({source}); the paper's (28) is "
                f"{bound_paper:.3f} N and the rigorous bound {bound_rig:.3f} N"
                + (f"; the takeoff and landing transitions need the most: lengthen "
                   f"takeoff.duration_s = {mission.takeoff.duration_s:g} s or "
                   f"landing.duration_s = {mission.landing.duration_s:g} s"
                   if pgm["two_norm"] > gm["two_norm"] + 1e-9 else ""))
        elif max(bound_rig, plan_bound_rig) > tmax:
            warnings.append(
                f"the rigorous thrust bound {max(bound_rig, plan_bound_rig):.3f} N exceeds the "
                f"vehicle's maximum thrust {tmax:.3f} N ({source}) (the plan needs "
                f"{need:.3f} N with margin; (28) is {bound_paper:.3f} N): a worst-case "
                f"transient could ask for more than the motors give")

    delta_min = p.sampling_delta_min(mission.rate_hz)
    why = sampling_refusal(p, mission.rate_hz)
    if why is not None:
        reasons.append(why)

    for what, v in (("trajectory", dm["max_vel_m_s"]), ("takeoff/landing", pdm["max_vel_m_s"])):
        if v > safety.max_speed_m_s:
            reasons.append(f"the {what} reference reaches {v:.2f} m/s, above "
                           f"safety.max_speed_m_s = {safety.max_speed_m_s:g}: the safety "
                           f"monitor would stop the flight")
            break
    if tilt > safety.max_tilt_deg:
        reasons.append(f"the trajectory needs a tilt of {tilt:.1f} deg at t = {t_tilt:.2f} s, "
                       f"above safety.max_tilt_deg = {safety.max_tilt_deg:g}")
    elif ptilt > safety.max_tilt_deg:
        reasons.append(f"the takeoff/landing transitions need a tilt of {ptilt:.1f} deg, "
                       f"above safety.max_tilt_deg = {safety.max_tilt_deg:g}")
    if breach is not None:
        reasons.append(breach)
    elif pbreach is not None:
        reasons.append("the takeoff/landing part of the plan: " + pbreach.replace(
            "the trajectory leaves", "leaves"))

    stab, design = _stability_verdict(mission, reasons, warnings)

    return PreflightReport(
        ok=not reasons, reasons=reasons, warnings=warnings, mission=mission.name,
        output=p.output, rate_hz=mission.rate_hz, duration_s=dur, g_m_s2=g,
        max_vel_m_s=dm["max_vel_m_s"], max_acc_m_s2=dm["max_acc_m_s2"],
        max_jerk_m_s3=dm["max_jerk_m_s3"], max_snap_m_s4=dm["max_snap_m_s4"],
        gravity_minus_acc_inf_m_s2=gm["inf_norm"], gravity_minus_acc_two_m_s2=gm["two_norm"],
        max_tilt_ref_deg=tilt, thrust_bound_paper_n=bound_paper,
        thrust_bound_rigorous_n=bound_rig, plan_start_ned_m=tuple(start_pos_ned_m),  # type: ignore[arg-type]
        plan_start_assumed=assumed, plan_duration_s=plan.t_end_s,
        plan_max_vel_m_s=pdm["max_vel_m_s"], plan_max_acc_m_s2=pdm["max_acc_m_s2"],
        plan_gravity_minus_acc_two_m_s2=pgm["two_norm"], plan_max_tilt_ref_deg=ptilt,
        plan_thrust_bound_rigorous_n=plan_bound_rig, thrust_max_n=tmax,
        thrust_max_source=source, delta_m_s=p.delta, delta_min_m_s=delta_min,
        delta_margin=p.delta / delta_min, delta_margin_required=SAMPLING_MARGIN,
        steady_offset_m=p.steady_offset_m(), plan_thrust_need_n=need, stability=stab,
        design=design,
    )


def _stability_verdict(mission: Mission, reasons: list[str], warnings: list[str]
                       ) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The linearised loop's verdict (and the design's, for ``gains: auto``)."""
    from offboard.design.apply import stability

    d = getattr(mission, "design", None)
    design = d.summary() if d is not None else None
    own_law = getattr(mission, "controller_kind", "backstepping") in ("backstepping",
                                                                       "nonadaptive")
    if d is not None and d.params is None and own_law:
        reasons.append(f"gains: auto found no stable design: {d.why}")
        return None, design
    st = stability(mission)
    if not st.checked:
        warnings.append(f"the closed loop's stability was not checked: {st.why_not}")
        return st.to_dict(), design
    bad = [c for c in st.corners if not c["stable"]]
    if bad:
        c = max(bad, key=lambda c: c["rho"])
        reasons.append(
            f"the closed loop linearised at mass {c['mass_kg']:g} kg, reference acceleration "
            f"{_vec(c['acc_ned_m_s2'])} m/s^2 is unstable (spectral radius {c['rho']:.4f} > 1 "
            f"per tick at {mission.rate_hz:g} Hz; {len(bad)} of {len(st.corners)} corners): "
            f"the actuator lag, the rate loop and the latency leave delta = "
            f"{mission.controller.delta:g} m/s too small (gains: auto designs one)")
    elif st.thin:
        warnings.append(
            f"thin stability margin: the loop takes {st.worst_delay_margin_s * 1e3:.1f} ms of "
            f"extra delay before it goes unstable, below the {st.required_margin_s * 1e3:.1f} "
            f"ms required")
    return st.to_dict(), design


def _vec(v: Any) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def _stability_lines(st: dict[str, Any] | None, design: dict[str, Any] | None) -> list[str]:
    out = []
    if design is not None and design.get("delta") is not None:
        keys = ("k1", "k2", "k3", "zeta", "sigma_max", "delta", "gamma1", "gamma2", "lambda1",
                "lambda2", "tau_ff_s", "rate_clip_rad_s")
        out.append("  gains: auto -> " + ", ".join(
            f"{k} {design[k]:.4g}" if isinstance(design[k], float)
            else f"{k} {_vec(design[k])}" if isinstance(design[k], list) else f"{k} {design[k]}"
            for k in keys))
        out.append(f"    attitude bandwidth {design['w_att_rad_s']:.3g} rad/s, position "
                   f"{design['w_pos_rad_s']:.3g} rad/s, inner lags {design['tau_in_s'] * 1e3:.0f}"
                   f" ms, mass estimate time constant {design['mass_tau_s']:.3g} s")
    if st is None:
        return out
    if not st["checked"]:
        out.append(f"  stability: not checked ({st['why_not']})")
        return out
    dm = st["worst_delay_margin_s"]
    out.append(f"  stability (linearised, {len(st['corners'])} corners): worst spectral radius "
               f"{st['worst_rho']:.5f}, delay margin "
               f"{'-' if dm is None else f'{dm * 1e3:.1f} ms'} (required "
               f"{st['required_margin_s'] * 1e3:.1f} ms): "
               f"{'UNSTABLE' if not st['stable'] else ('THIN' if st['thin'] else 'ok')}")
    return out
