# 2.5 kg heavy lifter, slow motors (configs/plants/heavy_lift.yaml), flown with gains: auto. The mission states only what a companion can
# know: the mass range, a nominal inertia (not the plant's), the maximum thrust and torques,
# the motors' time constant and the autopilot's roll/pitch rate PID in angular-acceleration
# units (PX4's MC_ROLLRATE_P/I/D x torque per unit / J, docs/plants.md).
name: heavy_lift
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
  m_min_kg: 1.75
  m_max_kg: 3.5
  bbar_m_s2: 0.5
  j_nominal_kg_m2: [0.05, 0.05, 0.09]
  thrust_max_n: 50.0
  torque_max_nm: [8.125, 8.125, 0.8]
  actuator_tau_s: 0.12
  rate_loop_pid: [25.82, 34.43, 0.5164]
safety:
  max_tilt_deg: 45
  max_speed_m_s: 3
  max_rate_rad_s: 10
  geofence: {kind: cylinder, center_ne_m: [0.0, 0.0], radius_m: 4.0, min_z_m: -4.0, max_z_m: 1.0}
trajectory: {type: circle, center_ned_m: [0.0, 0.0, -1.0], radius_m: 1.0, omega_rad_s: 0.4}
