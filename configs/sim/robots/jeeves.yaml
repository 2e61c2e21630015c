# Jeeves: a differential-drive base sized like a Segway RMP 200 with a scanning 3D LiDAR (RE05-like)
# on a mast and two depth cameras (Kinect One-like in front, Xtion Pro-like on the left side).
#
# Frames: base_link is on the floor directly below the wheel-axle centre (base_link_height_m: 0),
# x forward, y left, z up; the floor is the plane z = 0 of base_link. Mounts are T_base_body of each
# sensor's body (x forward, y left, z up); depth clouds are in the optical frame (z forward, x right,
# y down), so their published extrinsic is T_base_body @ T_body_optical.
name: jeeves
description: Segway RMP 200-sized differential drive with RE05 LiDAR, Kinect One and Xtion Pro
base_frame: base_link
odom_frame: odom
base_link_height_m: 0.0
footprint_radius_m: 0.4
drive:
  wheel_radius_m: 0.2413           # nominal: what the odometry assumes
  track_width_m: 0.5382
  bias: {left_radius_frac: 0.005, right_radius_frac: -0.003, track_frac: 0.01}   # true = nominal * (1 + frac)
  encoder: {ticks_per_rev: 4096, increment_noise_frac: 0.002}
  left_joint: left_wheel_joint
  right_joint: right_wheel_joint
  rate_hz: 50.0
  odom_topic: /odom
  joint_state_topic: /joint_states
  publish_tf: true
nominal_error: {translation_m: 0.04, rotation_deg: 3.0}   # /tf_static = truth + this, random directions
sensors:
  re05:
    type: lidar
    topic: /re05/points
    frame_id: re05_link
    mount: {translation_m: [0.05, 0.0, 1.15], rotation_rpy_rad: [0.0, 0.0, 0.0]}
    rate_hz: 10.0
    beams: 16
    elevation_deg: [-30.0, 30.0]
    azimuth_steps: 900
    range_m: [0.3, 30.0]
    range_noise_m: 0.012
    dropout: 0.01
  kinect:
    type: rgbd
    topic: /kinect/depth/points
    frame_id: kinect_depth_optical_frame
    optical: true
    mount: {translation_m: [0.30, 0.0, 0.85], rotation_rpy_rad: [0.0, 0.35, 0.0]}
    rate_hz: 8.0
    time_offset_s: 0.013
    fov_deg: [70.0, 60.0]
    resolution: [80, 60]
    range_m: [0.5, 4.5]
    depth_noise_per_m: 0.0015
    dropout: 0.02
  xtion:
    type: rgbd
    topic: /xtion/depth/points
    frame_id: xtion_depth_optical_frame
    optical: true
    mount: {translation_m: [-0.15, 0.20, 0.70], rotation_rpy_rad: [0.0, 0.30, 1.5707963267948966]}
    rate_hz: 8.0
    time_offset_s: 0.037
    fov_deg: [58.0, 45.0]
    resolution: [64, 48]
    range_m: [0.8, 3.5]
    depth_noise_per_m: 0.0028
    dropout: 0.02
