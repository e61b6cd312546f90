# The paper's cargo scenario (Sec. V, Figs. 4-5: the case i path, the vehicle picking up
# cargo at 20 s and 40 s) with the cargo swept from nothing to +60 % of the 0.2 kg vehicle,
# flown by each controller at 250 Hz against the 1 kHz plant. The paper's own cargo is the
# +50 % point (0.25 kg, then 0.30 kg). Above 0.30 kg the true mass leaves the mission's
# [m_min_kg, m_max_kg] = [0.1, 0.3] kg: the adaptive law's estimate is projected onto it.
#   offboard campaign configs/campaigns/paper_cargo_sweep.yaml --out out/cargo_sweep
name: paper_cargo_sweep
description: >-
  The paper's cargo scenario, cargo swept 0 to +60 % of the vehicle's 0.2 kg (two equal
  steps, at 20 s and 40 s), each controller, controller 250 Hz, physics 1 kHz.
mission: missions/paper_cargo.yaml   # relative to this file, else the package configs
plant: plants/paper_cargo.yaml
controllers: [backstepping, nonadaptive, se3, cascade]
seeds: 1                              # nothing is drawn: one flight per point
overrides:
  mission.controller.rate_hz: 250
parameters:
  # the two steps together: [final mass, mass after the first step] per point
  - name: final_mass_kg
    keys: ["plant.events[1].mass_kg", "plant.events[0].mass_kg"]  # quoted: [ ] in a [list]
    grid:
      - [0.20, 0.20]   #   0 %
      - [0.22, 0.21]   # +10 %
      - [0.24, 0.22]   # +20 %
      - [0.26, 0.23]   # +30 %
      - [0.28, 0.24]   # +40 %
      - [0.30, 0.25]   # +50 %: the paper's
      - [0.32, 0.26]   # +60 %
