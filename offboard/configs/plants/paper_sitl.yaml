# The paper's vehicle behind the MAVLink SITL with near-ideal actuators (no lag, wide
# limits), for comparing a flight over the link with `offboard simulate` on paper.yaml.
name: paper_sitl
mass_kg: 0.2
j_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
b_v_m_s2: [0.1, 0.2, 0.3]
g_m_s2: 9.8
physics_rate_hz: 1000
ground: true
actuators:
  motor_tau_s: 0.0
  thrust_max_n: 20.0
  thrust_min_n: 0.0
  torque_max_nm: [1.0, 1.0, 1.0]
autopilot:
  dialect: px4
