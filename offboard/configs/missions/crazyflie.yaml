# The 30 g vehicle of issue 10 (configs/plants/crazyflie.yaml), flown with gains: auto.
# The mission states only what a companion can know: the mass range, the nominal inertia,
# the maximum thrust and torques, the motors' time constant and the autopilot's rate loop
# (P-only, angular acceleration = 200 1/s x rate error: rate_loop_tau_s = 1/200).
name: crazyflie
description: 1 m circle at 0.4 m/s, gains from vehicle data, rate output at 250 Hz
duration_s: 60
autopilot: auto
link: {url: "udpin:127.0.0.1:14540", latency_s: 0.0}
takeoff: {hold_s: 1.0, duration_s: 6.0}
landing: {duration_s: 6.0, descend_to_m: 0.3, autopilot_land: true}
controller:
  kind: backstepping   # or nonadaptive, se3, cascade (docs/baselines.md)
  output: rate
  rate_hz: 250
  gains: auto
  yaw: {mode: hold}
  projection: {j_ratio_min: 0.6, j_ratio_max: 1.6}
vehicle:
  m_min_kg: 0.015          # told only bounds: half to one and a half the 30 g
  m_max_kg: 0.045
  bbar_m_s2: 0.5
  j_nominal_kg_m2: [2.0e-5, 2.0e-5, 4.0e-5]   # the issue's nominal (true 1.43e-5 / 2.89e-5)
  thrust_max_n: 0.575
  torque_max_nm: [8.74e-3, 8.74e-3, 9.75e-3]
  actuator_tau_s: 0.072
  rate_loop_tau_s: 0.005
safety:
  max_tilt_deg: 45
  max_speed_m_s: 3
  max_rate_rad_s: 10
  geofence: {kind: cylinder, center_ne_m: [0.0, 0.0], radius_m: 4.0, min_z_m: -4.0, max_z_m: 1.0}
trajectory: {type: circle, center_ned_m: [0.0, 0.0, -1.0], radius_m: 1.0, omega_rad_s: 0.4}
