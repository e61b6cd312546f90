# The four controllers through the bundled MAVLink SITL in lockstep (issue 13: "the three
# controllers fly the paper case i and the cargo scenario ... through the SITL"): the
# paper's case i path with no cargo, and with the paper's cargo (0.25 kg at 20 s, 0.30 kg
# at 40 s), in both outputs; each run takes off from the ground, flies 60 s and lands.
#   offboard campaign configs/campaigns/baselines_link.yaml --link --out out/baselines_link
# Offline (without --link) it gives the same scenarios with no take-off: the link's cost.
name: baselines_link
description: >-
  Each controller through the MAVLink SITL in lockstep, both outputs: case i without cargo
  and the paper's cargo scenario (0.2 -> 0.25 -> 0.30 kg), controller 250 Hz, physics 1 kHz.
mission: missions/paper_cargo.yaml
plant: plants/paper_cargo.yaml
controllers: [backstepping, nonadaptive, se3, cascade]
seeds: 1
overrides:
  mission.controller.rate_hz: 250
parameters:
  - name: final_mass_kg
    keys: ["plant.events[1].mass_kg", "plant.events[0].mass_kg"]
    grid:
      - [0.20, 0.20]   # case i: no cargo
      - [0.30, 0.25]   # the paper's cargo
  - key: mission.controller.output
    grid: [torque, rate]
report: {worst: 2}
