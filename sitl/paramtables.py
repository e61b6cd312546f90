"""The parameter tables the emulated autopilots serve, one function per dialect.

Names and defaults are the autopilots' own (read in their source; ``docs/autopilot-
conformance.md`` lists them with the file they come from), by ``autopilot.version`` where
they differ. Exceptions, each said in its ``doc``: the rate-loop gains are the plant's
``rate_loop`` in the autopilot's unit (normalized torque per rad/s), and SIM_FS_HOLD_T is
this SITL's own. The hover throttles (MPC_THR_HOVER, MOT_THST_HOVER) are the autopilots'
defaults; a plant sets its tuned (PX4) or learned (ArduCopter, MOT_HOVER_LEARN 2) value in
``autopilot.params``, which ``offboard check --connect`` then reads as on a real vehicle.
Some parameters are served but not emulated (their ``doc`` says so): the app reads them
(:mod:`offboard.autopilot_params`), the SITL flies without them.
"""

from __future__ import annotations

from offboard.link.protocol import GUID_OPTIONS
from offboard.types import Vec3
from sitl.autopilot import Param, rate_gain_params
from sitl.rate_loop import RateLoopParams

PX4_MAIN_SINCE = (1, 14, 0)  # the commander rewrite (HealthAndArmingChecks, failsafe)
PX4_NO_HTE_SINCE = (1, 17, 0)  # 0d66981dcc (2026-02): MPC_USE_HTE removed, HTE always on
AC_METRIC_SINCE = (4, 7, 0)  # 2026-01: LAND_SPD_MS, WP_SPD_UP, ATC_ACC_* in deg/s^2
MAV_GCS_SYSID_DEFAULT = 255

PX4_RATE_PARAM_NAMES = tuple((f"MC_{ax}RATE_P", f"MC_{ax}RATE_I", f"MC_{ax}RATE_D",
                              f"MC_{ax}RATE_FF", f"MC_{a}R_INT_LIM")
                             for ax, a in (("ROLL", "R"), ("PITCH", "P"), ("YAW", "Y")))
PX4_RATE_K_NAMES = ("MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K")
AC_RATE_PARAM_NAMES = tuple((f"ATC_RAT_{ax}_P", f"ATC_RAT_{ax}_I", f"ATC_RAT_{ax}_D",
                             f"ATC_RAT_{ax}_FF", f"ATC_RAT_{ax}_IMAX")
                            for ax in ("RLL", "PIT", "YAW"))


def px4_params(rl: RateLoopParams, version: tuple[int, int, int],
               torque_max_nm: Vec3 | None) -> list[Param]:
    """PX4's parameters this SITL serves, with PX4's defaults (commander_params.c,
    rtl_params.c, mission_params.c, multicopter_*_params.c, mc_rate_control_params.c,
    mc_att_control_params.c; RTL_* and NAV_ACC_RAD as ``rc.mc_defaults`` sets them for
    multicopters)."""
    main = version >= PX4_MAIN_SINCE
    fs = [Param("COM_OBL_RC_ACT", 0, 0 if main else -1, 7, "", "offboard loss action",
                True),
          Param("NAV_RCL_ACT", 2, 0, 6, "", "RC loss action", True),
          Param("COM_RCL_EXCEPT", 0, 0, 31 if main else 7, "", "RC loss exceptions "
                "(no RC in this SITL: not used)", True)]
    if not main:
        fs.insert(0, Param("COM_OBL_ACT", 0, -1, 4, "", "offboard loss action, no RC",
                           True))
    if version < PX4_NO_HTE_SINCE:
        fs.append(Param("MPC_USE_HTE", 1, 0, 1, "", "hover thrust estimator (not emulated)",
                        True))
    return [
        Param("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoint loss timeout"),
        *fs,
        Param("SIM_FS_HOLD_T", 0.0, 0.0, 600.0, "s",
              "SITL only: hold this long before the offboard loss action"),
        Param("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "auto-disarm delay after landing"),
        Param("MPC_LAND_SPEED", 0.7, 0.1, 5.0, "m/s", "land descent speed"),
        Param("MPC_TKO_SPEED", 1.5, 0.1, 5.0, "m/s", "takeoff climb speed"),
        Param("MIS_TAKEOFF_ALT", 2.5, 0.0, 1000.0, "m", "default takeoff altitude"),
        Param("MPC_XY_CRUISE", 5.0, 0.1, 20.0, "m/s", "auto horizontal speed"),
        Param("MPC_Z_V_AUTO_UP", 3.0, 0.1, 8.0, "m/s", "auto climb speed"),
        Param("MPC_Z_V_AUTO_DN", 1.5, 0.1, 4.0, "m/s", "auto descent speed"),
        Param("RTL_RETURN_ALT", 30.0, 0.0, 150.0, "m", "return altitude above home"),
        Param("RTL_DESCEND_ALT", 10.0, 2.0, 100.0, "m", "return loiter altitude"),
        Param("RTL_MIN_DIST", 10.0, 0.5, 100.0, "m", "return cone: minimum distance"),
        Param("RTL_CONE_ANG", 45, 0, 90, "deg", "return cone half angle", True),
        Param("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m", "acceptance radius"),
        Param("MPC_THR_HOVER", 0.5, 0.1, 0.8, "", "hover thrust (the SITL's modes use "
              "autopilot.hover_mass_kg, as the hover thrust estimator would learn it)"),
        Param("THR_MDL_FAC", 0.0, 0.0, 1.0, "", "thrust model factor: the SITL inverts it "
              "before the plant's thrust curve"),
        Param("MPC_XY_P", 0.95, 0.0, 5.0, "1/s", "position gain"),
        Param("MPC_XY_VEL_P", 3.0, 0.0, 20.0, "1/s", "velocity gain"),
        Param("MPC_Z_P", 1.0, 0.0, 5.0, "1/s", "altitude gain"),
        Param("MPC_Z_VEL_P", 4.0, 0.0, 20.0, "1/s", "vertical velocity gain"),
        Param("MPC_Z_VEL_I", 2.0, 0.0, 20.0, "1/s^2", "vertical velocity integral gain"),
        Param("MPC_TILTMAX_AIR", 35.0, 5.0, 89.0, "deg", "maximum tilt in auto modes"),
        Param("MC_ROLL_P", 6.5, 0.0, 30.0, "1/s", "roll attitude gain"),
        Param("MC_PITCH_P", 6.5, 0.0, 30.0, "1/s", "pitch attitude gain"),
        Param("MC_YAW_P", 2.8, 0.0, 30.0, "1/s", "yaw attitude gain"),
        Param("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "attitude loop's roll rate "
              "limit (mc_att_control: not applied to offboard body rates)"),
        Param("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "attitude loop's pitch rate "
              "limit (not applied to offboard body rates)"),
        Param("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "attitude loop's yaw rate limit"),
        *rate_gain_params(PX4_RATE_PARAM_NAMES, rl, torque_max_nm, "normalized torque"),
        *(Param(n, 1.0, 0.01, 5.0, "", "rate controller gain K: scales P, I and D "
                "(MulticopterRateControl::parameters_updated)") for n in PX4_RATE_K_NAMES),
    ]


def ardupilot_params(rl: RateLoopParams, version: tuple[int, int, int],
                     torque_max_nm: Vec3 | None) -> list[Param]:
    """ArduCopter's parameters this SITL serves, with ArduCopter's defaults and the
    version's names (ArduCopter/Parameters.cpp, AC_AttitudeControl.cpp,
    AC_AttitudeControl_Multi.h, AP_MotorsMulticopter.cpp, AC_WPNav.cpp, AP_Scheduler.cpp,
    GCS.cpp)."""
    metric = version >= AC_METRIC_SINCE
    if metric:
        speeds = [Param("LAND_SPD_MS", 0.5, 0.3, 2.0, "m/s", "land speed below LAND_ALT_LOW"),
                  Param("LAND_SPD_HIGH_MS", 0.0, 0.0, 25.0, "m/s", "land speed above it "
                        "(0: WP_SPD_DN)"),
                  Param("LAND_ALT_LOW_M", 10.0, 1.0, 100.0, "m", "land: slow below this"),
                  Param("WP_SPD_UP", 2.5, 0.1, 10.0, "m/s", "climb rate at thrust 1"),
                  Param("WP_SPD_DN", 1.5, 0.1, 5.0, "m/s", "descent rate at thrust 0")]
        acc = (1100.0, 1100.0, 270.0, 1800.0, "deg/s^2")
        gcs = [Param("MAV_GCS_SYSID", MAV_GCS_SYSID_DEFAULT, 1.0, 255.0, "",
                     "the GCS's system id", True),
               Param("MAV_GCS_SYSID_HI", 0.0, 0.0, 255.0, "", "GCS sysids up to this "
                     "(below MAV_GCS_SYSID: that one only)", True)]
    else:
        speeds = [Param("LAND_SPEED", 50.0, 30.0, 200.0, "cm/s", "land speed"),
                  Param("LAND_SPEED_HIGH", 0.0, 0.0, 2500.0, "cm/s", "land speed above "
                        "LAND_ALT_LOW (0: WPNAV_SPEED_DN)"),
                  Param("LAND_ALT_LOW", 1000.0, 100.0, 10000.0, "cm", "land: slow below"),
                  Param("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, "cm/s", "climb at thrust 1"),
                  Param("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, "cm/s", "descent at thrust 0")]
        acc = (110000.0, 110000.0, 27000.0, 180000.0, "cdeg/s^2")
        gcs = [Param("SYSID_MYGCS", MAV_GCS_SYSID_DEFAULT, 1.0, 255.0, "",
                     "the GCS's system id", True)]
    filters = [Param(f"ATC_RAT_{ax}_{k}", v, 0.0, 500.0, "Hz", f"rate PID {what} filter "
                     f"(not emulated)")
               for ax, fe in (("RLL", 0.0), ("PIT", 0.0), ("YAW", 2.5))
               for k, v, what in (("FLTT", 20.0, "target"), ("FLTE", fe, "error"),
                                  ("FLTD", 20.0, "derivative"))]
    return [
        Param(GUID_OPTIONS, 0.0, 0.0, 65535.0, "", "bit 3 (8): thrust as thrust", True),
        Param("GUID_TIMEOUT", 3.0, 0.1, 5.0, "s", "guided attitude target timeout (real "
              "ArduCopter does not enforce the range: ModeGuided::get_timeout_ms)"),
        Param("DISARM_DELAY", 10.0, 0.0, 127.0, "s", "auto-disarm delay, landed", True),
        Param("FS_GCS_ENABLE", 0.0, 0.0, 7.0, "", "GCS failsafe (0 off, 1/2/3/6 RTL, "
              "4/5/7 land)", True),
        Param("FS_GCS_TIMEOUT", 5.0, 2.0, 120.0, "s", "GCS failsafe timeout"),
        Param("FS_OPTIONS", 16.0, 0.0, 127.0, "", "failsafe options (not emulated)", True),
        *gcs,
        *speeds,
        Param("PSC_POSXY_P", 1.0, 0.0, 5.0, "1/s", "position gain"),
        Param("PSC_VELXY_P", 3.0, 0.0, 20.0, "1/s", "velocity gain"),
        Param("PSC_POSZ_P", 1.0, 0.0, 5.0, "1/s", "altitude gain"),
        Param("PSC_VELZ_P", 4.0, 0.0, 20.0, "1/s", "vertical velocity gain"),
        Param("PSC_VELZ_I", 2.0, 0.0, 20.0, "1/s^2", "vertical velocity integral gain"),
        Param("ANGLE_MAX", 3000.0, 1000.0, 8000.0, "cdeg", "maximum lean angle"),
        Param("ATC_ANG_RLL_P", 4.5, 0.0, 30.0, "1/s", "roll attitude gain"),
        Param("ATC_ANG_PIT_P", 4.5, 0.0, 30.0, "1/s", "pitch attitude gain"),
        Param("ATC_ANG_YAW_P", 4.5, 0.0, 30.0, "1/s", "yaw attitude gain"),
        Param("ATC_ACC_R_MAX", acc[0], 0.0, acc[3], acc[4], "roll acceleration limit"),
        Param("ATC_ACC_P_MAX", acc[1], 0.0, acc[3], acc[4], "pitch acceleration limit"),
        Param("ATC_ACC_Y_MAX", acc[2], 0.0, acc[3], acc[4], "yaw acceleration limit"),
        Param("ATC_INPUT_TC", 0.15, 0.0, 1.0, "s", "attitude input time constant"),
        Param("ATC_RATE_FF_ENAB", 1.0, 0.0, 1.0, "", "body-rate feed-forward", True),
        Param("ATC_ANGLE_BOOST", 1.0, 0.0, 1.0, "", "throttle boost with tilt", True),
        Param("ACRO_RP_RATE_TC", 0.0, 0.0, 1.0, "s", "roll/pitch rate time constant"),
        Param("PILOT_Y_RATE_TC", 0.0, 0.0, 1.0, "s", "yaw rate time constant"),
        Param("SCHED_LOOP_RATE", 400.0, 50.0, 2000.0, "Hz", "main loop rate (the SITL "
              "steps at the physics rate)", True),
        Param("MOT_THST_HOVER", 0.35, 0.125, 0.6875, "", "hover throttle (the SITL's modes "
              "use autopilot.hover_mass_kg, as MOT_HOVER_LEARN would learn it)"),
        Param("MOT_HOVER_LEARN", 2.0, 0.0, 2.0, "", "learn the hover throttle (not "
              "emulated: set MOT_THST_HOVER in the plant)", True),
        Param("MOT_THST_EXPO", 0.65, -1.0, 1.0, "", "thrust curve expo: inverted before "
              "the plant's thrust curve"),
        Param("MOT_SPOOL_TIME", 0.5, 0.05, 2.0, "s", "spool-up time"),
        Param("MOT_SPIN_ARM", 0.10, 0.0, 1.0, "", "spin when armed"),
        Param("MOT_SPIN_MIN", 0.15, 0.0, 1.0, "", "spin minimum"),
        Param("MOT_SPIN_MAX", 0.95, 0.0, 1.0, "", "spin at full thrust (not emulated: the "
              "plant's thrust curve is over the linearized thrust)"),
        *rate_gain_params(AC_RATE_PARAM_NAMES, rl, torque_max_nm, "normalized torque"),
        *filters,
    ]
