# Crazyflie 2.x (30 g nano quadrotor), the vehicle of issue 10 ("Flies vehicles it was not
# tuned on"): rotor speeds lag their commands by 72 ms, thrust ~ speed^2, rotor drag, and a
# P-only body-rate loop. Sources:
#   [RP]  RotorPy, rotorpy/vehicles/crazyflie_params.py (github.com/spencerfolk/rotorpy,
#         commit 2499cab), which takes its rotor constants from [JF].
#   [JF]  J. Foerster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter",
#         BSc thesis, ETH Zurich (IDSC), 2015.
#   [RPM] RotorPy, rotorpy/vehicles/multirotor.py, control abstraction cmd_ctbr:
#         wdot_cmd = -k_w (w - w_cmd), moment = J wdot_cmd (a P-only rate loop).
# The issue fixes: mass 0.030 kg, inertia [1.43e-5, 1.43e-5, 2.89e-5], 0.575 N maximum
# collective thrust, 72 ms rotor lag, angular acceleration = 200 1/s x rate error.
name: crazyflie
description: Crazyflie 2.x, 30 g, 72 ms rotor lag, P-only rate loop (issue 10)
mass_kg: 0.030                            # [RP] 'mass' (the issue's 30 g)
j_kg_m2: [1.43e-5, 1.43e-5, 2.89e-5]      # [RP] Ixx, Iyy, Izz (the issue's inertia)
b_v_m_s2: [0.0, 0.0, 0.0]                 # no constant disturbance (the paper's b_v is not this vehicle's)
g_m_s2: 9.81                              # [RP] self.g
physics_rate_hz: 1000
ground: true
actuators:
  model: rotors
  # 4 kf w_max^2 = 4 x 2.3e-8 N/(rad/s)^2 x (2500 rad/s)^2 = 0.575 N   [RP] k_eta, rotor_speed_max
  thrust_max_n: 0.575
  rotors:
    arm_m: 0.043                          # [RP] d (centre to rotor), X configuration
    rotor_tau_s: 0.072                    # [RP] tau_m, "motor response time" (the issue's 72 ms)
    yaw_torque_per_thrust_m: 0.03391      # km/kf = 7.8e-10 / 2.3e-8   [RP] k_m, k_eta from [JF]
    idle_frac: 0.0                        # [RP] rotor_speed_min = 0
  # rotor drag [RP] k_d = 10.2506e-7 kg/rad (in-plane), k_z = 7.553e-7 kg/rad (axial), per
  # rotor times its speed; linearised at hover, w_h = sqrt(m g / (4 kf)) = 1788.6 rad/s:
  # d = k * 4 w_h = [7.33e-3, 7.33e-3, 5.40e-3] N/(m/s)
  drag_n_s_m: [7.33e-3, 7.33e-3, 5.40e-3]
  # the largest torques of the geometry (two rotors at w_max, two stopped):
  # (arm / sqrt 2) T_max / 2 = 8.74e-3 N m; (km/kf) T_max / 2 = 9.75e-3 N m
  torque_max_nm: [8.74e-3, 8.74e-3, 9.75e-3]
  thrust_curve: {kind: linear}            # the SITL's normalised thrust maps linearly to N
autopilot:
  dialect: px4
  hover_mass_kg: 0.030                    # what the autopilot's own hold / land modes believe
initial:
  pos_ned_m: [0.0, 0.0, 0.0]
rate_loop:                                # [RPM] with k_w = 200 1/s (the issue), on all axes
  kp: [200.0, 200.0, 200.0]
  ki: [0.0, 0.0, 0.0]
  kd: [0.0, 0.0, 0.0]
  int_lim: [0.0, 0.0, 0.0]
  j_ap_kg_m2: null                        # the true inertia: tau = J x 200 x (w_sp - w)
events:
  - {after_takeoff_s: 25.0, mass_kg: 0.039}  # +30 % mass 25 s after lift-off (scores m_hat)
