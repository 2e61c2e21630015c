# Jeeves in the room (spin + figure-eight + spin) with sensor clock offsets: each sensor's header
# stamps run late (+) or early (-) against the odometry clock; the truth's time_offset_s is minus that.
# Sensor rates and resolutions are reduced from the robot file so the committed log stays small.
name: jeeves_room_fig8_clocks
description: room figure-eight, sensor header stamps late by +35, -50, +20 ms (a late driver, USB latency)
world: room
robot: jeeves
motion: room_fig8
seed: 1
formats: [mcap]
compression_level: 19
truth_rate_hz: 50.0
robot_overrides:
  sensors:
    re05: {stamp_error_s: 0.035, rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125}
    kinect: {stamp_error_s: -0.050, rate_hz: 5.0, resolution: [40, 30]}
    xtion: {stamp_error_s: 0.020, rate_hz: 5.0, resolution: [32, 24]}
