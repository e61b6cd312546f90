# The paper's vehicle picking up cargo: mass 0.2 -> 0.25 kg at 20 s -> 0.30 kg at 40 s.
name: paper_cargo
mass_kg: 0.2
j_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
b_v_m_s2: [0.1, 0.2, 0.3]
g_m_s2: 9.8
physics_rate_hz: 1000
initial:              # at rest, level, at the origin (our choice)
  pos_ned_m: [0.0, 0.0, 0.0]
  vel_ned_m_s: [0.0, 0.0, 0.0]
  euler_rad: [0.0, 0.0, 0.0]
events:
  - {t_s: 20.0, mass_kg: 0.25}
  - {t_s: 40.0, mass_kg: 0.30}
