# A 2.5 kg heavy lifter (650 mm class, 15-inch props): T/W ~2, slow motors. Sources:
#   [X5]  PX4's gz x500 (PX4-gazebo-models): models/x500_base/model.sdf (commit 008216e)
#         2.0 kg, inertia [0.02167, 0.02167, 0.04] kg m^2, rotors at (+-0.174, +-0.174) m
#         (arm 0.246 m); models/x500/model.sdf (commit 0f0e45d) momentConstant 0.016 m.
#   [SIH] PX4 simulator_sih sih_params.c (commit 039af95): SIH_KDV 1.0 N/(m/s).
#   [PX4] PX4 mc_rate_control_params.yaml (commit 0227117): MC_ROLLRATE_P 0.15, _I 0.2,
#         _D 0.003, MC_RR_INT_LIM 0.3; yaw P 0.2, I 0.1, D 0, MC_YR_INT_LIM 0.3.
#   [CA]  PX4 ControlAllocationPseudoInverse normalisation: 1 unit = 2 arm T_rotor_max
#         (roll, pitch), = (km/kf) T_max (yaw) on a quad X.
#   [BR]  the issue's brief for this class: 2.5 kg, slow motors ~100-150 ms, T/W ~2.
name: heavy_lift
description: 650 mm heavy lifter, 2.5 kg, T/W 2.0, 120 ms rotors, PX4 default rate gains
mass_kg: 2.5                              # [BR]
# [X5] scaled to 2.5 kg on a 0.325 m arm: x (2.5 / 2.0) x (0.325 / 0.246)^2 = x 2.18
j_kg_m2: [0.0472, 0.0472, 0.0872]
b_v_m_s2: [0.0, 0.0, 0.0]
g_m_s2: 9.81
physics_rate_hz: 1000
ground: true
actuators:
  model: rotors
  thrust_max_n: 50.0                      # [BR] T/W 2.04: 4 x 12.5 N
  rotors:
    arm_m: 0.325                          # 650 mm motor-to-motor diagonal / 2
    rotor_tau_s: 0.12                     # [BR] 100-150 ms
    yaw_torque_per_thrust_m: 0.016        # [X5] momentConstant
    idle_frac: 0.05                       # motors spin at idle when armed (our choice)
  drag_n_s_m: [1.0, 1.0, 1.0]             # [SIH] SIH_KDV, isotropic
  # [CA]: 2 x 0.325 m x 12.5 N = 8.125 N m; 0.016 m x 50 N = 0.8 N m
  torque_max_nm: [8.125, 8.125, 0.8]
  thrust_curve: {kind: linear}
autopilot:
  dialect: px4
  hover_mass_kg: 2.5
initial:
  pos_ned_m: [0.0, 0.0, 0.0]
rate_loop:                                # [PX4] defaults x torque_max / J
  kp: [25.82, 25.82, 1.8349]
  ki: [34.43, 34.43, 0.9174]
  kd: [0.5164, 0.5164, 0.0]
  int_lim: [51.64, 51.64, 2.7523]
events:
  - {after_takeoff_s: 25.0, mass_kg: 3.25}   # +30 % mass 25 s after lift-off
