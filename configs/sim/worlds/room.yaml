# An office room: 8 m x 6 m inside, 3 m high, with a ceiling, furniture boxes, a pillar and a
# whiteboard. Floor at z = 0 (world frame); the robot starts in the middle facing +x.
name: room
description: 8 x 6 x 3 m room with ceiling, furniture and a pillar
floor: {size_m: [12.0, 10.0], reflectivity: 0.3}
ceiling: {height_m: 3.0, reflectivity: 0.7}
enclosure: {size_m: [8.0, 6.0], height_m: 3.0, thickness_m: 0.15, reflectivity: 0.6}
start_pose: {xy_m: [0.0, 0.0], yaw_rad: 0.0}
objects:
  - {type: box, name: table, center_m: [3.0, 2.0, 0.375], size_m: [1.2, 0.8, 0.75], reflectivity: 0.45}
  - {type: box, name: shelf, center_m: [-3.6, -2.0, 0.9], size_m: [0.4, 1.6, 1.8], reflectivity: 0.5}
  - {type: box, name: cabinet, center_m: [3.4, -2.3, 0.5], size_m: [0.6, 1.0, 1.0],
     rotation_rpy_rad: [0.0, 0.0, 0.3], reflectivity: 0.55}
  - {type: box, name: crate, center_m: [-2.5, 2.3, 0.25], size_m: [0.5, 0.5, 0.5],
     rotation_rpy_rad: [0.0, 0.0, 0.6], reflectivity: 0.4}
  - {type: cylinder, name: pillar, base_center_m: [2.1, 1.0, 0.0], radius_m: 0.2, height_m: 3.0, reflectivity: 0.6}
  - {type: plane, name: whiteboard, center_m: [0.0, 2.95, 1.5], normal: [0.0, -1.0, 0.0], size_m: [2.0, 1.0],
     reflectivity: 0.9}
