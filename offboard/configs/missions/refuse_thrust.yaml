# A valid mission the pre-flight check refuses: the paper's gains and case i path on a
# vehicle declared to give at most 4 N. The rigorous thrust bound is about 6.8 N (even
# the paper's (28) is 5.04 N), so `offboard` must refuse to fly it, naming the numbers.
name: refuse_thrust
description: paper gains on a 4 N vehicle; the preflight check refuses it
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
  delta: 0.05
  g_m_s2: 9.8
vehicle:
  m_min_kg: 0.1
  m_max_kg: 0.3
  bbar_m_s2: 1.0
  j_nominal_kg_m2: [6.5e-4, 6.5e-4, 1.3e-3]
  thrust_max_n: 4.0          # below the rigorous bound: refused
trajectory:
  type: lissajous
  ax_m: 2.0
  ay_m: 2.0
  az_m: -1.5
  wx_rad_s: 0.3
  wy_rad_s: 0.2
  tilt_rad: 0.15707963267948966   # pi/20
