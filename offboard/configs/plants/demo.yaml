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
