"""The PX4 dialect of the emulated autopilot (multicopter), by ``autopilot.version``.

Written from PX4's source as read in ``docs/autopilot-conformance.md`` ("main" is the
commander since the 1.14 rewrite, "1.13" the one before); each rule cites its function.

* **OFFBOARD entry.** 1.14+: a disarmed mode switch is always allowed
  (``UserModeIntention::change``), armed it needs an offboard signal: one setpoint
  younger than COM_OF_LOSS_T (``OffboardChecks::checkAndReport``). 1.13: the signal is
  needed armed or not (``main_state_transition``), and one setpoint gives it at once
  (``Commander::offboard_control_update``: the hysteresis delays only its loss). There is
  no "> 2 Hz for 1 s" rule in either.
* **What counts as a setpoint** (``MavlinkReceiver::handle_message_set_attitude_target``):
  the attitude, or the roll and pitch rates, present; THROTTLE_IGNORE does not matter for
  that, and such a setpoint is flown with zero collective thrust (``fill_thrust`` skipped on
  a zero-initialised setpoint).
* **Offboard loss** (armed, no setpoint for COM_OF_LOSS_T). 1.14+:
  ``Failsafe::checkModeFallback`` with COM_OBL_RC_ACT (0 Position, 1 Altitude,
  2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm); this SITL has no RC, so
  0-2 become NAV_RCL_ACT (1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm; 0 falls to
  Return since OFFBOARD cannot run). 1.13 (``set_nav_state``, RC lost too):
  COM_OBL_ACT (-1 none, 0 Land, 1 Hold, 2 Return, 3 Terminate, 4 Lockdown). Both at
  once. ``SIM_FS_HOLD_T`` (this SITL's, not PX4's; default 0) holds AUTO.LOITER that long
  before the action.
* **NAV_TAKEOFF** (``Commander::handle_command``, ``Takeoff::set_takeoff_position``):
  AUTO.TAKEOFF (accepted disarmed too), climb at MPC_TKO_SPEED to param7 (AMSL) or, NaN,
  MIS_TAKEOFF_ALT above the current altitude, then AUTO.LOITER.
* **AUTO.RTL** (``RTL::computeReturnAltitude``, multicopter defaults of
  ``rc.mc_defaults``): climb to the return altitude, fly home at MPC_XY_CRUISE, descend to
  RTL_DESCEND_ALT, land; never descends first.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.geometry import yaw_of
from offboard.link.protocol import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_ERROR,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_READY,
    PX4_AUTO_RTL,
    PX4_AUTO_TAKEOFF,
    PX4_HOLD,
    PX4_LAND,
    PX4_MAIN_ACRO,
    PX4_MAIN_ALTCTL,
    PX4_MAIN_AUTO,
    PX4_MAIN_MANUAL,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_MAIN_STABILIZED,
    PX4_OFFBOARD,
    PX4_POSCTL,
    PX4_RTL,
    TM_ATTITUDE_IGNORE,
    TM_PITCH_RATE_IGNORE,
    TM_ROLL_RATE_IGNORE,
    TM_THROTTLE_IGNORE,
    TM_YAW_RATE_IGNORE,
)
from offboard.types import Vec3
from sitl.autopilot import Autopilot, Setpoint
from sitl.dynamics import OMEGA, POS, PZ, ROT
from sitl.paramtables import PX4_MAIN_SINCE, PX4_RATE_K_NAMES
from sitl.paramtables import PX4_RATE_PARAM_NAMES as RATE_PARAM_NAMES

# The PX4 modes this SITL emulates, a selection from the protocol table
# (protocol.PX4_MAIN_MODES / PX4_AUTO_SUB_MODES): every main mode up to STABILIZED and
# the AUTO sub modes up to LAND. RATTITUDE, SIMPLE, TERMINATION and the AUTO sub modes
# FOLLOW_TARGET, PRECLAND and VTOL_TAKEOFF are refused (MAV_RESULT_DENIED) as unknown.
EMULATED_PX4_MAIN = frozenset({PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL,
                               PX4_MAIN_AUTO, PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD,
                               PX4_MAIN_STABILIZED})
EMULATED_PX4_AUTO_SUB = frozenset({PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER,
                                   PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND})
PX4_TAKEOFF = (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF)
# px4_custom_mode.h: PX4_CUSTOM_MAIN_MODE_TERMINATION (entered by a failsafe only).
PX4_MAIN_TERMINATION = 10
PX4_TERMINATION = (PX4_MAIN_TERMINATION, 0)
MAV_STATE_FLIGHT_TERMINATION = 7  # MAV_STATE (common.xml)
MAV_SEVERITY_CRITICAL = 2  # MAV_SEVERITY (common.xml): PX4's mavlink_log_critical
# The commander rewrite (HealthAndArmingChecks, failsafe framework) came with 1.14.
MAIN_SINCE = PX4_MAIN_SINCE
# SET_ATTITUDE_TARGET's attitude path refuses a quaternion of squared norm below this.
MIN_Q_NORM2 = 1e-6
# Failsafe actions (this module's names): what each parameter value selects.
HOLD, RTL, LAND, TERMINATE, DISARM, NONE = "hold", "rtl", "land", "terminate", "disarm", None
# failsafe.cpp: fromOffboardLossActParam (main), 0-2 with RC lost -> NAV_RCL_ACT
OBL_RC_ACT_MAIN = {0: "rc", 1: "rc", 2: "rc", 3: RTL, 4: LAND, 5: HOLD, 6: TERMINATE,
                   7: DISARM}
# failsafe.cpp: fromNavDllOrRclActParam; 0 (none) leaves OFFBOARD unable to run -> RTL
NAV_RCL_ACT_MAIN = {0: RTL, 1: HOLD, 2: RTL, 3: LAND, 5: TERMINATE, 6: DISARM}
# state_machine_helper.cpp (1.13): set_offboard_loss_nav_state, COM_OBL_ACT
OBL_ACT_113 = {-1: NONE, 0: LAND, 1: HOLD, 2: RTL, 3: TERMINATE, 4: TERMINATE}

def thrust_model_inverse(u: float, fac: float) -> float:
    """PX4's thrust model (THR_MDL_FAC, ``rel_thrust = f u^2 + (1 - f) u``) inverted: the
    motor command for a normalized thrust ``u`` (the allocator's output)."""
    u = min(max(u, 0.0), 1.0)
    if fac <= 0.0:
        return u
    b = 1.0 - fac
    return (-b + math.sqrt(b * b + 4.0 * fac * u)) / (2.0 * fac)


class Px4Autopilot(Autopilot):
    """PX4 (multicopter) around a plant; see the module docstring."""

    dialect = "px4"
    rate_param_names = RATE_PARAM_NAMES
    rate_scale_names = PX4_RATE_K_NAMES
    initial_mode = PX4_POSCTL

    def __post_init__(self) -> None:
        super().__post_init__()
        self._fs_action: str | None = None
        self._rtl_stage = ""
        self._rtl_alt = 0.0  # return altitude, NED z of the climb
        self._takeoff_z = 0.0
        self._takeoff_cmd = math.nan  # NAV_TAKEOFF param7 (AMSL) for the next AUTO.TAKEOFF
        self._terminated = False

    # ------------------------------------------------------------------ identity
    def system_status(self) -> int:
        """HEARTBEAT.c: FLIGHT_TERMINATION overrides; CRITICAL in a failsafe, ACTIVE armed,
        STANDBY otherwise (pre-flight checks always pass here)."""
        if self._terminated:
            return MAV_STATE_FLIGHT_TERMINATION
        if self.failsafe is not None and self.armed:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    @property
    def main(self) -> bool:
        """The 1.14+ commander."""
        return self.version_at_least(*MAIN_SINCE)

    # ------------------------------------------------------------------ modes
    def _category(self, mode: tuple[int, int] | None = None) -> str:
        m = self.mode if mode is None else mode
        if m == PX4_OFFBOARD:
            return "offboard"
        if m == PX4_LAND:
            return "land"
        if m == PX4_RTL:
            return "rtl"
        if m == PX4_TAKEOFF:
            return "takeoff"
        if m == PX4_TERMINATION:
            return "off"
        return "hold"

    def offboard_signal_ok(self, t: float) -> bool:
        """An offboard signal: a setpoint younger than COM_OF_LOSS_T (offboardCheck.cpp,
        main; the 1.13 hysteresis in Commander::offboard_control_update is the same)."""
        return t - self._sp_last_t < self.params["COM_OF_LOSS_T"]

    def set_mode(self, t: float, mode: tuple[int, int], reason: str = "") -> int:
        """DO_SET_MODE: the emulated modes; OFFBOARD by version (module docstring)."""
        main, sub = mode
        if main not in EMULATED_PX4_MAIN or (
                main == PX4_MAIN_AUTO and sub not in EMULATED_PX4_AUTO_SUB):
            return MAV_RESULT_DENIED
        if main != PX4_MAIN_AUTO:
            mode = (main, 0)
        if self._terminated:
            return MAV_RESULT_DENIED
        # UserModeIntention::change (main): "Always allow mode change while disarmed"
        always = self.main and not self.armed
        if mode == PX4_OFFBOARD and not always and not self.offboard_signal_ok(t):
            self._say(MAV_SEVERITY_WARNING,
                      "Switching to Offboard is currently not available\t")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if mode != self.mode:
            self._enter(t, mode, reason)
        return MAV_RESULT_ACCEPTED

    def _on_enter(self, t: float, mode: tuple[int, int]) -> None:
        if mode == PX4_RTL:
            self._start_rtl()
        elif mode == PX4_TAKEOFF:
            self._start_takeoff(self._takeoff_cmd)
        self._takeoff_cmd = math.nan
        if self.failsafe is None:
            self._fs_action = None

    def _landing(self) -> bool:
        return self._rtl_stage == "land"

    # ------------------------------------------------------------------ commands
    def _arm_refusal(self, t: float, force: bool) -> int | None:
        if self._terminated:
            return MAV_RESULT_DENIED
        if self._category() == "offboard" and not (self.offboard_signal_ok(t) or force):
            if self.main:  # the mode cannot run: "Arming denied: Resolve system health..."
                self._say(MAV_SEVERITY_ERROR,
                          "Arming denied: Resolve system health failures first\t")
                return MAV_RESULT_TEMPORARILY_REJECTED
            return MAV_RESULT_DENIED
        return None

    def _disarm(self, why: str) -> None:
        fs = self.failsafe
        super()._disarm(why)
        # main: the failsafe clears on disarm and the nav state is the user's intention again
        if fs == "offboard lost" and self.main and self.mode != PX4_OFFBOARD \
                and self._fs_action is not None:
            self.mode = PX4_OFFBOARD
        self._fs_action = None

    def takeoff(self, t: float, alt_amsl_m: float) -> int | None:
        """NAV_TAKEOFF: AUTO.TAKEOFF (Commander::handle_command); it does not arm."""
        if self._terminated:
            return MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode != PX4_TAKEOFF:
            self._takeoff_cmd = alt_amsl_m
            self._enter(t, PX4_TAKEOFF, "commanded")
        else:
            self._start_takeoff(alt_amsl_m)
        return MAV_RESULT_ACCEPTED

    def return_to_launch(self, t: float) -> int | None:
        """NAV_RETURN_TO_LAUNCH: AUTO.RTL."""
        return self.set_mode(t, PX4_RTL, "commanded")

    def _start_takeoff(self, alt_amsl_m: float) -> None:
        # Takeoff::set_takeoff_position: param7 AMSL, else current altitude + MIS_TAKEOFF_ALT;
        # never below the current altitude
        z = self.plant.s[PZ]
        home_alt = self._home_alt_amsl()
        if math.isfinite(alt_amsl_m):
            target = -(alt_amsl_m - home_alt) + self.home_ned[2]
        else:
            target = z - self.params["MIS_TAKEOFF_ALT"]
            self._say(MAV_SEVERITY_INFO, f"Using default takeoff altitude: "
                                         f"{self.params['MIS_TAKEOFF_ALT']:.1f} m\t")
        self._takeoff_z = min(target, z)

    def _home_alt_amsl(self) -> float:
        from sitl.streams import home_lla

        return home_lla(self.cfg)[2]

    def _start_rtl(self) -> None:
        """RTL::computeReturnAltitude (multicopter, cone on): the return altitude."""
        p = self.params
        s = self.plant.s
        hx, hy, hz = self.home_ned
        dist = math.hypot(s[0] - hx, s[1] - hy)
        home_up = -hz
        max_alt = home_up + p["RTL_RETURN_ALT"]
        if dist <= p["NAV_ACC_RAD"]:
            alt = home_up + 2.0 * dist
        else:
            alt = max_alt
            if dist <= p["RTL_MIN_DIST"]:
                cone = math.radians(min(max(p["RTL_CONE_ANG"], 1.0), 89.0))
                alt = min(dist / math.tan(cone) + home_up, alt)
            alt = max(alt, home_up + 2.0 * p["NAV_ACC_RAD"])
        alt = min(max(alt, -s[PZ]), max_alt)  # constrain(alt, current, max): never down
        self._rtl_alt = -alt
        self._rtl_stage = "climb"
        amsl = self._home_alt_amsl() + alt - home_up
        self._say(MAV_SEVERITY_INFO, f"RTL: start return at {amsl:.0f} m "
                                     f"({alt - home_up:.0f} m above destination)\t")

    # ------------------------------------------------------------------ setpoints
    def handle_attitude_target(self, t: float, type_mask: int, q: tuple[float, ...],
                               rates: Vec3, thrust: float) -> bool:
        """handle_message_set_attitude_target: rates when the attitude is ignored and roll
        and pitch rates are present, the attitude when present; THROTTLE_IGNORE counts and
        flies zero thrust."""
        if not all(math.isfinite(x) for x in (*q, *rates, thrust)):
            return self._reject()
        att_ignored = bool(type_mask & TM_ATTITUDE_IGNORE)
        rp_present = not (type_mask & (TM_ROLL_RATE_IGNORE | TM_PITCH_RATE_IGNORE))
        yaw_present = not (type_mask & TM_YAW_RATE_IGNORE)
        if att_ignored and rp_present:
            kind = "rates"
        elif not att_ignored:
            kind = "attitude"
        else:
            return self._reject()
        if kind == "attitude" and sum(c * c for c in q) < MIN_Q_NORM2:
            return self._reject()
        # fill_thrust is skipped with THROTTLE_IGNORE: thrust_body stays 0
        u = 0.0 if type_mask & TM_THROTTLE_IGNORE else thrust
        sp = Setpoint(kind, t, rates=(rates[0], rates[1], rates[2] if yaw_present else 0.0),
                      q=tuple(q), thrust_n=self._thrust_n(u),  # type: ignore[arg-type]
                      yaw_rate=rates[2] if yaw_present else None, thrust_norm=u)
        self._accept(t, sp)
        return True

    def _thrust_n(self, u: float) -> float:
        fac = self.params["THR_MDL_FAC"]
        if fac <= 0.0:  # the default: the plant's curve as it is (bit for bit)
            return self.cfg.thrust_curve.to_newtons(u)
        return self.cfg.thrust_curve.to_newtons(thrust_model_inverse(u, fac))

    # ------------------------------------------------------------------ failsafes
    def _loss_action(self) -> str | None:
        p = self.params
        if self.main:
            a = OBL_RC_ACT_MAIN.get(int(p["COM_OBL_RC_ACT"]), "rc")
            if a == "rc":  # no RC in this SITL: NAV_RCL_ACT
                a = NAV_RCL_ACT_MAIN.get(int(p["NAV_RCL_ACT"]), RTL)
            return a
        return OBL_ACT_113.get(int(p["COM_OBL_ACT"]), LAND)

    def _failsafes(self, t: float) -> None:
        cat = self._category()
        if cat == "offboard" and self.armed and (
                t - self._sp_last_t > self.params["COM_OF_LOSS_T"]):
            action = self._loss_action()
            if action is None:  # COM_OBL_ACT -1 (1.13): stay in OFFBOARD on the last setpoint
                return
            self.failsafe = "offboard lost"
            self._fs_t = t
            self._fs_action = action
            # framework.cpp notifyUser (main); state_machine_helper.cpp enable_failsafe (1.13)
            self._say(MAV_SEVERITY_CRITICAL, "Failsafe activated\t" if self.main
                      else "Failsafe enabled: no RC and no offboard\t")
            if self.params["SIM_FS_HOLD_T"] > 0.0 and action != HOLD:
                self._enter(t, PX4_HOLD, "failsafe")
            else:
                self._act(t, action)
        elif (self.failsafe == "offboard lost" and self.mode == PX4_HOLD
              and self._fs_action not in (None, HOLD)
              and t - self._fs_t >= self.params["SIM_FS_HOLD_T"]):
            self._act(t, self._fs_action)

    def _act(self, t: float, action: str) -> None:
        if action == HOLD:
            self._enter(t, PX4_HOLD, "failsafe")
        elif action == RTL:
            self._enter(t, PX4_RTL, "failsafe")
        elif action == LAND:
            self._enter(t, PX4_LAND, "failsafe")
        elif action == TERMINATE:
            self._terminated = True
            self._enter(t, PX4_TERMINATION, "failsafe")
        elif action == DISARM:
            self._fs_action = None
            self._disarm("failsafe")

    def _disarm_here(self) -> bool:
        return self._category() == "land" or (self._category() == "rtl"
                                             and self._rtl_stage == "land")

    def _disarm_delay(self) -> float:
        return self.params["COM_DISARM_LAND"]

    # ------------------------------------------------------------------ control
    def _gains(self) -> dict[str, Any]:
        p = self.params
        return {"xy_p": p["MPC_XY_P"], "xy_v": p["MPC_XY_VEL_P"], "z_p": p["MPC_Z_P"],
                "z_v": p["MPC_Z_VEL_P"], "z_i": p["MPC_Z_VEL_I"],
                "tilt": math.radians(p["MPC_TILTMAX_AIR"]),
                "att": (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])}

    def _control(self, t: float, dt: float) -> tuple[float, Vec3]:
        s = self.plant.s
        omega = s[OMEGA]
        cat = self._category()
        sp = self.setpoint
        if cat == "off":  # flight termination: motors off
            self._rate.update(omega, omega, dt, active=False)
            return 0.0, (0.0, 0.0, 0.0)
        if cat == "offboard":
            if sp is None:
                return self._hold_control(dt, climb=None)
            if sp.kind == "actuator":
                self._rate.update(omega, omega, dt, active=False)
                return sp.thrust_n, sp.torque_nm
            if sp.kind == "rates":
                return sp.thrust_n, self._rates_to_torque(omega, sp.rates, dt)
            return self._attitude_control(dt, sp.q, sp.yaw_rate, sp.thrust_n)
        if cat == "land":
            return self._hold_control(dt, climb=-self.params["MPC_LAND_SPEED"])
        if cat == "takeoff":
            return self._takeoff_control(t, dt)
        if cat == "rtl":
            return self._rtl_control(t, dt)
        return self._hold_control(dt, climb=None)

    def _takeoff_control(self, t: float, dt: float) -> tuple[float, Vec3]:
        """Climb at MPC_TKO_SPEED to the takeoff altitude, then AUTO.LOITER."""
        s = self.plant.s
        goal = (s[0], s[1], self._takeoff_z) if self._hold_pos is None else (
            self._hold_pos[0], self._hold_pos[1], self._takeoff_z)
        v = self.params["MPC_TKO_SPEED"]
        if self._move_target(goal, 0.0, v, v, dt) and abs(s[PZ] - self._takeoff_z) < 0.1:
            vz_int = self._vz_int  # the same position controller goes on
            self._enter(t, PX4_HOLD, "takeoff done")
            self._hold_pos, self._vz_int = goal, vz_int  # loiter at the takeoff point
            return self._hold_control(dt, climb=None)
        return self._hold_control(dt, climb=None)

    def _rtl_control(self, t: float, dt: float) -> tuple[float, Vec3]:
        p = self.params
        s = self.plant.s
        hx, hy, hz = self.home_ned
        st = self._rtl_stage
        if st == "climb":
            if self._move_target((s[0], s[1], self._rtl_alt) if self._hold_pos is None else
                                 (self._hold_pos[0], self._hold_pos[1], self._rtl_alt),
                                 0.0, p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"], dt) \
                    and s[PZ] - self._rtl_alt < 0.2:
                self._rtl_stage = "return"
        elif st == "return":
            if self._move_target((hx, hy, self._rtl_alt), p["MPC_XY_CRUISE"],
                                 p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"], dt) \
                    and math.hypot(s[0] - hx, s[1] - hy) < p["NAV_ACC_RAD"]:
                self._rtl_stage = "descend"
                self._hold_yaw = yaw_of(s[ROT])  # type: ignore[arg-type]
        elif st == "descend":
            z_loiter = max(hz - p["RTL_DESCEND_ALT"], self._rtl_alt)  # never climbs back
            if self._move_target((hx, hy, z_loiter), p["MPC_XY_CRUISE"],
                                 p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"], dt) \
                    and abs(s[PZ] - z_loiter) < 0.2:
                self._rtl_stage = "land"
                self._say(MAV_SEVERITY_INFO, "RTL: land at destination\t")
        if self._rtl_stage == "land":
            self._hold_vel = (0.0, 0.0, 0.0)
            self._hold_pos = (hx, hy, s[PZ])
            return self._hold_control(dt, climb=-p["MPC_LAND_SPEED"])
        return self._hold_control(dt, climb=None)

    def hold_target(self) -> tuple[float, ...] | None:
        """The position the hold / auto modes fly to now (tests, truth)."""
        return self._hold_pos if self._hold_pos is not None else self.plant.s[POS]
