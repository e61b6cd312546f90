# Real PX4 SITL with its SIH physics, airframe sihsim_quadx (1.0 kg, 4 x 5 N rotors: 20 N of
# collective thrust, linear; SIH_MASS, SIH_T_MAX in src/modules/simulation/simulator_sih/
# sih_params.c): a 1 m circle at 0.3 m/s, 1.5 m up. Rate 100 Hz: PX4 grants ODOMETRY at
# about 121-125 Hz when asked 250 (docs/real-sitl.md). See docs/real-sitl.md to build and run
# PX4; tests/test_real_sitl.py flies this when OFFBOARD_PX4_SITL points at the binary.
name: px4_sih
description: 'real PX4 SIH sihsim_quadx (1 kg, 4 x 5 N): 1 m circle at 0.3 m/s'
duration_s: 30
autopilot: px4
link:
  url: udpin:127.0.0.1:14540
  latency_s: 0.01
  # PX4 EKF2 on SIH: its velocity is off from the rate of its position by 0.2-0.3 m/s for
  # seconds (docs/real-sitl.md, "Why PX4 SIH missed the bar"); estimate and remove that bias.
  # 0.3 s: the position's rate below ~3 rad/s (1.0 s: 0.24-0.30 m; 0.3 s: 0.16-0.17 m;
  # 0.15 s: 0.17 m; docs/real-sitl.md, session 6)
  velocity_bias_tau_s: 0.3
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
  gains: auto          # designed from the vehicle section (docs/design.md)
  adaptation:
    # EKF2's tilt error (~2.4 deg, held by its accel-bias estimate) is a horizontal
    # disturbance of ~0.4 m/s^2 that wanders in ~10 s: the default 95 s cannot follow it
    disturbance_tau_s: 5.0
  rate_output:
    latency_compensation: auto
  yaw:
    mode: hold
vehicle:
  m_min_kg: 0.8
  m_max_kg: 1.15
  bbar_m_s2: 0.5
  j_nominal_kg_m2:
  - 0.025
  - 0.025
  - 0.03
  thrust_max_n: 20.0
  torque_max_nm:
  - 1.0
  - 1.0
  - 0.1
  thrust_curve:
    kind: linear
  # SIH_T_TAU 0.05 s (sih_params.c); PX4's rate loop MC_ROLLRATE_P/I/D 0.15/0.2/0.003
  # (mc_rate_control_params.c) in normalised torque, times ~2 N m per unit over Ixx 0.025
  actuator_tau_s: 0.05
  rate_loop_pid: [12.0, 16.0, 0.24]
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
