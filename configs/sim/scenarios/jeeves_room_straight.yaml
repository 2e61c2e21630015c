# Sample log: straight lines only (forward and back), DEGENERATE on purpose: the sensors' rotation
# offsets and lever arms (x, y, yaw) and the track width are unobservable; only the wheel scale and,
# from the floor, z, roll and pitch are. Written as MCAP and as a ROS 1 bag.
name: jeeves_room_straight
description: room, straight back-and-forth only; degenerate on purpose
world: room
robot: jeeves
motion: straight
seed: 2
formats: [mcap, bag]
compression_level: 19
bag_compression: bz2
truth_rate_hz: 50.0
start_pose: {xy_m: [-2.0, -0.5], yaw_rad: 0.0}
robot_overrides:
  sensors:
    re05: {rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125}
    kinect: {rate_hz: 5.0, resolution: [40, 30]}
    xtion: {rate_hz: 5.0, resolution: [32, 24]}
