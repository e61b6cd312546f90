"""What the autopilot does when the companion stops sending setpoints, from its parameters.

Pure. :func:`failsafe_of` reads the dialect's failsafe parameters (decoded values) and says,
in words and numbers, how long the autopilot keeps flying the companion's last setpoint
(``last_setpoint_s``) and what it does then. It refuses (``refusals``) only where the source
says *nothing happens*: the last setpoint (for a rate output: a body rate and a thrust) is
flown with no end, or for longer than :data:`LAST_SETPOINT_MAX_S`:

* PX4 1.13 (``state_machine_helper.cpp: set_offboard_loss_nav_state``,
  ``set_offboard_loss_rc_nav_state``): COM_OBL_ACT -1 / COM_OBL_RC_ACT -1 "Disabled" keep
  OFFBOARD on the last setpoint for good;
* PX4 (every version): COM_OF_LOSS_T above the limit (``offboardCheck.cpp`` /
  ``Commander::offboard_control_update``: the signal counts as present that long);
  main has no "disabled" value (``failsafe.cpp: Failsafe::fromOffboardLossActParam``, the
  fallback chain of ``checkModeFallback`` ends in Return);
* ArduCopter: GUID_TIMEOUT above the limit (``ModeGuided::get_timeout_ms`` takes any value,
  the @Range 0.1-5 is not enforced). After it ``ModeGuided::angle_control_run`` levels the
  vehicle and holds its altitude (climb rate 0), which is not "nothing"; whether the GCS
  failsafe (``Copter::failsafe_gcs_check``) lands it depends on FS_GCS_ENABLE and on the
  companion's sysid being a GCS id, which is a warning, not a refusal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["LAST_SETPOINT_MAX_S", "Failsafe", "failsafe_of"]

LAST_SETPOINT_MAX_S = 5.0
"""The longest the autopilot may fly the companion's last setpoint before its own failsafe
(ArduCopter's documented GUID_TIMEOUT maximum; PX4's COM_OF_LOSS_T default is 1 s)."""

PX4_MAIN_SINCE = (1, 14, 0)
PX4_LOSS_T_DEFAULT = 1.0  # commander_params.c: COM_OF_LOSS_T
AC_TIMEOUT_DEFAULT = 3.0  # ArduCopter/Parameters.cpp: GUID_TIMEOUT
AC_METRIC_SINCE = (4, 7, 0)  # MAV_GCS_SYSID (SYSID_MYGCS before)

# failsafe.cpp: fromOffboardLossActParam (main); 0-2 take NAV_RCL_ACT without RC
PX4_OBL_RC_ACT_MAIN = {0: "Position mode", 1: "Altitude mode", 2: "Stabilized mode",
                       3: "Return", 4: "Land", 5: "Hold", 6: "Terminate (motors off)",
                       7: "Disarm (motors off)"}
# failsafe.cpp: fromNavDllOrRclActParam; 0 (and 4) give no action, and OFFBOARD, unable to
# run, falls through checkModeFallback's chain to Return
PX4_NAV_RCL_ACT = {0: "Return (NAV_RCL_ACT 0 is no action; the fallback chain ends in "
                      "Return)", 1: "Hold", 2: "Return", 3: "Land",
                   5: "Terminate (motors off)", 6: "Disarm (motors off)"}
# state_machine_helper.cpp (1.13)
PX4_OBL_ACT_113 = {-1: "nothing: stays in OFFBOARD on the last setpoint", 0: "Land",
                   1: "Hold", 2: "Return", 3: "Terminate (motors off)",
                   4: "Lockdown (motors off)"}
PX4_OBL_RC_ACT_113 = {-1: "nothing: stays in OFFBOARD on the last setpoint",
                      0: "Position mode", 1: "Altitude mode", 2: "Manual mode", 3: "Return",
                      4: "Land", 5: "Hold", 6: "Terminate (motors off)",
                      7: "Lockdown (motors off)"}
RCL_EXCEPT_OFFBOARD = 4  # COM_RCL_EXCEPT bit 2 (1.13 and main)
# events.cpp: Copter::failsafe_gcs_on_event (default: RTL)
AC_FS_GCS = {1: "RTL", 2: "RTL", 3: "SmartRTL or RTL", 4: "SmartRTL or Land", 5: "Land",
             6: "Auto DO_LAND_START or RTL", 7: "Brake or Land"}


@dataclass(frozen=True)
class Failsafe:
    """The companion-loss failsafe: one-line ``summary``, the reasoning ``lines``."""

    summary: str
    last_setpoint_s: float | None
    lines: tuple[str, ...]
    warnings: tuple[str, ...] = ()
    refusals: tuple[str, ...] = ()


def _i(p: Mapping[str, float], name: str) -> int | None:
    v = p.get(name)
    return None if v is None or not math.isfinite(v) else int(round(v))


def _turn(t: float, clip: float | None) -> str:
    if clip is None:
        return ""
    return (f" (a last body rate at the law's clip, {clip:g} rad/s, turns "
            f"{math.degrees(clip * t):.0f} deg in that time)")


def failsafe_of(dialect: str, p: Mapping[str, float], version: tuple[int, int, int] | None,
                companion_sysid: int | None = None, rate_clip_rad_s: float | None = None
                ) -> Failsafe:
    """The failsafe of ``p`` (see the module docstring)."""
    if dialect == "px4":
        return _px4(p, version, rate_clip_rad_s)
    return _ardupilot(p, version, companion_sysid, rate_clip_rad_s)


def _px4(p: Mapping[str, float], version: tuple[int, int, int] | None,
         clip: float | None) -> Failsafe:
    lines, warnings, refusals = [], [], []
    t = p.get("COM_OF_LOSS_T")
    main = version >= PX4_MAIN_SINCE if version is not None else "COM_OBL_ACT" not in p
    src = "main (1.14+)" if main else "1.13"
    if t is None:
        refusals.append("COM_OF_LOSS_T could not be read: how long PX4 keeps flying the last "
                        "setpoint when the companion stops is unknown")
        return Failsafe("unknown (COM_OF_LOSS_T not read)", None, (), (), tuple(refusals))
    lines.append(f"COM_OF_LOSS_T = {t:g} s: PX4 counts the last setpoint as a live offboard "
                 f"signal this long (commander offboard check, {src})")
    if t <= 0.0:
        warnings.append("COM_OF_LOSS_T = 0: no setpoint is ever fresh, so OFFBOARD can "
                        "neither be entered nor kept")
    elif t > LAST_SETPOINT_MAX_S:
        refusals.append(f"COM_OF_LOSS_T = {t:g} s: PX4 would fly the companion's last "
                        f"setpoint for {t:g} s after it stops, above the {LAST_SETPOINT_MAX_S:g}"
                        f" s allowed{_turn(t, clip)}; set it to 1 s (PX4's default)")
    elif t > PX4_LOSS_T_DEFAULT:
        warnings.append(f"COM_OF_LOSS_T = {t:g} s, above PX4's default 1 s: the last "
                        f"setpoint is flown that long{_turn(t, clip)}")
    rc_act, obl, nav_rcl = _i(p, "COM_OBL_RC_ACT"), _i(p, "COM_OBL_ACT"), _i(p, "NAV_RCL_ACT")
    exc = _i(p, "COM_RCL_EXCEPT")
    if main:
        if rc_act is None:
            then = "unknown (COM_OBL_RC_ACT not read)"
        else:
            act = PX4_OBL_RC_ACT_MAIN.get(rc_act, "Position mode (unknown value: default)")
            if rc_act in (0, 1, 2) or rc_act not in PX4_OBL_RC_ACT_MAIN:
                no_rc = ("unknown (NAV_RCL_ACT not read)" if nav_rcl is None else
                         PX4_NAV_RCL_ACT.get(nav_rcl, "Return (the fallback chain)"))
                then = f"{act} with RC (the pilot flies), without RC NAV_RCL_ACT = " \
                       f"{nav_rcl}: {no_rc}"
                lines.append(f"COM_OBL_RC_ACT = {rc_act}: {act} (Failsafe::"
                             f"fromOffboardLossActParam); with no manual control the action "
                             f"is NAV_RCL_ACT's (checkModeFallback)")
                if nav_rcl in (5, 6):
                    warnings.append(f"with no RC, NAV_RCL_ACT = {nav_rcl}: the motors stop "
                                    f"when the companion stops (the vehicle falls)")
            else:
                then = act
                lines.append(f"COM_OBL_RC_ACT = {rc_act}: {act} (Failsafe::"
                             f"fromOffboardLossActParam)")
                if rc_act in (6, 7):
                    warnings.append(f"COM_OBL_RC_ACT = {rc_act}: the motors stop when the "
                                    f"companion stops (the vehicle falls)")
        if exc is not None and exc & RCL_EXCEPT_OFFBOARD:
            lines.append(f"COM_RCL_EXCEPT = {exc}: RC loss is ignored in OFFBOARD (bit 2); "
                         f"the offboard-loss action above still applies")
        lines.append("a mode that cannot run falls back Hold -> Return -> Land -> Descend -> "
                     "Terminate (checkModeFallback)")
    else:
        no_rc = "unknown (COM_OBL_ACT not read)" if obl is None else \
            PX4_OBL_ACT_113.get(obl, f"value {obl}")
        rc_uses = "COM_OBL_ACT" if exc is not None and exc & RCL_EXCEPT_OFFBOARD else \
            "COM_OBL_RC_ACT"
        rc = "unknown (COM_OBL_RC_ACT not read)" if rc_act is None else \
            PX4_OBL_RC_ACT_113.get(rc_act, f"value {rc_act}")
        if rc_uses == "COM_OBL_ACT":
            rc = no_rc
        then = f"without RC COM_OBL_ACT = {obl}: {no_rc}; with RC {rc_uses}: {rc}"
        lines.append("1.13: offboard lost without RC -> COM_OBL_ACT, with RC -> COM_OBL_RC_ACT "
                     "(COM_OBL_ACT if COM_RCL_EXCEPT bit 2) (set_offboard_loss_nav_state)")
        for name, v in (("COM_OBL_ACT", obl), ("COM_OBL_RC_ACT", rc_act)):
            if v == -1:
                refusals.append(f"{name} = -1 (Disabled): PX4 1.13 keeps flying the "
                                f"companion's last setpoint for good when it stops; set "
                                f"{name} to 0 ({'Land' if name == 'COM_OBL_ACT' else 'Position'})")
            elif v in ((3, 4) if name == "COM_OBL_ACT" else (6, 7)):
                warnings.append(f"{name} = {v}: the motors stop when the companion stops "
                                f"(the vehicle falls)")
    summary = f"PX4 flies the last setpoint for {t:g} s, then {then}"
    forever = not main and -1 in (obl, rc_act)
    return Failsafe(summary, math.inf if forever else t, tuple(lines), tuple(warnings),
                    tuple(refusals))


def _gcs_ids(p: Mapping[str, float], version: tuple[int, int, int] | None
             ) -> tuple[str, int, int] | None:
    """(parameter text, low, high) of the sysids ArduCopter takes for a GCS."""
    lo, hi = _i(p, "MAV_GCS_SYSID"), _i(p, "MAV_GCS_SYSID_HI")
    if lo is not None and (version is None or version >= AC_METRIC_SINCE):
        if hi is not None and hi >= lo:
            return f"MAV_GCS_SYSID..MAV_GCS_SYSID_HI = {lo}..{hi}", lo, hi
        return f"MAV_GCS_SYSID = {lo}", lo, lo
    old = _i(p, "SYSID_MYGCS")
    if old is not None:
        return f"SYSID_MYGCS = {old}", old, old
    return None


def _ardupilot(p: Mapping[str, float], version: tuple[int, int, int] | None,
               sysid: int | None, clip: float | None) -> Failsafe:
    lines, warnings, refusals = [], [], []
    t = p.get("GUID_TIMEOUT")
    if t is None:
        refusals.append("GUID_TIMEOUT could not be read: how long ArduCopter keeps flying the "
                        "last setpoint when the companion stops is unknown")
        return Failsafe("unknown (GUID_TIMEOUT not read)", None, (), (), tuple(refusals))
    te = max(t, 0.1)
    lines.append(f"GUID_TIMEOUT = {t:g} s: the last attitude target / body rates and thrust "
                 f"are flown {te:g} s (ModeGuided::get_timeout_ms, MAX(GUID_TIMEOUT, 0.1))")
    if te > LAST_SETPOINT_MAX_S:
        refusals.append(f"GUID_TIMEOUT = {t:g} s: ArduCopter would fly the companion's last "
                        f"setpoint for {te:g} s after it stops, above the "
                        f"{LAST_SETPOINT_MAX_S:g} s allowed (and above the parameter's "
                        f"documented 0.1-5 s){_turn(te, clip)}; set it to 3 s (the default)")
    elif te > AC_TIMEOUT_DEFAULT:
        warnings.append(f"GUID_TIMEOUT = {t:g} s, above ArduCopter's default 3 s: the last "
                        f"setpoint is flown that long{_turn(te, clip)}")
    hover = ("then levels (roll and pitch 0, the target's yaw) with climb rate 0, thrust as "
             "thrust dropped (ModeGuided::angle_control_run): it holds its altitude but not "
             "its position (GUIDED_NOGPS), armed")
    lines.append(hover)
    fs = _i(p, "FS_GCS_ENABLE")
    ids = _gcs_ids(p, version)
    gcs_t = p.get("FS_GCS_TIMEOUT", 5.0)
    covered = False
    if fs is None:
        gcs = "the GCS failsafe is unknown (FS_GCS_ENABLE not read)"
    elif fs == 0:
        gcs = "no GCS failsafe (FS_GCS_ENABLE = 0)"
    elif ids is None:
        gcs = f"FS_GCS_ENABLE = {fs}, but the GCS sysid could not be read"
    else:
        text, lo, hi = ids
        act = AC_FS_GCS.get(fs, "RTL")
        covered = sysid is not None and lo <= sysid <= hi
        if covered:
            gcs = (f"FS_GCS_ENABLE = {fs}: after FS_GCS_TIMEOUT = {gcs_t:g} s without this "
                   f"companion's HEARTBEAT (sysid {sysid}, {text}): {act}; RTL without a "
                   f"position estimate lands")
        else:
            gcs = (f"FS_GCS_ENABLE = {fs} watches {text} only, not this companion "
                   f"(sysid {sysid}): Copter::failsafe_gcs_check counts HEARTBEATs from a "
                   f"GCS sysid")
    lines.append(gcs)
    opts = _i(p, "FS_OPTIONS")
    if opts is not None:
        lines.append(f"FS_OPTIONS = {opts}: its 'continue' bits cover AUTO, landing and pilot "
                     f"modes, not GUIDED_NOGPS (failsafe_gcs_on_event)")
    if not covered:
        new = version >= AC_METRIC_SINCE if version is not None else "SYSID_MYGCS" not in p
        where = "in MAV_GCS_SYSID..MAV_GCS_SYSID_HI" if new else "as SYSID_MYGCS"
        warnings.append(f"when the companion stops, ArduCopter levels after {te:g} s and then "
                        f"hovers in GUIDED_NOGPS, drifting, until a pilot or the battery "
                        f"failsafe takes it; for a landing set FS_GCS_ENABLE 5 (Land) with "
                        f"the companion's sysid {sysid} {where}")
        then = "levels and hovers (no landing failsafe covers the companion)"
    else:
        then = f"levels and holds altitude, and after {gcs_t:g} s {AC_FS_GCS.get(fs or 1, 'RTL')}"
    summary = f"ArduCopter flies the last setpoint for {te:g} s, then {then}"
    return Failsafe(summary, te, tuple(lines), tuple(warnings), tuple(refusals))

