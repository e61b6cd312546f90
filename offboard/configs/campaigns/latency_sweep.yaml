# Link latency: the command reaches the motors 0 to 60 ms late (plant
# actuators.cmd_delay_s, a transport delay), on the paper's cargo scenario at 250 Hz, each
# controller, 4 seeds of disturbance spread (the plant's b_v scaled 0.5x to 1.5x).
#   offboard campaign configs/campaigns/latency_sweep.yaml --out out/latency
name: latency_sweep
description: >-
  Command latency 0-60 ms (plant actuators.cmd_delay_s) on the paper's cargo scenario,
  controller 250 Hz, physics 1 kHz, each controller, 4 seeds of disturbance spread.
mission: missions/paper_cargo.yaml
plant: plants/paper_cargo.yaml
controllers: [backstepping, nonadaptive, se3, cascade]
seeds: 4
overrides:
  mission.controller.rate_hz: 250
parameters:
  - key: plant.actuators.cmd_delay_s
    grid: [0.0, 0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06]
  - key: plant.b_v_m_s2
    scale: [0.5, 1.5]
