# The paper's vehicle (Sec. V; configs/plants/paper.yaml: ideal actuators) flown with gains:
# auto: the mass range and nominal inertia of the paper, the emulated autopilot's default
# rate loop (sitl/rate_loop.py: kp 60, ki 100), no motor lag.
name: paper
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
  m_min_kg: 0.1
  m_max_kg: 0.3
  bbar_m_s2: 1.0
  j_nominal_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
  thrust_max_n: 8.0
  torque_max_nm: [0.1, 0.1, 0.05]
  actuator_tau_s: 0.0
  rate_loop_pid: [60.0, 100.0, 0.0]
safety:
  max_tilt_deg: 45
  max_speed_m_s: 3
  max_rate_rad_s: 10
  geofence: {kind: cylinder, center_ne_m: [0.0, 0.0], radius_m: 4.0, min_z_m: -4.0, max_z_m: 1.0}
trajectory: {type: circle, center_ned_m: [0.0, 0.0, -1.0], radius_m: 1.0, omega_rad_s: 0.4}
