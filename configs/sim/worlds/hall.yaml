# A large hall: 30 m x 20 m inside, 6 m high. Walls are mostly out of the depth cameras' range
# (<= 4.5 m): away from the pillars and crates they see only the floor.
name: hall
description: 30 x 20 x 6 m hall with a ceiling, four pillars and a few crates
floor: {size_m: [34.0, 24.0], reflectivity: 0.3}
ceiling: {height_m: 6.0, reflectivity: 0.7}
enclosure: {size_m: [30.0, 20.0], height_m: 6.0, thickness_m: 0.3, reflectivity: 0.6}
start_pose: {xy_m: [0.0, 0.0], yaw_rad: 0.0}
objects:
  - {type: cylinder, name: pillar_ne, base_center_m: [7.5, 5.0, 0.0], radius_m: 0.3, height_m: 6.0}
  - {type: cylinder, name: pillar_nw, base_center_m: [-7.5, 5.0, 0.0], radius_m: 0.3, height_m: 6.0}
  - {type: cylinder, name: pillar_se, base_center_m: [7.5, -5.0, 0.0], radius_m: 0.3, height_m: 6.0}
  - {type: cylinder, name: pillar_sw, base_center_m: [-7.5, -5.0, 0.0], radius_m: 0.3, height_m: 6.0}
  - {type: box, name: crate_1, center_m: [11.0, -7.0, 0.6], size_m: [1.2, 1.2, 1.2], rotation_rpy_rad: [0, 0, 0.4]}
  - {type: box, name: crate_2, center_m: [-12.0, 8.0, 0.5], size_m: [2.0, 1.0, 1.0]}
  - {type: box, name: crate_3, center_m: [3.0, 7.5, 0.4], size_m: [0.8, 0.8, 0.8], rotation_rpy_rad: [0, 0, 1.0]}
