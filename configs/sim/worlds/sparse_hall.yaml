# A large empty hall, 40 m x 24 m inside, 6 m high, where the robot starts 2 m from the west wall.
# The LiDAR (30 m) sees the walls and the ceiling from anywhere; the depth cameras (<= 4.5 m and
# <= 3.5 m) see a wall only near the west one: elsewhere they see nothing but the floor.
name: sparse_hall
description: 40 x 24 x 6 m empty hall, the start 2 m from the west wall, two crates far east
floor: {size_m: [44.0, 28.0], reflectivity: 0.3}
ceiling: {height_m: 6.0, reflectivity: 0.7}
enclosure: {size_m: [40.0, 24.0], height_m: 6.0, thickness_m: 0.3, reflectivity: 0.6}
start_pose: {xy_m: [-18.0, 0.0], yaw_rad: 0.0}
objects:
  - {type: box, name: crate_1, center_m: [12.0, -6.0, 0.6], size_m: [1.2, 1.2, 1.2], rotation_rpy_rad: [0, 0, 0.4]}
  - {type: box, name: crate_2, center_m: [14.0, 7.0, 0.5], size_m: [2.0, 1.0, 1.0]}
