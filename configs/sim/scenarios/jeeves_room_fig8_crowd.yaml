# Jeeves in the room (spin + figure-eight + spin) as real robots record it: three people walking
# through the room, three wheel-slip bursts, 2 % of the clouds and 1 % of the /odom, /tf and
# /joint_states messages lost, and a LiDAR without the per-point time field (still motion-distorted).
# The people walk beside the figure-eight (whose footprint spans x -1.3..1.3 m, y -2.2..2.2 m), in
# view of every sensor at some time. Sensor rates and resolutions as jeeves_room_fig8_rep120.
# The truth file's scenario.faults lists the people, the slip bursts and the lost messages.
name: jeeves_room_fig8_crowd
description: room figure-eight with 3 walking people, 3 wheel-slip bursts, lost messages, LiDAR without point times
world: room
robot: jeeves
motion: room_fig8
seed: 1
formats: [mcap]
truth_rate_hz: 50.0
world_overrides:
  people:
    - {name: walker_west, start_xy_m: [-2.0, -2.2], end_xy_m: [-2.0, 1.5], speed_mps: 1.1, pause_s: 1.0}
    - {name: walker_east, start_xy_m: [1.7, -2.4], end_xy_m: [1.7, 0.4], speed_mps: 0.9, start_s: 4.0, pause_s: 2.0,
       radius_m: 0.22, height_m: 1.65}
    - {name: walker_south, start_xy_m: [-3.0, -2.6], end_xy_m: [2.5, -2.6], speed_mps: 1.3, start_s: 2.0,
       reflectivity: 0.35}
robot_overrides:
  drive:
    drop_fraction: 0.01
    slip_bursts:
      - {start_s: 3.0, duration_s: 0.5, left_frac: 0.25, right_frac: 0.0}
      - {start_s: 14.0, duration_s: 0.8, left_frac: 0.0, right_frac: 0.3}
      - {start_s: 24.0, duration_s: 0.6, left_frac: 0.2, right_frac: 0.15}
  sensors:
    re05: {rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125, point_time_field: false, drop_fraction: 0.02}
    kinect: {rate_hz: 5.0, resolution: [40, 30], drop_fraction: 0.02}
    xtion: {rate_hz: 5.0, resolution: [32, 24], drop_fraction: 0.02}
