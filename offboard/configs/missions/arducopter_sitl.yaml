# Real ArduCopter SITL, `--model quad` with Tools/autotest/default_params/copter.parm: a 3.0 kg
# quad. GUIDED_NOGPS with GUID_OPTIONS bit 3 (thrust as thrust). ArduCopter streams no
# ODOMETRY: the app pairs ATTITUDE_QUATERNION + LOCAL_POSITION_NED.
# thrust_max_n: SET_ATTITUDE_TARGET.thrust is ArduCopter's linearised thrust, which its motor
# output scales by 1 / (air density / sea level) (Thrust_Linearization::get_compensation_gain):
# the unit is the sea-level thrust. The SITL frame is calibrated at 593 m AMSL
# (SIM_Frame.h: hoverThrOut 0.39 at refAlt 593, density ratio 0.944), so its full sea-level
# thrust is 3.0 x 9.8 / (0.39 x 0.944) = 79.8 N (75.4 N before this correction; measured
# hover: CTUN.ThI 0.368, predicted 0.368). docs/real-sitl.md, "ArduCopter's thrust unit".
# velocity_bias_tau_s: EKF3's LOCAL_POSITION_NED velocity is off the rate of its own position by
# about 2.3 cm/s (measured over a circle), which the soft loop turned into a 6.5 cm offset.
# tests/test_real_sitl.py flies this when OFFBOARD_ARDUCOPTER_SITL points at the binary.
name: arducopter_sitl
description: 'real ArduCopter SITL (--model quad, default 3.0 kg): 1 m circle at 0.3
  m/s'
duration_s: 30
autopilot: ardupilot
link:
  url: tcp:127.0.0.1:5760
  latency_s: 0.01
  target_sysid: 1
  target_compid: 1
  compid: 191
  heartbeat_timeout_s: 5.0
  velocity_bias_tau_s: 2.0
prime_s: 1.5
takeoff:
  hold_s: 1.0
  duration_s: 6.0
  vertical_s: 4.0          # straight up 0.5 m first: ArduCopter holds its attitude target
  vertical_m: 0.5          # while it thinks it is landed, then releases it at once (flip)
landing:
  duration_s: 6.0
  descend_to_m: 0.3
  autopilot_land: true
controller:
  kind: backstepping   # or nonadaptive, se3, cascade (docs/baselines.md)
  output: rate
  rate_hz: 100
  gains: auto          # designed from the vehicle section (docs/design.md)
  rate_output:
    latency_compensation: auto
  yaw:
    mode: hold
vehicle:
  m_min_kg: 2.4
  m_max_kg: 3.45
  bbar_m_s2: 0.5
  j_nominal_kg_m2:
  - 0.05
  - 0.05
  - 0.09
  thrust_max_n: 79.8
  torque_max_nm:
  - 3.0
  - 3.0
  - 0.5
  thrust_curve:
    kind: linear
  # ArduCopter's GUIDED_NOGPS body rates go into an attitude target (AC_AttitudeControl::
  # input_rate_bf_roll_pitch_yaw) tracked by its angle P (ATC_ANG_RLL_P 4.5): the rate
  # response is about first order with 1 / 4.5 s; the SITL motors' lag ~ 0.05 s
  rate_loop_tau_s: 0.22
  actuator_tau_s: 0.05
safety:
  state_timeout_s: 0.5
  max_tilt_deg: 45
  max_speed_m_s: 5
  max_rate_rad_s: 10
  geofence:
    kind: cylinder
    center_ne_m:
    - 0.0
    - 0.0
    radius_m: 6.0
    min_z_m: -5.0
    max_z_m: 1.0
  action: land
  reenter_offboard: false
trajectory:
  type: circle
  center_ned_m:
  - 0.0
  - -1.0
  - -1.5
  radius_m: 1.0
  omega_rad_s: 0.3
