# Real ArduCopter SITL, `--model quad` with Tools/autotest/default_params/copter.parm: a 3.0 kg
# quad hovering at MOT_THST_HOVER 0.39, so about 75.4 N of collective thrust (issue 11's
# measurement; the app does not yet read MOT_THST_HOVER). GUIDED_NOGPS with GUID_OPTIONS bit 3.
# ArduCopter streams no ODOMETRY: the app pairs ATTITUDE_QUATERNION + LOCAL_POSITION_NED.
# tests/test_real_sitl.py flies this when OFFBOARD_ARDUCOPTER_SITL points at the binary.
name: arducopter_sitl
description: 'real ArduCopter SITL (--model quad, default 3.0 kg): 1 m circle at 0.3
  m/s'
duration_s: 30
autopilot: ardupilot
link:
  url: tcp:127.0.0.1:5760
  target_sysid: 1
  target_compid: 1
  compid: 191
  heartbeat_timeout_s: 5.0
prime_s: 1.5
takeoff:
  hold_s: 1.0
  duration_s: 6.0
landing:
  duration_s: 6.0
  descend_to_m: 0.3
  autopilot_land: true
controller:
  kind: backstepping   # or nonadaptive, se3, cascade (docs/baselines.md)
  output: rate
  rate_hz: 100
  k1: 5.0
  k2: 2.0
  k3: 4.0
  zeta: 0.5
  sigma_max: 1.0
  delta: 0.3
  g_m_s2: 9.8
  bias_compensation: true
  rate_output:
    clip_rad_s: 2.0
    tau_ff_s: 0.04
    latency_compensation: auto
  adaptation:
    gamma1: 0.0035555555555555557
    gamma2: 0.01
    lambda1:
    - 0.01
    - 0.01
    - 0.01
    lambda2:
    - 0.01
    - 0.01
    - 0.01
    gamma_beta:
    - 0.01
    - 0.01
  initial:
    m_hat_kg: 3.0
    b_hat_m_s2:
    - 0.0
    - 0.0
    - 0.0
  projection:
    eps_delta: 0.01
    eps_b: 0.05
    eps_beta_frac: 0.05
    j_ratio_min: 0.3
    j_ratio_max: 3.0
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
  thrust_max_n: 75.4
  torque_max_nm:
  - 3.0
  - 3.0
  - 0.5
  thrust_curve:
    kind: linear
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
