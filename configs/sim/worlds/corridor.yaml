# A long, featureless corridor: 30 m x 2 m inside, 2.6 m high, with a ceiling. Only door frames and
# a bench break the walls: translation along the corridor is nearly unobservable from the walls.
name: corridor
description: 30 m x 2 m x 2.6 m corridor with ceiling, door frames and one bench
floor: {size_m: [34.0, 4.0], reflectivity: 0.3}
ceiling: {height_m: 2.6, reflectivity: 0.7}
enclosure: {size_m: [30.0, 2.0], height_m: 2.6, thickness_m: 0.15, reflectivity: 0.6}
start_pose: {xy_m: [-13.0, 0.0], yaw_rad: 0.0}
objects:
  - {type: box, name: door_frame_1, center_m: [-9.0, 0.97, 1.05], size_m: [0.1, 0.06, 2.1]}
  - {type: box, name: door_frame_2, center_m: [-1.0, -0.97, 1.05], size_m: [0.1, 0.06, 2.1]}
  - {type: box, name: door_frame_3, center_m: [7.0, 0.97, 1.05], size_m: [0.1, 0.06, 2.1]}
  - {type: box, name: bench, center_m: [4.0, -0.8, 0.225], size_m: [1.5, 0.35, 0.45], reflectivity: 0.4}
