# Jeeves's base (robots/jeeves.yaml: the same drive, wheel bias and frames) carrying only a low-cost
# 360 deg 2D laser scanner (RPLIDAR-like) on top of the base: 1 deg increment (360 beams), 0.15-5 m,
# 5 Hz, sensor_msgs/LaserScan on /scan. Jeeves's three 3D sensors are removed (null).
name: laser2d_base
description: Jeeves's base with a low-cost 360 deg 2D laser scanner only
extends: jeeves
sensors:
  re05: null
  kinect: null
  xtion: null
  laser:
    type: laser2d
    preset: lowcost_360             # rate_hz 5, fov_deg 360, increment_deg 1, range_m [0.15, 5]
    topic: /scan
    frame_id: laser_link
    mount: {translation_m: [0.10, 0.0, 0.42], rotation_rpy_rad: [0.0, 0.0, 0.0]}
    time_offset_s: 0.02
