# Jeeves in the room (spin + figure-eight + spin), REP-120 frames: base_link at the axle 0.12 m above
# the floor, base_footprint -> base_link in /tf_static and the odometry given for base_footprint;
# sensor header stamps late (+) or early (-) against the odometry clock as in jeeves_room_fig8_clocks.
# Sensor rates and resolutions are reduced from the robot file so the committed log stays small.
name: jeeves_room_fig8_rep120
description: room figure-eight, base_link 0.12 m above the floor (REP-120 base_footprint), clock offsets +35, -50, +20 ms
world: room
robot: jeeves
motion: room_fig8
seed: 1
formats: [mcap]
compression_level: 19
truth_rate_hz: 50.0
robot_overrides:
  base_link_height_m: 0.12
  footprint_frame: base_footprint
  sensors:
    re05: {stamp_error_s: 0.035, rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125}
    kinect: {stamp_error_s: -0.050, rate_hz: 5.0, resolution: [40, 30]}
    xtion: {stamp_error_s: 0.020, rate_hz: 5.0, resolution: [32, 24]}
