# The paper's Sec. V cargo scenario (Figs. 4-5): case i path, mass steps in the plant.
# Gains and bounds are the paper's; delta = 0.05 is our choice (the paper does not state it).
name: paper_cargo
description: adaptive law under cargo mass steps 0.2 -> 0.25 -> 0.30 kg
duration_s: 60
controller:
  kind: backstepping   # or nonadaptive, se3, cascade (docs/baselines.md)
  output: torque
  rate_hz: 1000
  k1: 5.0
  k2: 3.0
  k3: 4.0
  zeta: 0.5
  sigma_max: 1.5
  delta: 0.05          # not given in the paper; our choice
  g_m_s2: 9.8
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
    eps_delta: 0.1     # margin of hbar on Delta = 1/m (1/kg)
    eps_b: 0.05        # margin on each disturbance component (m/s^2)
    eps_beta_frac: 0.05
    j_ratio_min: 0.3   # inertia bounds: 0.3x .. 3x nominal (Remark 4)
    j_ratio_max: 3.0
  yaw:
    mode: none         # the paper leaves tau3 = 0
vehicle:
  m_min_kg: 0.1
  m_max_kg: 0.3
  bbar_m_s2: 1.0
  j_nominal_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
trajectory:
  type: lissajous
  ax_m: 2.0
  ay_m: 2.0
  az_m: -1.5
  wx_rad_s: 0.3
  wy_rad_s: 0.2
  tilt_rad: 0.15707963267948966   # pi/20
