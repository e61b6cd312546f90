# The demo vehicle: the paper's quadrotor picking up cargo (0.2 -> 0.25 -> 0.30 kg),
# with real actuators: 20 ms motor lag, thrust and torque limits, a ground, and the
# emulated autopilot's PX4-like rate loop.
name: demo
mass_kg: 0.2
j_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
b_v_m_s2: [0.1, 0.2, 0.3]
g_m_s2: 9.8
physics_rate_hz: 1000
ground: true
actuators:
  motor_tau_s: 0.02
  thrust_max_n: 8.0          # above the rigorous bound of the demo mission (6.8 N)
  thrust_min_n: 0.0
  torque_max_nm: [0.1, 0.1, 0.05]
  thrust_curve: {kind: linear}
autopilot:
  dialect: px4
  hover_mass_kg: 0.2         # what the autopilot's own hold / land modes believe
  params:
    # Offboard loss: hold (AUTO.LOITER) 3 s, then the 1.13 action without RC, COM_OBL_ACT
    # 0 = Land (real PX4 acts at once: SIM_FS_HOLD_T is this SITL's, default 0)
    SIM_FS_HOLD_T: 3.0
    COM_OBL_ACT: 0
    # ArduCopter (--autopilot ardupilot): these motors are linear, so a tuned vehicle has
    # MOT_THST_EXPO 0 (ArduCopter's default 0.65 would bend the thrust the app asks for)
    MOT_THST_EXPO: 0.0
  ardupilot:
    # ArduCopter integrates body-rate inputs into an attitude target (shaped by
    # ATC_ACC_*_MAX); the demo's rate law limit-cycles through that path (tilt RMS ~20 deg
    # even with ATC_ACC_R_MAX 1800 deg/s^2 and ACRO_RP_RATE_TC 0.001), so this plant keeps
    # the plain rate PID there. The spool and ArduCopter's landed state stay on.
    attitude_target: false
initial:
  pos_ned_m: [0.0, 0.0, 0.0]
rate_loop:                   # a better-damped PID than the default (docs/rate-output.md)
  kp: [40.0, 40.0, 30.0]
  ki: [100.0, 100.0, 30.0]
  kd: [0.7, 0.7, 0.0]
  int_lim: [10.0, 10.0, 5.0]
events:
  - {t_s: 30.0, mass_kg: 0.25}
  - {t_s: 50.0, mass_kg: 0.30}
