"""The ArduCopter dialect of the emulated autopilot, by ``autopilot.version`` (4.5, 4.8).

Written from ArduPilot's source as read in ``docs/autopilot-conformance.md``; each rule
cites its function.

* **SET_ATTITUDE_TARGET** only in GUIDED / GUIDED_NOGPS. 4.6+
  (``GCS_MAVLINK_Copter::handle_message_set_attitude_target``): THROTTLE_IGNORE, a
  quaternion off unit length (``|q^2 - 1| >= 1e-3``) or partial rates switch guided to
  ``hold_position`` (hold here); rates are all three or none. 4.5: those messages are
  ignored, and each ignored rate is 0. The attitude ignored: rates through the attitude
  target (:class:`sitl.ac_control.AcAttitude`); the attitude given: tracked, the rates fed
  forward. ``thrust`` is a climb rate (0.5 holds; WPNAV_SPEED_UP/DN, 4.7+ WP_SPD_UP/DN)
  unless GUID_OPTIONS bit 3 makes it thrust, then with ATC_ANGLE_BOOST
  (``get_throttle_boosted``) and MOT_THST_EXPO (``Thrust_Linearization::thrust_to_actuator``,
  inverted before the plant's thrust curve).
* **Guided run** (``ModeGuided::angle_control_run``): GUID_TIMEOUT levels (yaw of the
  attitude target) with zero climb, and drops thrust-as-thrust. Not yet auto-armed, or
  landed without positive thrust / climb: ground handling (idle, target level). Landed with
  positive thrust / climb (4.5: climb only): zero throttle until the motors are spooled,
  then ``land_complete`` clears. After arming the motors wait ARMING_DELAY_SEC (2 s), then
  spool (:class:`sitl.ac_control.AcMotors`): no thrust before.
* **Land detector** (``Copter::update_land_detector``): ``land_complete`` after 1 s on the
  ground with the throttle at its lower limit (never with thrust-as-thrust, whose throttle
  mix the land detector does not see: verified on AC 4.8); 4.5 clears it when the
  throttle exceeds MOT_THST_HOVER / 2 once spooled. LAND (``ModeLand``) descends at
  LAND_SPEED (4.7+ LAND_SPD_MS; faster above LAND_ALT_LOW) and disarms as soon as landed
  and idle; elsewhere DISARM_DELAY (10 s) landed and idle (``Copter::auto_disarm_check``).
* **GCS failsafe** (``Copter::failsafe_gcs_check``): FS_GCS_ENABLE, only once a HEARTBEAT
  from SYSID_MYGCS (4.7+ MAV_GCS_SYSID, 255) was seen; landed it disarms.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.geometry import rot_to_quat
from offboard.link.protocol import (
    COPTER_LAND,
    COPTER_LAND_LIKE,
    COPTER_MODES,
    COPTER_OFFBOARD_LIKE,
    COPTER_RTL,
    COPTER_STABILIZE,
    GUID_OPTIONS,
    GUID_OPTIONS_THRUST_AS_THRUST,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    TM_ATTITUDE_IGNORE,
    TM_PITCH_RATE_IGNORE,
    TM_ROLL_RATE_IGNORE,
    TM_THROTTLE_IGNORE,
    TM_YAW_RATE_IGNORE,
)
from offboard.types import Vec3
from sitl.ac_control import UNLIMITED, AcAttitude, AcMotors, level_q, yaw_of_q
from sitl.autopilot import Autopilot, Setpoint
from sitl.dynamics import OMEGA, POS, PZ, R22, ROT
from sitl.paramtables import AC_METRIC_SINCE
from sitl.paramtables import AC_RATE_PARAM_NAMES as RATE_PARAM_NAMES

ALL_OR_NONE_SINCE = (4, 6, 0)  # b45b07d539 (2024-06): all-or-none rates, hold_position
METRIC_SINCE = AC_METRIC_SINCE  # 2026-01: LAND_SPD_MS, WP_SPD_UP, ATC_ACC_* in deg/s^2
CLIMB_HOLD_THRUST = 0.5  # thrust read as a climb rate: this value holds altitude
UNIT_Q_TOL = 1e-3  # Quaternion::is_unit_length
LAND_DETECTOR_TRIGGER_S = 1.0  # land_detector.cpp LAND_DETECTOR_TRIGGER_SEC
LOWER_LIMIT_FRACTION = 0.5  # on the ground below this share of the weight: throttle at min

def expo_inverse(u: float, e: float) -> float:
    """Thrust_Linearization::apply_thrust_curve_and_volt_scaling: the actuator for a
    linear thrust ``u``, the inverse of ``T = (1 - e) r + e r^2``."""
    u = min(max(u, 0.0), 1.0)
    if e == 0.0:
        return u
    return ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * u)) / (2.0 * e)


class ArduCopterAutopilot(Autopilot):
    """ArduCopter around a plant; see the module docstring."""

    dialect = "ardupilot"
    rate_param_names = RATE_PARAM_NAMES
    initial_mode = (COPTER_STABILIZE, 0)

    def __post_init__(self) -> None:
        super().__post_init__()
        self.att = AcAttitude()
        self.motors = AcMotors()
        self.land_complete = True
        self.auto_armed = False
        self._land_count = 0.0
        self._submode = "angle"  # guided: "angle" or "hold" (hold_position)
        self._q_des = (1.0, 0.0, 0.0, 0.0)
        self._use_thrust = False
        self._gcs_t: float | None = None
        self._apply_params()

    def _apply_params(self) -> None:
        p = self.params
        k = 1.0 if self.metric else 0.01  # cdeg -> deg
        self.att.acc_max = tuple(math.radians(p[n] * k) for n in (  # type: ignore[assignment]
            "ATC_ACC_R_MAX", "ATC_ACC_P_MAX", "ATC_ACC_Y_MAX"))
        self.att.ang_p = (p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"])
        self.att.input_tc = p["ATC_INPUT_TC"]
        self.att.rate_rp_tc = p["ACRO_RP_RATE_TC"]
        self.att.rate_y_tc = p["PILOT_Y_RATE_TC"]
        self.att.ff_enabled = p["ATC_RATE_FF_ENAB"] >= 0.5
        self.motors.spool_time_s = p["MOT_SPOOL_TIME"]
        self.motors.spin_arm, self.motors.spin_min = p["MOT_SPIN_ARM"], p["MOT_SPIN_MIN"]

    def param_set(self, name: str, value: float) -> bool:
        ok = super().param_set(name, value)
        if ok:
            self._apply_params()
        return ok

    @property
    def metric(self) -> bool:
        return self.version_at_least(*METRIC_SINCE)

    @property
    def new_rules(self) -> bool:
        return self.version_at_least(*ALL_OR_NONE_SINCE)

    # ------------------------------------------------------------------ identity
    def system_status(self) -> int:
        """GCS_MAVLINK_Copter::vehicle_system_status: CRITICAL in a failsafe, STANDBY
        while landed (armed or not), ACTIVE flying."""
        if self.failsafe is not None and self.armed:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed and not self.land_complete else \
            MAV_STATE_STANDBY

    def landed_state(self) -> int:
        """GCS_MAVLINK_Copter::landed_state: ON_GROUND while land_complete (so IN_AIR once
        spooled, still on the ground: verified), LANDING in LAND, else IN_AIR."""
        if self.land_complete or (not self.cfg.ac_land_complete_state
                                  and self.plant.on_ground):
            return MAV_LANDED_STATE_ON_GROUND
        if self.mode[0] == COPTER_LAND:
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def _category(self, mode: tuple[int, int] | None = None) -> str:
        m = (self.mode if mode is None else mode)[0]
        if m in COPTER_OFFBOARD_LIKE:
            return "offboard"
        if m in COPTER_LAND_LIKE:
            return "land"
        return "hold"

    def set_mode(self, t: float, mode: tuple[int, int], reason: str = "") -> int:
        """Every ArduCopter mode number (protocol.COPTER_MODES); others FAILED."""
        if mode[0] not in COPTER_MODES:
            return MAV_RESULT_FAILED
        mode = (mode[0], 0)
        if mode != self.mode:
            self._enter(t, mode, reason)
        return MAV_RESULT_ACCEPTED

    def _on_enter(self, t: float, mode: tuple[int, int]) -> None:
        if mode[0] in COPTER_OFFBOARD_LIKE:
            self._angle_control_start()
            self.setpoint = None

    def return_to_launch(self, t: float) -> int | None:
        """NAV_RETURN_TO_LAUNCH: RTL (descends in place here: no return emulated)."""
        return self.set_mode(t, (COPTER_RTL, 0), "commanded")

    def _angle_control_start(self) -> None:
        """ModeGuided::angle_control_start: level at the target's yaw, no rates, no climb."""
        self._submode = "angle"
        q = rot_to_quat(self.plant.s[ROT])  # type: ignore[arg-type]
        self.att.relax(q, self.plant.s[OMEGA])
        self._q_des = level_q(self._target_yaw())
        self._use_thrust = False
        self._vz_int = 0.0

    def _target_yaw(self) -> float:
        """The yaw guided levels at: the attitude target's (the vehicle's without it)."""
        if self.cfg.ac_attitude_target:
            return yaw_of_q(self.att.target)
        return yaw_of_q(rot_to_quat(self.plant.s[ROT]))  # type: ignore[arg-type]

    def _on_arm(self, t: float) -> None:
        self.motors.arm()
        self.land_complete = True
        self.auto_armed = False
        self._land_count = 0.0
        q = rot_to_quat(self.plant.s[ROT])  # type: ignore[arg-type]
        self.att.relax(q, (0.0, 0.0, 0.0))

    def _disarm(self, why: str) -> None:
        super()._disarm(why)
        self.land_complete = True
        self.auto_armed = False

    # ------------------------------------------------------------------ setpoints
    def handle_attitude_target(self, t: float, type_mask: int, q: tuple[float, ...],
                               rates: Vec3, thrust: float) -> bool:
        """handle_message_set_attitude_target by version (module docstring)."""
        if self._category() != "offboard":  # not in a guided mode: ignored
            return self._reject()
        if not all(math.isfinite(x) for x in (*q, *rates, thrust)):
            return self._reject()
        att_ignored = bool(type_mask & TM_ATTITUDE_IGNORE)
        ign = [bool(type_mask & b) for b in (TM_ROLL_RATE_IGNORE, TM_PITCH_RATE_IGNORE,
                                             TM_YAW_RATE_IGNORE)]
        new = self.new_rules
        if type_mask & TM_THROTTLE_IGNORE:
            return self._hold_position(t) if new else self._reject()
        if not att_ignored and abs(sum(c * c for c in q) - 1.0) >= UNIT_Q_TOL:
            return self._hold_position(t) if new else self._reject()
        if new:
            if not any(ign):
                w = tuple(rates)
            elif all(ign):
                w = (0.0, 0.0, 0.0)
            else:  # "The body rates are ill-defined"
                return self._hold_position(t)
        else:
            w = tuple(0.0 if i else r for i, r in zip(ign, rates))
        use_thrust = bool(int(self.params[GUID_OPTIONS]) & GUID_OPTIONS_THRUST_AS_THRUST)
        kind = "rates" if att_ignored else "attitude"
        u = max(-1.0, min(1.0, thrust)) if use_thrust else max(0.0, min(1.0, thrust))
        sp = Setpoint(kind if use_thrust else "climb_" + kind, t, rates=(w[0], w[1], w[2]),
                      q=(q[0], q[1], q[2], q[3]),
                      climb_rate_m_s=0.0 if use_thrust else self._climb_rate(u),
                      thrust_norm=u if use_thrust else 0.0)
        # ModeGuided::set_angle
        if self._submode != "angle":
            self._angle_control_start()
        elif not use_thrust and self._use_thrust:
            self._vz_int = 0.0  # D_init_controller
        self._use_thrust = use_thrust
        if not att_ignored:
            self._q_des = tuple(q)  # type: ignore[assignment]
        self._accept(t, sp)
        return True

    def _hold_position(self, t: float) -> bool:
        """ModeGuided::hold_position (4.6+): hold where it is."""
        if self._submode != "hold":
            self._submode = "hold"
            self._hold_pos = self.plant.s[POS]
            self._hold_vel = (0.0, 0.0, 0.0)
            self._vz_int = 0.0
        return self._reject()

    def _speed_up_dn(self) -> tuple[float, float]:
        p = self.params
        if self.metric:
            return p["WP_SPD_UP"], p["WP_SPD_DN"]
        return p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0

    def _climb_rate(self, x: float) -> float:
        up, dn = self._speed_up_dn()
        h = CLIMB_HOLD_THRUST
        return (x - h) * 2.0 * (up if x >= h else dn)  # positive = climb

    # ------------------------------------------------------------------ stepping
    def on_heartbeat(self, t: float, sysid: int, mav_type: int) -> None:
        gcs = self.params["MAV_GCS_SYSID" if self.metric else "SYSID_MYGCS"]
        if sysid == int(gcs):
            self._gcs_t = t

    def _failsafes(self, t: float) -> None:
        """Copter::failsafe_gcs_check / failsafe_gcs_on_event."""
        p = self.params
        en = int(p["FS_GCS_ENABLE"])
        if not en or self._gcs_t is None or not self.armed or self.failsafe == "gcs lost":
            return
        if t - self._gcs_t > p["FS_GCS_TIMEOUT"]:
            self.failsafe = "gcs lost"
            self._say(MAV_SEVERITY_WARNING, "GCS Failsafe")
            if self.land_complete:
                self._disarm("gcs failsafe")
            elif self.mode[0] not in COPTER_LAND_LIKE:
                self._enter(t, (COPTER_RTL if en in (1, 2, 3, 6) else COPTER_LAND, 0),
                            "failsafe")

    def _auto_disarm(self, t: float) -> None:
        """Copter::auto_disarm_check; LAND disarms as soon as landed and idle."""
        if not self.armed:
            self._ground_t = None
            return
        idle = not self.motors.has_authority
        if self._category() == "land" and self.land_complete and idle \
                and self.mode[0] == COPTER_LAND:
            self._say(MAV_SEVERITY_INFO, "Disarming motors")
            self._disarm("landed")
            return
        if not (self.land_complete and idle):
            self._ground_t = None
            return
        if self._ground_t is None:
            self._ground_t = t
        delay = self.params["DISARM_DELAY"]
        if delay > 0 and t - self._ground_t >= delay:
            self._disarm("auto-disarm")

    def _land_detector(self, dt: float, at_lower: bool) -> None:
        if self.land_complete:
            return
        if self.plant.on_ground and at_lower:
            self._land_count += dt
            if self._land_count >= LAND_DETECTOR_TRIGGER_S:
                self.land_complete = True
        else:
            self._land_count = 0.0

    def _gains(self) -> dict[str, Any]:
        p = self.params
        return {"xy_p": p["PSC_POSXY_P"], "xy_v": p["PSC_VELXY_P"], "z_p": p["PSC_POSZ_P"],
                "z_v": p["PSC_VELZ_P"], "z_i": p["PSC_VELZ_I"],
                "tilt": math.radians(p["ANGLE_MAX"] / 100.0),
                "att": (p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"])}

    def _thrust_n(self, u: float) -> float:
        return self.cfg.thrust_curve.to_newtons(expo_inverse(u, self.params["MOT_THST_EXPO"]))

    def _boosted(self, u: float) -> float:
        """AC_AttitudeControl_Multi::get_throttle_boosted: ``u * inverted / cos(lean)``,
        both from the measured attitude (cos_pitch cos_roll and cos of the lean angle are
        R22), the boost at most x10 and faded out when nearly inverted."""
        if self.params["ATC_ANGLE_BOOST"] < 0.5:
            return u
        r22 = self.plant.s[R22]
        inverted = min(max(10.0 * r22, 0.0), 1.0)
        return u * inverted / min(max(r22, 0.1), 1.0)

    def _motored(self, thrust_n: float, torque: Vec3, at_lower: bool, dt: float,
                 unlimited: bool = True) -> tuple[float, Vec3]:
        """Through the spool: no thrust and no attitude authority before SPOOLING_UP."""
        m = self.motors
        tmax = self.cfg.thrust_curve.to_newtons(1.0)
        m.update(self.armed, unlimited, thrust_n / tmax, dt, self.cfg.ac_spool)
        self._land_detector(dt, at_lower)
        if not m.has_authority:
            self._rate.update(self.plant.s[OMEGA], (0.0, 0.0, 0.0), dt, active=False)
            return 0.0, (0.0, 0.0, 0.0)
        return min(thrust_n, m.limit(1.0) * tmax), torque

    def _control(self, t: float, dt: float) -> tuple[float, Vec3]:
        cat = self._category()
        weight = self.cfg.hover_mass_kg * self.plant.params.g_m_s2
        if cat == "offboard":
            return self._guided(t, dt)
        if cat == "land":
            climb = -self._land_speed()
            if self.land_complete:
                return self._motored(0.0, (0.0, 0.0, 0.0), True, dt, unlimited=False)
            thrust, torque = self._hold_control(dt, climb=climb)
        else:
            thrust, torque = self._hold_control(dt, climb=None)
        low = thrust < LOWER_LIMIT_FRACTION * weight
        return self._motored(thrust, torque, low, dt, unlimited=not (self.land_complete and low))

    def _land_speed(self) -> float:
        p = self.params
        up_m = self.home_ned[2] - self.plant.s[PZ]
        if self.metric:
            low, high, alt_low = p["LAND_SPD_MS"], p["LAND_SPD_HIGH_MS"], p["LAND_ALT_LOW_M"]
        else:
            low, high, alt_low = (p["LAND_SPEED"] / 100.0, p["LAND_SPEED_HIGH"] / 100.0,
                                  p["LAND_ALT_LOW"] / 100.0)
        if up_m > alt_low:
            return high if high > 0 else self._speed_up_dn()[1]
        return low

    def _guided(self, t: float, dt: float) -> tuple[float, Vec3]:
        """ModeGuided::angle_control_run (module docstring)."""
        s = self.plant.s
        q_body = rot_to_quat(s[ROT])  # type: ignore[arg-type]
        weight = self.cfg.hover_mass_kg * self.plant.params.g_m_s2
        if self._submode == "hold":
            thrust, torque = self._hold_control(dt, climb=None)
            low = thrust < LOWER_LIMIT_FRACTION * weight
            return self._motored(thrust, torque, low, dt, not (self.land_complete and low))
        sp = self.setpoint
        rates: Vec3 = (0.0, 0.0, 0.0)
        climb = 0.0
        path = "attitude"
        timed_out = sp is not None and t - sp.t_s > max(self.params["GUID_TIMEOUT"], 0.1)
        if timed_out:  # every loop: level at the target's yaw, no rates, no climb, no thrust
            self._q_des = level_q(self._target_yaw())
            if self._use_thrust:
                self._vz_int = 0.0
                self._use_thrust = False
        if sp is not None and not timed_out:
            rates = sp.rates
            climb = sp.climb_rate_m_s
            path = "rates" if sp.kind.endswith("rates") else "attitude"
        use_thrust = self._use_thrust
        u = sp.thrust_norm if (sp is not None and use_thrust) else 0.0
        positive = (u > 0.0) if use_thrust else (climb > 0.0)
        if positive:
            self.auto_armed = True
        if not self.auto_armed or (self.land_complete and not positive):
            # Mode::make_safe_ground_handling: idle, integrators relaxed, target level
            self._q_des = level_q(self._target_yaw())
            self.att.input_quaternion(self._q_des, (0.0, 0.0, 0.0), dt)
            self._vz_int = 0.0
            return self._motored(0.0, (0.0, 0.0, 0.0), True, dt, unlimited=False)
        takeoff = positive if self.new_rules else (not use_thrust and climb > 0.0)
        if self.land_complete and takeoff:
            # zero_throttle_and_relax_ac, spool up; land_complete clears once unlimited
            self.att.relax(q_body, s[OMEGA])
            out = self._motored(0.0, (0.0, 0.0, 0.0), False, dt, unlimited=True)
            if self.motors.state == UNLIMITED:
                self.land_complete = False
                self._land_count = 0.0
                self._vz_int = 0.0
            return out
        if not self.cfg.ac_attitude_target:  # a plain rate PID / attitude P loop
            rate_sp = rates if path == "rates" else self._attitude_rates(self._q_des, rates[2])
        elif path == "rates":
            self.att.input_rate_bf(rates, dt)
            rate_sp = self.att.rate_setpoint(q_body, dt)
            self._last_q_sp = self.att.target
        else:
            self._q_des = self.att.input_quaternion(self._q_des, rates, dt)
            rate_sp = self.att.rate_setpoint(q_body, dt)
            self._last_q_sp = self.att.target
        torque = self._rates_to_torque(s[OMEGA], rate_sp, dt)
        if use_thrust:
            thrust = self._thrust_n(self._boosted(u))
            at_lower = False  # the land detector never sees thrust-as-thrust at its minimum
        else:
            thrust = self._vertical_thrust(dt, climb)
            at_lower = thrust < LOWER_LIMIT_FRACTION * weight
        out = self._motored(thrust, torque, at_lower, dt, unlimited=True)
        if not self.new_rules and self.land_complete and self.motors.state == UNLIMITED \
                and out[0] > self.params["MOT_THST_HOVER"] / 2.0 * \
                self.cfg.thrust_curve.to_newtons(1.0):
            self.land_complete = False  # update_land_detector: throttle above non-takeoff
        return out
