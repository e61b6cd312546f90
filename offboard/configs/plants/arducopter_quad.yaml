# ArduPilot's own SITL frame `--model quad` (a 3.0 kg "+" quad) as the bundled SITL's ArduCopter
# dialect sees it, with ArduCopter 4.8.0's defaults and Tools/autotest/default_params/copter.parm:
# the plant configs/missions/arducopter_sitl.yaml was tuned on against the real binary.
# Sources (ArduPilot 531699d652, 2026-04-04, AUTOPILOT_VERSION 4.8.0 dev, docs/real-sitl.md):
#   [FH]  libraries/SITL/SIM_Frame.h, struct Model defaults: mass 3.0, diagonal_size 0.35,
#         hoverThrOut 0.39 (CTUN.ThO at hover) at refAlt 593 m, propExpo 0.65, spin_min 0.15,
#         spin_max 0.95, slew_max 150 /s.
#   [FC]  libraries/SITL/SIM_Frame.cpp: "quad" = quad_plus_motors (angles 90, -90, 0, 180);
#         moment_of_inertia when not given: x = y = mass 0.25 (diagonal_size/2)^2,
#         z = mass 0.5 (diagonal_size/2)^2 ("50 % of the mass on a ring").
#   [MO]  libraries/SITL/SIM_Motor.cpp: position = diagonal_size (cos a, sin a), so each rotor is
#         0.35 m from the centre; calc_thrust ~ (1 - e) c + e c^2 of the command c (pwm_to_command:
#         0 at spin_min, 1 at spin_max); yaw torque 0.05 diagonal_size c T per rotor; no first-order
#         lag (only the 150 /s slew limit).
#   [MX]  libraries/AP_Motors/AP_MotorsMatrix.cpp normalise_rpy_factors: roll, pitch and yaw
#         factors scaled to +-0.5, so a unit roll (pitch, yaw) command is +-0.5 of a rotor's full
#         linearised thrust on each rotor that has that factor.
#   [TL]  libraries/AP_Motors/AP_Motors_Thrust_Linearization.cpp: thrust_to_actuator inverts
#         the MOT_THST_EXPO curve (the dialect's expo_inverse) and scales by
#         get_compensation_gain = 1 / (air density / sea level).
#   [AC]  libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.h: ATC_RAT_RLL/PIT_P 0.135,
#         _I 0.135, _D 0.0036, _IMAX 0.5; ATC_RAT_YAW_IMAX 0.5, _D 0.
#   [CP]  Tools/autotest/default_params/copter.parm: FRAME_CLASS 1, FRAME_TYPE 0 (plus),
#         MOT_THST_HOVER 0.39, MOT_THST_EXPO 0.65, ATC_RAT_YAW_P 0.3, ATC_RAT_YAW_I 0.02.
name: arducopter_quad
description: ArduPilot SITL --model quad (3.0 kg plus frame), ArduCopter 4.8 defaults
mass_kg: 3.0                           # [FH]
# [FC]: 3.0 x 0.25 x 0.175^2 = 0.02297, 3.0 x 0.5 x 0.175^2 = 0.04594
j_kg_m2: [0.02297, 0.02297, 0.04594]
b_v_m_s2: [0.0, 0.0, 0.0]              # SIM_Frame's body drag (refSpd 15 m/s at 45 deg) is tiny at 0.3 m/s
g_m_s2: 9.8                            # (ArduPilot's GRAVITY_MSS is 9.80665: 0.07 % apart)
physics_rate_hz: 1000
ground: true
actuators:
  model: lag
  # [MO] has no motor lag; 0.05 s is the lag the mission assumes for the motors and the
  # rate loop's 20 Hz filters (ATC_RAT_*_FLTT / FLTD, not emulated)
  motor_tau_s: 0.05
  # ArduCopter's thrust unit: [TL] scales to sea-level density, the frame is calibrated at
  # 593 m (density ratio 0.944) with hover at 0.39 [FH]: 3.0 x 9.8 / (0.39 x 0.944) = 79.8 N.
  # (The real rotors saturate at 0.944 of this, 75.4 N; this SITL has no air density.)
  thrust_max_n: 79.8
  thrust_min_n: 0.0
  # [MX] + [MO] on the plus frame: roll/pitch by the two rotors on that axis,
  # 2 x 0.5 x (79.8 / 4) N x 0.35 m = 6.98 N m. Yaw by all four: d(0.05 x 0.35 c T)/dT at hover
  # (T/T_max 0.39, c 0.551) = 0.0160 m, 4 x 0.5 x 19.95 N x 0.0160 m = 0.640 N m (linearised at
  # hover: the real yaw torque grows with c T)
  torque_max_nm: [6.98, 6.98, 0.640]
  # [MO]: thrust (1 - e) c + e c^2 with e = propExpo 0.65 [FH]; ArduCopter inverts the same
  # curve with MOT_THST_EXPO 0.65 [CP] [TL], so its thrust unit is linear in newtons
  thrust_curve: {kind: quadratic, quad_a: 0.65}
autopilot:
  dialect: ardupilot
  version: 4.8.0                       # the binary the mission was tuned on
  hover_mass_kg: 3.0
  params:
    MOT_THST_HOVER: 0.39               # [CP]
    MOT_THST_EXPO: 0.65                # [CP] (also ArduCopter's default); matches thrust_curve
  # ardupilot: attitude target, spool and land_complete all on (the defaults): the real
  # ArduCopter behaviour, GUIDED_NOGPS body rates integrated into an attitude target
# what ArduCopter's EKF3 publishes, measured on the real SITL (docs/real-sitl.md, "ArduCopter
# meets the bars"): over one period of the circle LOCAL_POSITION_NED's velocity is
# (-0.017, +0.016) m/s off the rate of its own position; the rest of the estimate is the truth
noise:
  vel_bias_ned_m_s: [-0.017, 0.016, 0.0]
initial:
  pos_ned_m: [0.0, 0.0, 0.0]
# ArduCopter's rate PIDs in this SITL's unit: gain x torque_max / J (the dialect serves them
# back as ATC_RAT_* = gain x J / torque_max). Roll/pitch [AC] x 6.98 / 0.02297 = 303.9:
# P 0.135, I 0.135, D 0.0036, IMAX 0.5. Yaw [CP] P 0.3, I 0.02, IMAX 0.5 [AC] x 0.640 / 0.04594
# = 13.93. (ArduCopter's D acts on the filtered error, this loop's on the measured rate.)
rate_loop:
  kp: [41.02, 41.02, 4.179]
  ki: [41.02, 41.02, 0.2787]
  kd: [1.0939, 1.0939, 0.0]
  int_lim: [151.94, 151.94, 6.966]
events: []
