# Sample log: Jeeves in the room with good excitation (full spin, figure-eight, half spin).
# Sensor rates and resolutions are reduced from the robot file so the committed log stays small.
name: jeeves_room_fig8
description: room, spin + figure-eight + spin; every parameter observable
world: room
robot: jeeves
motion: room_fig8
seed: 1
formats: [mcap]
compression_level: 19
truth_rate_hz: 50.0
robot_overrides:
  sensors:
    re05: {rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125}
    kinect: {rate_hz: 5.0, resolution: [40, 30]}
    xtion: {rate_hz: 5.0, resolution: [32, 24]}
