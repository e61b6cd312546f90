# The plant zoo (docs/plants.md: crazyflie, racer250, f450, heavy_lift, each with its own
# mission) flown by each controller with a spread of the vehicle around its file: mass
# +-10 %, inertia +-20 %, a constant disturbance up to 0.3 m/s^2 per axis, the rotors'
# time constant 0.7x to 1.5x. A seed draws the same factors for every vehicle and
# controller, so the controllers are compared on the same vehicles.
#   offboard campaign configs/campaigns/zoo_spread.yaml --out out/zoo
name: zoo_spread
description: >-
  The plant zoo (crazyflie, racer250, f450, heavy_lift, each with its own mission) with
  mass, inertia, disturbance and rotor-lag spread, each controller, 8 seeds.
vehicles:
  - {name: crazyflie, mission: missions/crazyflie.yaml, plant: plants/crazyflie.yaml}
  - {name: racer250, mission: missions/racer250.yaml, plant: plants/racer250.yaml}
  - {name: f450, mission: missions/f450.yaml, plant: plants/f450.yaml}
  - {name: heavy_lift, mission: missions/heavy_lift.yaml, plant: plants/heavy_lift.yaml}
controllers: [backstepping, nonadaptive, se3, cascade]
seeds: 8
parameters:
  - key: plant.mass_kg
    scale: [0.9, 1.1]
  - key: plant.j_kg_m2
    scale: [0.8, 1.2]
  - key: plant.b_v_m_s2
    uniform: [-0.3, 0.3]
  - key: plant.actuators.rotors.rotor_tau_s
    scale: [0.7, 1.5]
