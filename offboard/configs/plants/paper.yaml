# The paper's vehicle (Sec. V) with ideal actuators: no lag, no limits, no ground.
name: paper
mass_kg: 0.2
j_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
b_v_m_s2: [0.1, 0.2, 0.3]
g_m_s2: 9.8
physics_rate_hz: 1000
initial:              # at rest, level, at the origin (our choice)
  pos_ned_m: [0.0, 0.0, 0.0]
  vel_ned_m_s: [0.0, 0.0, 0.0]
  euler_rad: [0.0, 0.0, 0.0]
