# Sample log: a 2 m wide, 30 m long corridor with few features; drive, turn around, drive back.
name: jeeves_corridor
description: corridor shuttle with a 180 deg spin; translation along the corridor weakly constrained
world: corridor
robot: jeeves
motion: corridor_shuttle
seed: 3
formats: [mcap]
compression_level: 19
truth_rate_hz: 50.0
robot_overrides:
  sensors:
    re05: {rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125}
    kinect: {rate_hz: 5.0, resolution: [40, 30]}
    xtion: {rate_hz: 5.0, resolution: [32, 24]}
