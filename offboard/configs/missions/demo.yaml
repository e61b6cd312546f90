# The live demo over MAVLink (pairs with configs/plants/demo.yaml): the paper's cargo
# scenario on the case i path, flown from the ground and back in rate output at 250 Hz
# (SET_ATTITUDE_TARGET through the autopilot's rate loop and 20 ms motor lag), through the
# full flight state machine (prime, offboard, arm, takeoff, track, descend, autopilot land).
name: demo
description: cargo mass steps on the case i path, rate output at 250 Hz, from the ground
duration_s: 60
autopilot: auto            # px4 or ardupilot from the heartbeat
link:
  url: udpin:127.0.0.1:14540
  target_sysid: 1
  target_compid: 1
  compid: 191              # MAV_COMP_ID_ONBOARD_COMPUTER
  heartbeat_timeout_s: 5.0
prime_s: 1.5
takeoff:
  hold_s: 1.0              # on the ground, armed, before the reference rises
  duration_s: 6.0          # C4 transition to the path's state at t = 0
landing:
  duration_s: 6.0
  descend_to_m: 0.3        # then the autopilot's land mode takes over
  autopilot_land: true
controller:
  output: rate
  rate_hz: 250
  k1: 5.0
  k2: 3.0
  k3: 4.0
  zeta: 0.5
  sigma_max: 1.5
  delta: 0.2               # rate output through the rate loop + 20 ms lag (docs/rate-output.md)
  g_m_s2: 9.8
  kind: backstepping       # or nonadaptive, se3, cascade (docs/baselines.md)
  bias_compensation: true  # cancels the predictable hover offset (0.155 m at delta 0.2)
  rate_output:
    clip_rad_s: 2.0        # per-axis clip: tames the transients of rate output
    tau_ff_s: 0.04         # derivative feed-forward ~ the rate loop's time constant
    latency_compensation: auto  # predict over the measured round trip (docs/faults.md)
  adaptation:
    gamma1: 0.8
    gamma2: 0.01
    lambda1: [0.01, 0.01, 0.01]
    lambda2: [0.01, 0.01, 0.01]
    gamma_beta: [0.01, 0.01]
  initial:
    m_hat_kg: 0.15
    b_hat_m_s2: [0.0, 0.0, 0.0]
  projection:
    eps_delta: 0.1
    eps_b: 0.05
    eps_beta_frac: 0.05
    j_ratio_min: 0.3
    j_ratio_max: 3.0
  yaw:
    mode: hold             # hold the start heading (none: the paper, tau3 = 0)
vehicle:
  m_min_kg: 0.1
  m_max_kg: 0.3
  bbar_m_s2: 1.0
  j_nominal_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
  thrust_max_n: 8.0        # the demo plant's; above the rigorous bound (about 6.9 N)
  torque_max_nm: [0.1, 0.1, 0.05]
  thrust_curve: {kind: linear}
safety:
  state_timeout_s: 0.5
  max_tilt_deg: 45
  max_speed_m_s: 5
  max_rate_rad_s: 10
  geofence: {kind: cylinder, center_ne_m: [0.0, 0.0], radius_m: 6.0, min_z_m: -5.0, max_z_m: 1.0}
  action: land
  reenter_offboard: false
trajectory:
  type: lissajous
  ax_m: 2.0
  ay_m: 2.0
  az_m: -1.5
  wx_rad_s: 0.3
  wy_rad_s: 0.2
  tilt_rad: 0.15707963267948966   # pi/20
