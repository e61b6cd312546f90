# The paper's vehicle (Sec. V) with ideal actuators: no lag, no limits, no ground.
# Source of every number: the paper's simulation study (Sec. V), except where marked. It is
# the zoo's reference vehicle (docs/plants.md) and what `offboard repro` flies, so it keeps
# the paper's idealisations (no ground, limits, rotors or mass step: the reproduced numbers
# must not change); paper_sitl.yaml is the same vehicle with a ground and finite limits for
# the MAVLink SITL, paper_cargo.yaml the same with the paper's mass steps.
name: paper
mass_kg: 0.2                          # Sec. V: m
j_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]     # Sec. V: J = diag(...)
b_v_m_s2: [0.1, 0.2, 0.3]             # Sec. V: the constant disturbance b_v
g_m_s2: 9.8                           # Sec. V: g
physics_rate_hz: 1000                 # our choice: RK4 at 1 kHz (sitl.dynamics)
initial:              # at rest, level, at the origin (our choice)
  pos_ned_m: [0.0, 0.0, 0.0]
  vel_ned_m_s: [0.0, 0.0, 0.0]
  euler_rad: [0.0, 0.0, 0.0]
