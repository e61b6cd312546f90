"""What the autopilot's parameters say about flying it from a companion. Pure, no I/O.

:func:`derive` takes the parameters read by name at connection (name -> value, already
decoded: PX4's integers bytewise, ArduPilot's cast), the dialect, the autopilot's version
and what the mission knows of the vehicle (:class:`VehicleHint`), and returns the
:class:`AutopilotFacts`:

* ``thrust_max_n``: the collective thrust at normalized thrust 1.0, from the hover throttle
  (PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER): ``m_hover g = T_max f(hover)``, with
  ``f`` the mission's thrust curve (linear: ``T_max = m g / hover``). Both autopilots
  linearize their thrust before the motors (PX4 THR_MDL_FAC, ArduCopter MOT_THST_EXPO), and
  both hover throttles live in that linear thrust (``docs/autopilot-params.md``).
* ``rate_loop_tau_s``: the first-order equivalent (the mean delay) of the autopilot's rate
  path from a companion body rate to the vehicle's rate, without the motors' lag.
* the failsafe when the companion stops sending (``last_setpoint_s``, ``failsafe``), and
  ``warnings`` / ``refusals`` (a refusal: the autopilot would keep flying the last
  setpoint, i.e. "nothing happens", for longer than :data:`LAST_SETPOINT_MAX_S`).

The formulas and the source functions they come from are in ``docs/autopilot-params.md``;
the failsafe rules are in :mod:`offboard.autopilot_failsafe`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from offboard.autopilot_failsafe import Failsafe, failsafe_of
from offboard.types import Vec3

__all__ = ["ARDUCOPTER_PARAMS", "PX4_PARAMS", "AutopilotFacts", "VehicleHint", "derive",
           "names_to_read"]

PX4_PARAMS: tuple[str, ...] = (
    "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_ROLLRATE_FF", "MC_ROLLRATE_K",
    "MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D", "MC_PITCHRATE_FF", "MC_PITCHRATE_K",
    "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX",
    "MPC_THR_HOVER", "MPC_USE_HTE", "THR_MDL_FAC",
    "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_OBL_ACT", "COM_RCL_EXCEPT", "NAV_RCL_ACT",
)
"""PX4's parameters read at connection (COM_OBL_ACT exists before 1.14 only, MPC_USE_HTE
before 1.17)."""

ARDUCOPTER_PARAMS: tuple[str, ...] = (
    *(f"ATC_RAT_{ax}_{k}" for ax in ("RLL", "PIT")
      for k in ("P", "I", "D", "FF", "FLTD", "FLTT", "FLTE")),
    "ATC_ACC_R_MAX", "ATC_ACC_P_MAX", "ATC_INPUT_TC", "ATC_ANGLE_BOOST", "ATC_RATE_FF_ENAB",
    "ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ACRO_RP_RATE_TC", "SCHED_LOOP_RATE",
    "MOT_THST_HOVER", "MOT_THST_EXPO", "MOT_SPIN_MIN", "MOT_SPIN_MAX", "MOT_HOVER_LEARN",
    "GUID_TIMEOUT", "GUID_OPTIONS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS",
    "MAV_GCS_SYSID", "MAV_GCS_SYSID_HI", "SYSID_MYGCS",
)
"""ArduCopter's parameters read at connection (MAV_GCS_SYSID* since 4.7, SYSID_MYGCS
before)."""

PX4_HOVER_DEFAULT = 0.5  # mc_pos_control_params.c: MPC_THR_HOVER
AC_HOVER_DEFAULT = 0.35  # AP_MotorsMulticopter.h: AP_MOTORS_THST_HOVER_DEFAULT
AC_LOOP_HZ_DEFAULT = 400.0  # AP_Scheduler.cpp: SCHEDULER_DEFAULT_LOOP_RATE (copter)
AC_ACC_DEFAULT_DEG_S2 = 1800.0  # attitude_command_model: no limit set -> 1800 deg/s^2
AC_METRIC_SINCE = (4, 7, 0)  # ATC_ACC_*_MAX in deg/s^2 (cdeg/s^2 before)


def names_to_read(dialect: str, version: tuple[int, int, int] | None = None
                  ) -> tuple[str, ...]:
    """The parameter names :func:`derive` reads for ``dialect``; with a ``version`` less
    the names that version does not have (PX4 1.14+: COM_OBL_ACT, 1.17+: MPC_USE_HTE;
    ArduCopter 4.7+: SYSID_MYGCS, before: MAV_GCS_SYSID, MAV_GCS_SYSID_HI)."""
    if dialect == "px4":
        drop = (() if version is None else ("COM_OBL_ACT",) if version < (1, 17, 0)
                else ("COM_OBL_ACT", "MPC_USE_HTE"))
        if version is not None and version < (1, 14, 0):
            drop = ()
        return tuple(n for n in PX4_PARAMS if n not in drop)
    if version is None:
        return ARDUCOPTER_PARAMS
    drop = ("SYSID_MYGCS",) if version >= AC_METRIC_SINCE else ("MAV_GCS_SYSID",
                                                                "MAV_GCS_SYSID_HI")
    return tuple(n for n in ARDUCOPTER_PARAMS if n not in drop)


@dataclass(frozen=True)
class VehicleHint:
    """What the mission knows of the vehicle, as :func:`derive` needs it."""

    m_min_kg: float
    m_max_kg: float
    hover_mass_kg: float | None = None  # None: the middle of [m_min_kg, m_max_kg]
    hover_mass_from: str = ""  # where hover_mass_kg comes from (a mission key)
    g_m_s2: float = 9.8  # the controller's: T_max then matches the thrust it commands
    thrust_max_n: float | None = None  # the mission's vehicle.thrust_max_n
    thrust_curve: str = "linear"  # the mission's vehicle.thrust_curve.kind
    thrust_curve_quad_a: float = 1.0
    calibrate: bool = False  # vehicle.thrust_calibration: hover
    j_kg_m2: Vec3 | None = None
    torque_max_nm: Vec3 | None = None  # torque at normalized torque 1 (the mixer's input)
    companion_sysid: int | None = None
    output: str = "rate"  # the controller's output: rate | torque
    rate_clip_rad_s: float | None = None

    @classmethod
    def of_mission(cls, mission: Any, companion_sysid: int | None = None) -> VehicleHint:
        """The hint of a :class:`offboard.config.Mission`."""
        v, c = mission.vehicle, mission.controller
        hover, src = getattr(v, "hover_mass_kg", None), "vehicle.hover_mass_kg"
        if hover is None:
            hover, src = getattr(v, "m_nominal_kg", None), "vehicle.m_nominal_kg"
        sysid = companion_sysid
        if sysid is None:
            sysid = mission.link.sysid if mission.link.sysid is not None \
                else mission.link.target_sysid
        return cls(m_min_kg=v.m_min_kg, m_max_kg=v.m_max_kg, hover_mass_kg=hover,
                   hover_mass_from=src if hover is not None else "",
                   g_m_s2=c.g_m_s2, thrust_max_n=v.thrust_max_n,
                   thrust_curve=v.thrust_curve_kind, thrust_curve_quad_a=v.thrust_curve_quad_a,
                   calibrate=getattr(v, "thrust_calibration", "none") == "hover",
                   j_kg_m2=v.j_nominal_kg_m2, torque_max_nm=v.torque_max_nm,
                   companion_sysid=sysid, output=c.output,
                   rate_clip_rad_s=c.rate_clip_rad_s if c.output == "rate" else None)


@dataclass(frozen=True)
class AutopilotFacts:
    """What :func:`derive` found; ``ok`` is False when there is a refusal."""

    dialect: str
    version: tuple[int, int, int] | None
    params: Mapping[str, float]
    missing: tuple[str, ...]
    hover_throttle: float | None = None
    hover_mass_kg: float | None = None
    thrust_max_n: float | None = None
    thrust_max_range_n: tuple[float, float] | None = None
    thrust_lines: tuple[str, ...] = ()
    rate_loop_tau_s: float | None = None  # roll/pitch, the slower of the two
    rate_loop_tau_axes_s: tuple[float | None, float | None] = (None, None)
    rate_lines: tuple[str, ...] = ()
    failsafe: Failsafe = field(default_factory=lambda: Failsafe("unknown", None, ()))
    warnings: tuple[str, ...] = ()
    refusals: tuple[str, ...] = ()
    calibrated: bool = False  # thrust_max_n replaces the mission's (thrust_calibration)

    @property
    def ok(self) -> bool:
        return not self.refusals

    @property
    def last_setpoint_s(self) -> float | None:
        """How long the autopilot keeps flying the companion's last setpoint."""
        return self.failsafe.last_setpoint_s

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (summary.json ``autopilot_params``)."""
        return {
            "dialect": self.dialect, "version": list(self.version) if self.version else None,
            "params": dict(self.params), "missing": list(self.missing),
            "hover_throttle": self.hover_throttle, "hover_mass_kg": self.hover_mass_kg,
            "thrust_max_n": _r(self.thrust_max_n), "calibrated": self.calibrated,
            "thrust_max_range_n": [_r(x) for x in self.thrust_max_range_n]
            if self.thrust_max_range_n else None,
            "thrust_derivation": list(self.thrust_lines),
            "rate_loop_tau_s": _r(self.rate_loop_tau_s, 5),
            "rate_loop_tau_axes_s": [_r(x, 5) for x in self.rate_loop_tau_axes_s],
            "rate_derivation": list(self.rate_lines),
            "last_setpoint_s": _r(self.last_setpoint_s), "failsafe": self.failsafe.summary,
            "failsafe_derivation": list(self.failsafe.lines),
            "warnings": list(self.warnings), "refusals": list(self.refusals), "ok": self.ok,
        }

    def format(self) -> str:
        """A readable block for the terminal (``offboard check --connect``)."""
        ver = ".".join(str(x) for x in self.version) if self.version else "unknown"
        out = [f"autopilot parameters: {self.dialect} {ver}, {len(self.params)} read"
               + (f", not there: {', '.join(self.missing)}" if self.missing else "")]
        tm = "unknown" if self.thrust_max_n is None else f"{self.thrust_max_n:.4g} N"
        how = " (used: vehicle.thrust_calibration: hover)" if self.calibrated else ""
        out.append(f"  thrust_max_n from the hover throttle: {tm}{how}")
        out += [f"    {x}" for x in self.thrust_lines]
        tau = "unknown" if self.rate_loop_tau_s is None else f"{self.rate_loop_tau_s:.4f} s"
        out.append(f"  rate_loop_tau_s: {tau}")
        out += [f"    {x}" for x in self.rate_lines]
        out.append(f"  when the companion stops: {self.failsafe.summary}")
        out += [f"    {x}" for x in self.failsafe.lines]
        out.append("autopilot verdict: " + ("OK" if self.ok else "REFUSED"))
        out += [f"  - {r}" for r in self.refusals]
        if self.warnings:
            out.append("autopilot warnings:")
            out += [f"  - {w}" for w in self.warnings]
        return "\n".join(out)


def _r(x: float | None, nd: int = 4) -> float | None:
    return None if x is None or not math.isfinite(x) else round(x, nd)


def derive(dialect: str, params: Mapping[str, float], hint: VehicleHint,
           version: tuple[int, int, int] | None = None,
           asked: tuple[str, ...] | None = None) -> AutopilotFacts:
    """The facts of ``params`` (see the module docstring). ``asked``: the names that were
    read (default :func:`names_to_read`); those without an answer are ``missing``."""
    p = {k: float(v) for k, v in params.items() if isinstance(v, (int, float))
         and math.isfinite(float(v))}
    asked = asked if asked is not None else names_to_read(dialect, version)
    missing = tuple(n for n in asked if n not in p)
    warnings: list[str] = []
    refusals: list[str] = []
    hover, m_h, tmax, trange, tlines = _thrust(dialect, p, hint, warnings, refusals)
    axes, rlines = _rate(dialect, p, hint, version, warnings)
    known = [a for a in axes if a is not None]
    fs = failsafe_of(dialect, p, version, hint.companion_sysid, hint.rate_clip_rad_s)
    warnings += fs.warnings
    refusals += fs.refusals
    return AutopilotFacts(
        dialect=dialect, version=version, params=p, missing=missing, hover_throttle=hover,
        hover_mass_kg=m_h, thrust_max_n=tmax, thrust_max_range_n=trange,
        thrust_lines=tuple(tlines), rate_loop_tau_s=max(known) if known else None,
        rate_loop_tau_axes_s=(axes[0], axes[1]), rate_lines=tuple(rlines), failsafe=fs,
        warnings=tuple(warnings), refusals=tuple(refusals),
        calibrated=hint.calibrate and tmax is not None and not refusals)


# ----------------------------------------------------------------------------- thrust
def curve_share(u: float, kind: str, quad_a: float) -> float:
    """The mission's thrust curve at normalized thrust ``u`` as a share of T_max."""
    return u if kind == "linear" else quad_a * u * u + (1.0 - quad_a) * u


def expo_actuator(thrust: float, expo: float, spin_min: float, spin_max: float) -> float:
    """ArduCopter's actuator for a linearized thrust (``Thrust_Linearization::
    thrust_to_actuator`` with lift_max 1): ``spin_min + (spin_max - spin_min) r``, ``r`` the
    root of ``(1 - e) r + e r^2 = thrust``."""
    t = min(max(thrust, 0.0), 1.0)
    r = t if expo == 0.0 else ((expo - 1.0) + math.sqrt((1.0 - expo) ** 2
                                                        + 4.0 * expo * t)) / (2.0 * expo)
    return spin_min + (spin_max - spin_min) * min(max(r, 0.0), 1.0)


def _thrust(dialect: str, p: dict[str, float], hint: VehicleHint, warnings: list[str],
            refusals: list[str]) -> tuple[float | None, float | None, float | None,
                                          tuple[float, float] | None, list[str]]:
    name = "MPC_THR_HOVER" if dialect == "px4" else "MOT_THST_HOVER"
    hover = p.get(name)
    lines: list[str] = []
    why = None
    if hover is None:
        why = f"{name} could not be read"
    elif not 0.0 < hover < 1.0:
        why = f"{name} = {hover:g} is not a hover throttle in (0, 1)"
    if why is not None:
        if hint.calibrate:
            refusals.append(f"vehicle.thrust_calibration: hover needs the hover throttle, "
                            f"but {why}: set vehicle.thrust_max_n instead")
        return hover, None, None, None, [why]
    assert hover is not None
    m_h = hint.hover_mass_kg
    if m_h is None:
        m_h = 0.5 * (hint.m_min_kg + hint.m_max_kg)
        lines.append(f"vehicle.hover_mass_kg not set: the middle of [m_min_kg, m_max_kg] = "
                     f"[{hint.m_min_kg:g}, {hint.m_max_kg:g}] kg, {m_h:g} kg")
    g = hint.g_m_s2
    share = curve_share(hover, hint.thrust_curve, hint.thrust_curve_quad_a)
    tmax = m_h * g / share
    lo, hi = hint.m_min_kg * g / share, hint.m_max_kg * g / share
    f_txt = (f"{hover:g}" if hint.thrust_curve == "linear" else
             f"f({hover:g}) = {share:.4g} (the mission's quadratic curve, a = "
             f"{hint.thrust_curve_quad_a:g})")
    src = f" ({hint.hover_mass_from})" if hint.hover_mass_from else ""
    lines.append(f"m g = T_max f(hover): T_max = {m_h:g} kg{src} x {g:g} m/s^2 / {f_txt} = "
                 f"{tmax:.4g} N (over the mass range {lo:.4g} .. {hi:.4g} N)")
    if dialect == "px4":
        fac = p.get("THR_MDL_FAC", 0.0)
        lines.append(f"{name} = {hover:g} is a collective thrust in PX4's normalized thrust, "
                     f"the same unit as SET_ATTITUDE_TARGET.thrust (THR_MDL_FAC = {fac:g} "
                     f"maps it to the motors)")
        if hover == PX4_HOVER_DEFAULT:
            hte = p.get("MPC_USE_HTE")
            warnings.append(
                f"MPC_THR_HOVER = {hover:g} is PX4's default: it may never have been tuned "
                f"(the hover thrust estimator{'' if hte is None else f', MPC_USE_HTE = {hte:g},'}"
                f" does not write it back), so thrust_max_n from it may be off")
    else:
        e, s0, s1 = (p.get("MOT_THST_EXPO", 0.65), p.get("MOT_SPIN_MIN", 0.15),
                     p.get("MOT_SPIN_MAX", 0.95))
        act = expo_actuator(hover, e, s0, s1)
        lines.append(f"{name} = {hover:g} is in ArduCopter's linearized thrust (learned from "
                     f"the throttle before Thrust_Linearization::thrust_to_actuator), the "
                     f"unit of SET_ATTITUDE_TARGET.thrust with GUID_OPTIONS bit 3")
        lines.append(f"the motors at hover: actuator = SPIN_MIN + (SPIN_MAX - SPIN_MIN) r = "
                     f"{s0:g} + {s1 - s0:g} r = {act:.4f}, r from (1 - e) r + e r^2 = "
                     f"{hover:g} with MOT_THST_EXPO e = {e:g}; T_max is the thrust at "
                     f"SPIN_MAX = {s1:g} if the motors follow that curve")
        lines.append("the unit is sea-level thrust: the motor output divides by the air "
                     "density ratio (Thrust_Linearization::get_compensation_gain), so a hover "
                     "throttle learned where the vehicle flies holds there; it is learned only "
                     "in a level hover in a mode with vertical position control "
                     "(Copter::update_throttle_hover), not in GUIDED_NOGPS (docs/"
                     "autopilot-params.md: the SITL quad hovers at 0.368, not its 0.39)")
        if hover == AC_HOVER_DEFAULT:
            warnings.append(f"MOT_THST_HOVER = {hover:g} is ArduCopter's default: not learned "
                            f"yet (MOT_HOVER_LEARN = {p.get('MOT_HOVER_LEARN', 2):g}), so "
                            f"thrust_max_n from it may be off")
    if hint.thrust_max_n is not None:
        d = hint.thrust_max_n / tmax - 1.0
        lines.append(f"the mission's vehicle.thrust_max_n = {hint.thrust_max_n:g} N "
                     f"({100.0 * d:+.1f} %)")
        if abs(d) > 0.1 and not hint.calibrate:
            warnings.append(f"vehicle.thrust_max_n = {hint.thrust_max_n:g} N differs from "
                            f"{tmax:.4g} N derived from {name} = {hover:g} by "
                            f"{100.0 * d:+.0f} %")
    if hint.thrust_curve != "linear":
        warnings.append("vehicle.thrust_curve is quadratic, but the autopilot already "
                        "linearizes its thrust (PX4 THR_MDL_FAC, ArduCopter MOT_THST_EXPO)")
    return hover, m_h, tmax, (lo, hi), lines


# ----------------------------------------------------------------------------- rate loop
def _authority(hint: VehicleHint, i: int) -> float | None:
    """b: angular acceleration (rad/s^2) per unit normalized torque on axis ``i``."""
    if hint.torque_max_nm is None or hint.j_kg_m2 is None:
        return None
    t, j = hint.torque_max_nm[i], hint.j_kg_m2[i]
    return t / j if t > 0.0 and j > 0.0 else None


def _rate(dialect: str, p: dict[str, float], hint: VehicleHint,
          version: tuple[int, int, int] | None, warnings: list[str]
          ) -> tuple[list[float | None], list[str]]:
    lines: list[str] = []
    axes: list[float | None] = []
    if hint.torque_max_nm is None or hint.j_kg_m2 is None:
        lines.append("the rate loop's time constant needs vehicle.torque_max_nm and "
                     "j_nominal_kg_m2 (its gains are normalized torque per rad/s)")
    fn = _px4_axis if dialect == "px4" else _ac_axis
    for i, ax in enumerate(("roll", "pitch")):
        axes.append(fn(p, hint, i, ax, version, lines, warnings))
    return axes, lines


def _px4_axis(p: dict[str, float], hint: VehicleHint, i: int, ax: str,
              version: tuple[int, int, int] | None, lines: list[str],
              warnings: list[str]) -> float | None:
    n = "MC_ROLLRATE" if i == 0 else "MC_PITCHRATE"
    kp, kd, k = p.get(f"{n}_P"), p.get(f"{n}_D", 0.0), p.get(f"{n}_K", 1.0)
    if i == 0:
        lines.append("PX4 flies offboard body rates straight into RateControl::update "
                     "(torque = K (P e - D dw/dt + I) + FF w_sp): no input shaping, and "
                     f"{n}_MAX = {p.get(f'{n}_MAX', 220.0):g} deg/s (mc_att_control) does "
                     "not apply to them")
    b = _authority(hint, i)
    if kp is None or kp <= 0.0 or b is None:
        if kp is None:
            lines.append(f"{ax}: {n}_P could not be read")
        return None
    tau = (1.0 + b * k * kd) / (b * k * kp)
    lines.append(f"{ax}: b = torque_max / J = {hint.torque_max_nm[i]:g} / "  # type: ignore[index]
                 f"{hint.j_kg_m2[i]:g} = {b:.4g} rad/s^2; tau = (1 + b K D) / (b K P) = "  # type: ignore[index]
                 f"(1 + {b:.4g} x {k:g} x {kd:g}) / ({b:.4g} x {k:g} x {kp:g}) = {tau:.4f} s")
    return tau


def _ac_axis(p: dict[str, float], hint: VehicleHint, i: int, ax: str,
             version: tuple[int, int, int] | None, lines: list[str],
             warnings: list[str]) -> float | None:
    a = "RLL" if i == 0 else "PIT"
    kp = p.get(f"ATC_RAT_{a}_P")
    hz = p.get("SCHED_LOOP_RATE", AC_LOOP_HZ_DEFAULT) or AC_LOOP_HZ_DEFAULT
    tc = p.get("ACRO_RP_RATE_TC", 0.0)
    tc_used = tc if tc > 0.0 else 10.0 / hz
    acc = p.get(f"ATC_ACC_{a[0]}_MAX")
    acc_deg = _acc_deg(acc, version)
    acc_rad = math.radians(acc_deg)
    fltt = p.get(f"ATC_RAT_{a}_FLTT", 20.0)
    t_filt = 1.0 / (2.0 * math.pi * fltt) if fltt > 0.0 else 0.0
    ff = p.get("ATC_RATE_FF_ENAB", 1.0) >= 0.5
    ang_p = p.get(f"ATC_ANG_{a}_P", 4.5)
    if i == 0:
        tc_txt = (f"ACRO_RP_RATE_TC = {tc:g} s" if tc > 0.0 else
                  f"ACRO_RP_RATE_TC = 0: 10 loop periods at SCHED_LOOP_RATE {hz:g} Hz = "
                  f"{tc_used:.4f} s")
        lines.append(f"ArduCopter shapes the body rates (AC_AttitudeControl::"
                     f"input_rate_bf_roll_pitch_yaw_rads -> attitude_command_model): first "
                     f"order with {tc_txt} below {acc_rad * tc_used:.3g} rad/s of step, "
                     f"acceleration at most ATC_ACC_{a[0]}_MAX = {acc_deg:g} deg/s^2 "
                     f"({acc_rad:.3g} rad/s^2) above")
        lines.append(f"ATC_INPUT_TC = {p.get('ATC_INPUT_TC', 0.15):g} s shapes attitude "
                     f"(quaternion) targets only, not these rates")
        clip = hint.rate_clip_rad_s
        if clip is not None and clip > acc_rad * tc_used:
            warnings.append(
                f"ArduCopter limits body-rate changes to {acc_rad:.3g} rad/s^2 (ATC_ACC_"
                f"{a[0]}_MAX = {acc_deg:g} deg/s^2): a step to the rate clip {clip:g} rad/s "
                f"takes {clip / acc_rad:.3f} s, slower than the first-order "
                f"{tc_used:.3f} s beyond {acc_rad * tc_used:.2f} rad/s")
        if ff:
            warnings.append(
                f"GUIDED_NOGPS integrates body rates into an attitude target that the angle "
                f"loop tracks (ATC_ANG_RLL_P = {ang_p:g}): a rate the vehicle has not "
                f"followed yet is made up later, so the rate response to a step overshoots "
                f"(a lead-lag, not the first-order loop a rate-output law assumes)")
        else:
            warnings.append(
                f"ATC_RATE_FF_ENAB = 0: body rates only rotate the attitude target, and the "
                f"vehicle follows them through the angle loop alone (1 / ATC_ANG_RLL_P = "
                f"{1.0 / ang_p:.3f} s of lag)")
        if p.get("ATC_ANGLE_BOOST", 1.0) >= 0.5 and hint.output == "rate":
            warnings.append("ATC_ANGLE_BOOST = 1: with thrust as thrust (GUID_OPTIONS bit 3, "
                            "set by this app) ArduCopter multiplies the law's thrust by "
                            "1 / cos(tilt) (AC_AttitudeControl_Multi::get_throttle_boosted): "
                            "+1.5 % at 10 deg, +15 % at 30 deg; ATC_ANGLE_BOOST 0 turns it off")
    b = _authority(hint, i)
    if kp is None or kp <= 0.0 or b is None:
        if kp is None:
            lines.append(f"{ax}: ATC_RAT_{a}_P could not be read")
        return None
    t_pid = 1.0 / (b * kp)
    shape = tc_used if ff else 1.0 / ang_p
    tau = shape + t_filt + t_pid
    what = "shaping" if ff else "1 / ATC_ANG_P (no feed-forward)"
    lines.append(f"{ax}: b = {hint.torque_max_nm[i]:g} / {hint.j_kg_m2[i]:g} = {b:.4g} "  # type: ignore[index]
                 f"rad/s^2; tau = {what} {shape:.4f} + target filter 1 / (2 pi FLTT "
                 f"{fltt:g} Hz) {t_filt:.4f} + PID 1 / (b P) = 1 / ({b:.4g} x {kp:g}) "
                 f"{t_pid:.4f} = {tau:.4f} s")
    return tau


def _acc_deg(acc: float | None, version: tuple[int, int, int] | None) -> float:
    """ATC_ACC_*_MAX in deg/s^2 (4.7+: deg/s^2; before: cdeg/s^2); 0 or unread: 1800."""
    if acc is None or acc <= 0.0:
        return AC_ACC_DEFAULT_DEG_S2
    metric = version >= AC_METRIC_SINCE if version is not None else acc < 10000.0
    return acc if metric else acc / 100.0
