# A DJI F450-class quadrotor: 1.5 kg, 10-inch props, ~50 ms motors, PX4's default rate gains.
# Sources:
#   [DJI] DJI Flame Wheel F450 specification as DJI publishes it: 450 mm diagonal
#         wheelbase, takeoff weight 800-1600 g.
#   [IR]  PX4 SITL's Iris (PX4-SITL_gazebo-classic models/iris/iris.sdf.jinja, commit
#         032df71): mass 1.5 kg, inertia [0.029125, 0.029125, 0.055225], 10-inch props
#         (radius 0.128 m), motorConstant kf 5.84e-6 N/(rad/s)^2, maxRotVelocity 1100 rad/s,
#         momentConstant 0.06 m, rotorDragCoefficient 1.75e-4 N/(m/s)/(rad/s) per rotor.
#   [SIH] PX4 simulator_sih sih_params.c (commit 039af95): SIH_T_TAU 0.05 s.
#   [PX4] PX4 mc_rate_control_params.yaml (commit 0227117): MC_ROLLRATE_P 0.15, _I 0.2,
#         _D 0.003, MC_RR_INT_LIM 0.3; yaw P 0.2, I 0.1, D 0, MC_YR_INT_LIM 0.3.
#   [CA]  PX4 ControlAllocationPseudoInverse normalisation: 1 unit = 2 arm T_rotor_max
#         (roll, pitch), = (km/kf) T_max (yaw) on a quad X.
name: f450
description: F450-class, 1.5 kg, T/W 1.9, 50 ms rotors, PX4 default rate gains
mass_kg: 1.5                              # [IR] mass; within [DJI]'s takeoff weight
j_kg_m2: [0.029125, 0.029125, 0.055225]   # [IR] (the Iris is a little larger: an upper estimate)
b_v_m_s2: [0.0, 0.0, 0.0]
g_m_s2: 9.81
physics_rate_hz: 1000
ground: true
actuators:
  model: rotors
  thrust_max_n: 28.27                     # [IR] 4 kf w_max^2 = 4 x 5.84e-6 x 1100^2: T/W 1.92
  rotors:
    arm_m: 0.225                          # [DJI] 450 mm / 2
    rotor_tau_s: 0.05                     # [SIH] SIH_T_TAU (the issue's ~50 ms)
    yaw_torque_per_thrust_m: 0.06         # [IR] momentConstant
    idle_frac: 0.05                       # motors spin at idle when armed (5 % of w_max, our choice)
  # [IR] rotor drag 1.75e-4 per rotor in the rotor plane x hover speed w_h = 793.7 rad/s x 4
  drag_n_s_m: [0.556, 0.556, 0.0]
  # [CA]: 2 x 0.225 m x 7.066 N = 3.180 N m; 0.06 m x 28.27 N = 1.696 N m
  torque_max_nm: [3.180, 3.180, 1.696]
  thrust_curve: {kind: linear}
autopilot:
  dialect: px4
  hover_mass_kg: 1.5
initial:
  pos_ned_m: [0.0, 0.0, 0.0]
rate_loop:                                # [PX4] defaults x torque_max / J
  kp: [16.38, 16.38, 6.1419]
  ki: [21.84, 21.84, 3.071]
  kd: [0.3275, 0.3275, 0.0]
  int_lim: [32.75, 32.75, 9.2129]
events:
  - {after_takeoff_s: 25.0, mass_kg: 1.95}   # +30 % mass 25 s after lift-off
