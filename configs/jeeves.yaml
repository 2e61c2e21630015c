# Jeeves: Segway RMP 200 base with an Ocular RE05 scanning LiDAR, a Kinect One and an Asus Xtion Pro.
# Topics and frames are those `calibtool simulate` writes for the Jeeves robot (configs/sim/robots/).
robot:
  base_frame: base_link
  odom_frame: odom
  odometry:
    model: twist_scale          # nav_msgs/Odometry on /odom; bias = linear and angular scale
    topic: /odom
    joint_state_topic: /joint_states
    diff_drive:                 # nominal RMP 200 wheel geometry (model diff_drive; the track also sizes twist_scale's turn drift)
      left_joint: left_wheel_joint
      right_joint: right_wheel_joint
      wheel_radius_m: 0.2413
      track_width_m: 0.5382
    prior_sigma_scale: 0.05
    prior_sigma_geometry_m: 0.01
sensors:
  - name: re05
    topic: /re05/points
    type: lidar
    frame_id: re05_link
    initial_guess: {source: tf}           # the hand-measured /tf_static of the log
    prior_sigma: {translation_m: 0.2, rotation_rad: 0.2}
  - name: kinect
    topic: /kinect/depth/points
    type: rgbd
    frame_id: kinect_depth_optical_frame  # optical frame: z forward, x right, y down
    initial_guess: {source: tf}
    prior_sigma: {translation_m: 0.2, rotation_rad: 0.2}
  - name: xtion
    topic: /xtion/depth/points
    type: rgbd
    frame_id: xtion_depth_optical_frame
    initial_guess: {source: tf}
    prior_sigma: {translation_m: 0.2, rotation_rad: 0.2}
