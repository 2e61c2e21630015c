# Jeeves (robots/jeeves.yaml: drive, RE05 LiDAR, Kinect One, Xtion Pro) plus a Hokuyo UTM-30LX-like
# 2D laser scanner low on the front of the base, horizontal: 270 deg field of view centred forward,
# 0.25 deg increment (1081 beams), 0.1-30 m, 40 Hz, sensor_msgs/LaserScan on /scan.
name: jeeves_laser2d
description: Jeeves with a Hokuyo UTM-30LX-like 2D laser scanner at the front
extends: jeeves
sensors:
  laser:
    type: laser2d
    preset: hokuyo_utm30lx          # rate_hz 40, fov_deg 270, increment_deg 0.25, range_m [0.1, 30]
    topic: /scan
    frame_id: laser_link
    mount: {translation_m: [0.32, 0.0, 0.28], rotation_rpy_rad: [0.0, 0.0, 0.0]}
    time_offset_s: 0.005
    range_noise_m: 0.01
    dropout: 0.01
