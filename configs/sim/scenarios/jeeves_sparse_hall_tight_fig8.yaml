# The sparse hall (walls 2 and 12 m off, few planes) from 1 m inside its west end: a tight
# figure-eight. The LiDAR's own odometry disagrees with the wheels on most sweeps here, so the
# wheels deskew them through the log's guess (41 mm / 2.7 deg off) while the robot turns:
# frontend.reseed.turning_sweep_rad measures them again from the solution.
name: jeeves_sparse_hall_tight_fig8
description: sparse hall, figure-eight of radius 0.6 m; a 4 Hz LiDAR whose turning sweeps the wheels deskew
world: sparse_hall
robot: jeeves
motion: tight_figure_eight
seed: 5002
start_pose: {xy_m: [-17.0, 0.0], yaw_rad: 0.0}
formats: [mcap]
truth_rate_hz: 50.0
robot_overrides:
  sensors:
    re05: {rate_hz: 4.0, azimuth_steps: 200, quantum_m: 0.001953125}
    kinect: {rate_hz: 5.0, resolution: [40, 30]}
    xtion: {rate_hz: 5.0, resolution: [32, 24]}
