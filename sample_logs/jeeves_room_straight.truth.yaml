schema_version: 1
base_frame: base_link
sensors:
  re05:
    frame_id: re05_link
    parent_frame: base_link
    translation_m: [0.05, 0.0, 1.15]
    rotation_rpy_rad: [0.0, 0.0, 0.0]
    quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
    time_offset_s: 0.0
  kinect:
    frame_id: kinect_depth_optical_frame
    parent_frame: base_link
    translation_m: [0.3, 0.0, 0.85]
    rotation_rpy_rad: [-1.9207963267948962, 0.0, -1.5707963267948966]
    quaternion_xyzw: [-0.5794173382492648, 0.5794173382492647, -0.4053092006556688, 0.4053092006556688]
    time_offset_s: 0.0
  xtion:
    frame_id: xtion_depth_optical_frame
    parent_frame: base_link
    translation_m: [-0.15, 0.2, 0.7]
    rotation_rpy_rad: [-1.8707963267948964, 2.220446049250313e-16, 0.0]
    quaternion_xyzw: [-0.8048354510896435, 6.897205031923346e-17, -5.1729037739425095e-17, 0.5934980174097721]
    time_offset_s: 0.0
odometry:
  model: diff_drive
  params: {left_wheel_radius_m: 0.24250649999999996, right_wheel_radius_m: 0.2405761, track_width_m: 0.543582}
  equivalent:
    model: twist_scale
    params: {linear_scale: 1.001, angular_scale: 0.991089108910891, curvature_radpm: -0.014717190782623193}
nominal:
  re05:
    frame_id: re05_link
    parent_frame: base_link
    translation_m: [0.07768888551607538, 0.02272369654400466, 1.1678033489617448]
    rotation_rpy_rad: [-0.01565476179406764, -0.034361916717769336, 0.03654566479603253]
    quaternion_xyzw: [-0.007510936979580773, -0.01731971668839757, 0.018134107704419096, 0.9996573249755574]
  kinect:
    frame_id: kinect_depth_optical_frame
    parent_frame: base_link
    translation_m: [0.33897662923143784, 0.008990016143125895, 0.8499554634828539]
    rotation_rpy_rad: [-1.8712753119604972, -0.015779112339997736, -1.5648264412240187]
    quaternion_xyzw: [-0.5741838123663295, 0.5641661184520491, -0.4227671194899063, 0.4162901669333823]
  xtion:
    frame_id: xtion_depth_optical_frame
    parent_frame: base_link
    translation_m: [-0.1250232184685963, 0.21424562659679805, 0.7278068787748126]
    rotation_rpy_rad: [-1.8276185329883248, 0.01711647011481543, 0.02454703050832574]
    quaternion_xyzw: [-0.7918114399573402, -0.00449166385713215, 0.01427151367948593, 0.6105823387601171]
trajectory_tum: jeeves_room_straight.trajectory.tum
scenario:
  name: jeeves_room_straight
  world: room
  robot: jeeves
  motion: straight
  duration_s: 19.5
  requested_duration_s: null
  format: mcap
  start_time_ns: 1700000000000000000
  truth_rate_hz: 50.0
  odom_in_world:
    translation_m: [-2.0, -0.5, 0.0]
    rotation_rpy_rad: [0.0, 0.0, 0.0]
  floor_z_in_base_m: 0.0
  calibtool_version: 0.1.0
  nominal_odometry:
    model: diff_drive
    params: {left_wheel_radius_m: 0.2413, right_wheel_radius_m: 0.2413, track_width_m: 0.5382}
  effective:
    world:
      name: room
      description: 8 x 6 x 3 m room with ceiling, furniture and a pillar
      floor:
        size_m: [12.0, 10.0]
        center_m: [0.0, 0.0]
        reflectivity: 0.3
      ceiling: {height_m: 3.0, size_m: null, center_m: null, reflectivity: 0.7}
      enclosure:
        size_m: [8.0, 6.0]
        height_m: 3.0
        center_m: [0.0, 0.0]
        thickness_m: 0.15
        reflectivity: 0.6
      objects:
      - type: box
        name: table
        center_m: [3.0, 2.0, 0.375]
        size_m: [1.2, 0.8, 0.75]
        rotation_rpy_rad: [0.0, 0.0, 0.0]
        reflectivity: 0.45
      - type: box
        name: shelf
        center_m: [-3.6, -2.0, 0.9]
        size_m: [0.4, 1.6, 1.8]
        rotation_rpy_rad: [0.0, 0.0, 0.0]
        reflectivity: 0.5
      - type: box
        name: cabinet
        center_m: [3.4, -2.3, 0.5]
        size_m: [0.6, 1.0, 1.0]
        rotation_rpy_rad: [0.0, 0.0, 0.3]
        reflectivity: 0.55
      - type: box
        name: crate
        center_m: [-2.5, 2.3, 0.25]
        size_m: [0.5, 0.5, 0.5]
        rotation_rpy_rad: [0.0, 0.0, 0.6]
        reflectivity: 0.4
      - type: cylinder
        name: pillar
        base_center_m: [2.1, 1.0, 0.0]
        radius_m: 0.2
        height_m: 3.0
        segments: 32
        reflectivity: 0.6
      - type: plane
        name: whiteboard
        center_m: [0.0, 2.95, 1.5]
        normal: [0.0, -1.0, 0.0]
        size_m: [2.0, 1.0]
        reflectivity: 0.9
      start_pose:
        xy_m: [0.0, 0.0]
        yaw_rad: 0.0
    robot:
      name: jeeves
      description: Segway RMP 200-sized differential drive with RE05 LiDAR, Kinect One and Xtion Pro
      base_frame: base_link
      odom_frame: odom
      base_link_height_m: 0.0
      footprint_frame: null
      footprint_radius_m: 0.4
      drive:
        wheel_radius_m: 0.2413
        track_width_m: 0.5382
        bias: {left_radius_frac: 0.005, right_radius_frac: -0.003, track_frac: 0.01}
        encoder: {ticks_per_rev: 4096, increment_noise_frac: 0.002}
        left_joint: left_wheel_joint
        right_joint: right_wheel_joint
        rate_hz: 50.0
        odom_topic: /odom
        joint_state_topic: /joint_states
        publish_tf: true
      nominal_error: {translation_m: 0.04, rotation_deg: 3.0}
      sensors:
        re05:
          topic: /re05/points
          frame_id: re05_link
          mount:
            translation_m: [0.05, 0.0, 1.15]
            rotation_rpy_rad: [0.0, 0.0, 0.0]
          rate_hz: 4.0
          time_offset_s: 0.0
          stamp_error_s: 0.0
          range_m: [0.3, 30.0]
          dropout: 0.01
          quantum_m: 0.001953125
          nominal_error: null
          nominal: null
          type: lidar
          beams: 16
          elevation_deg: [-30.0, 30.0]
          azimuth_steps: 200
          range_noise_m: 0.012
          organized: false
        kinect:
          topic: /kinect/depth/points
          frame_id: kinect_depth_optical_frame
          mount:
            translation_m: [0.3, 0.0, 0.85]
            rotation_rpy_rad: [0.0, 0.35, 0.0]
          rate_hz: 5.0
          time_offset_s: 0.013
          stamp_error_s: 0.0
          range_m: [0.5, 4.5]
          dropout: 0.02
          quantum_m: 0.0009765625
          nominal_error: null
          nominal: null
          type: rgbd
          fov_deg: [70.0, 60.0]
          resolution: [40, 30]
          depth_noise_per_m: 0.0015
          optical: true
        xtion:
          topic: /xtion/depth/points
          frame_id: xtion_depth_optical_frame
          mount:
            translation_m: [-0.15, 0.2, 0.7]
            rotation_rpy_rad: [0.0, 0.3, 1.5707963267948966]
          rate_hz: 5.0
          time_offset_s: 0.037
          stamp_error_s: 0.0
          range_m: [0.8, 3.5]
          dropout: 0.02
          quantum_m: 0.0009765625
          nominal_error: null
          nominal: null
          type: rgbd
          fov_deg: [58.0, 45.0]
          resolution: [32, 24]
          depth_noise_per_m: 0.0028
          optical: true
    motion:
      name: straight
      description: forward 4 m and back, nothing else
      limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
      primitives:
      - wait: {duration_s: 1.0}
      - back_and_forth: {distance_m: 4.0, repeats: 1, v_mps: null}
      schedule: null
seed: 2
