# The four controllers through the bundled MAVLink SITL in lockstep (issue 13: "the three
# controllers fly the paper case i and the cargo scenario ... through the SITL"): the
# paper's case i path with no cargo, and with the paper's cargo (0.25 kg at 20 s, 0.30 kg
# at 40 s), in both outputs; each run takes off from the ground, flies 60 s and lands.
# The paper's law and the non-adaptive one fly gains: auto here (designed for the SITL's
# rate loop); their paper gains are flown offline (tests/test_baselines.py).
#   offboard campaign configs/campaigns/baselines_link.yaml --link --out out/baselines_link
# Offline (without --link) it gives the same scenarios with no take-off: the link's cost.
name: baselines_link
description: >-
  Each controller through the MAVLink SITL in lockstep, both outputs: case i without cargo
  and the paper's cargo scenario (0.2 -> 0.25 -> 0.30 kg), controller 250 Hz, physics 1 kHz.
mission: missions/paper_cargo.yaml
plant: plants/paper_sitl.yaml            # the paper's vehicle with actuator limits
controllers: [backstepping, nonadaptive, se3, cascade]
seeds: 1
overrides:
  mission.controller.rate_hz: 250
  # 8 N as the zoo's paper vehicle (T/W 4: paper_sitl's 20 N puts the hover below PX4's
  # MPC_THR_MIN 0.12, so the cascade's thrust floor alone lifts the vehicle away)
  mission.vehicle.thrust_max_n: 8.0
  mission.vehicle.torque_max_nm: [1.0, 1.0, 1.0]
  plant.actuators.thrust_max_n: 8.0
  # the paper's law with gains designed for this loop (the paper's own gains, tuned for
  # torque at 1 kHz, ring against the SITL's PX4-like rate loop in rate output: 17 rad/s)
  mission.controller.gains: auto
  mission.vehicle.actuator_tau_s: 0.0              # paper_sitl: ideal motors
  mission.vehicle.rate_loop_pid: [60.0, 100.0, 0.0]  # the SITL's default rate loop
  plant.autopilot.hover_mass_kg: 0.2
  plant.events: [{t_s: 20.0, mass_kg: 0.25}, {t_s: 40.0, mass_kg: 0.30}]  # as paper_cargo
parameters:
  - name: final_mass_kg
    keys: ["plant.events[1].mass_kg", "plant.events[0].mass_kg"]
    grid:
      - [0.20, 0.20]   # case i: no cargo
      - [0.30, 0.25]   # the paper's cargo
  - key: mission.controller.output
    grid: [torque, rate]
report: {worst: 2}
