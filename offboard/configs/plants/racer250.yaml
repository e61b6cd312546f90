# A 250 mm racing quadrotor (5-inch props): light, T/W ~6, fast motors. Sources:
#   [AG]  Agilicious (Foehn et al., "Agilicious: Open-source and open-hardware agile
#         quadrotor for vision-based flight", Science Robotics 7(67), 2022), its quadrotor
#         as parameterised for RotorPy (rotor positions (+-0.075, +-0.10) m, J, tau_m, kappa,
#         rotor speeds, rotor drag k_d and k_z).
#   [PX4] PX4-Autopilot src/modules/mc_rate_control/mc_rate_control_params.yaml (commit
#         0227117): MC_ROLLRATE_P 0.15, _I 0.2, _D 0.003, MC_RR_INT_LIM 0.3, yaw P 0.2,
#         I 0.1, D 0, MC_YR_INT_LIM 0.3 (the output is normalised torque).
#   [CA]  PX4 ControlAllocationPseudoInverse (normalised torque 1 on a quad X moves each
#         rotor by 1/sqrt 2 of its full thrust in roll / pitch and by all of it in yaw):
#         1 unit = 2 arm T_rotor_max (roll, pitch), = (km/kf) T_max (yaw).
#   [BR]  the issue's brief for this class: ~0.5-0.6 kg, 4 x ~8 N, 20-30 ms motors.
name: racer250
description: 250 mm racer, 0.55 kg, T/W 5.9, 25 ms rotors, PX4 default rate gains
mass_kg: 0.55                             # [BR] all-up with a 4S pack
# [AG] J = [2.5e-3, 2.1e-3, 4.3e-3] kg m^2 at 0.752 kg on the same 0.125 m arm, scaled by
# mass (0.55 / 0.752)
j_kg_m2: [1.83e-3, 1.54e-3, 3.14e-3]
b_v_m_s2: [0.0, 0.0, 0.0]
g_m_s2: 9.81
physics_rate_hz: 1000
ground: true
actuators:
  model: rotors
  thrust_max_n: 32.0                      # [BR] 4 x 8 N static thrust at full speed: T/W 5.9
  rotors:
    arm_m: 0.125                          # 250 mm motor-to-motor diagonal / 2; [AG] hypot(0.075, 0.10)
    rotor_tau_s: 0.025                    # [BR] 20-30 ms ([AG] tau_m 33 ms on its larger props)
    yaw_torque_per_thrust_m: 0.022        # [AG] kappa
    idle_frac: 0.05                       # [AG] rotor_speed_min / max = 150 / 2800
  # rotor drag [AG] k_d = 1.19e-4, k_z = 2.32e-4 kg/rad per rotor times its speed; at hover
  # (kf = 8 N / 2800^2, w_h = 1150 rad/s): d = k * 4 w_h
  drag_n_s_m: [0.547, 0.547, 1.067]
  # PX4's torque normalisation [CA]: 2 x 0.125 m x 8 N = 2.0 N m; 0.022 m x 32 N = 0.704 N m
  # (the geometry gives at most 1.41 and 0.35 N m: a full normalised command saturates)
  torque_max_nm: [2.0, 2.0, 0.704]
  thrust_curve: {kind: linear}
autopilot:
  dialect: px4
  hover_mass_kg: 0.55
initial:
  pos_ned_m: [0.0, 0.0, 0.0]
rate_loop:
  # [PX4] defaults in the plant's units: gain x torque_max / J (so the MAVLink SITL serves
  # MC_ROLLRATE_P 0.15 etc.); e.g. roll kp = 0.15 x 2.0 / 1.83e-3 = 163.93 1/s
  kp: [163.93, 194.81, 44.84]
  ki: [218.58, 259.74, 22.42]
  kd: [3.2787, 3.8961, 0.0]
  int_lim: [327.87, 389.61, 67.26]
events:
  - {after_takeoff_s: 25.0, mass_kg: 0.715}  # +30 % mass 25 s after lift-off
