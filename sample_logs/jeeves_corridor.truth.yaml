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
    translation_m: [0.07965721378576182, 0.005140323136850821, 1.1763443874196073]
    rotation_rpy_rad: [-0.011396295778058712, 0.03511327061681313, 0.036934105074374]
    quaternion_xyzw: [-0.0060204464135555575, 0.017447249755892676, 0.018562874875677857, 0.9996573249755574]
  kinect:
    frame_id: kinect_depth_optical_frame
    parent_frame: base_link
    translation_m: [0.3243113440131473, -0.007133942222568796, 0.880952631885503]
    rotation_rpy_rad: [-1.9638536335125316, 0.029766131768642623, -1.5699707888640084]
    quaternion_xyzw: [-0.5823430892457357, 0.5935477024716873, -0.3837818896454286, 0.40160815788340054]
  xtion:
    frame_id: xtion_depth_optical_frame
    parent_frame: base_link
    translation_m: [-0.1357206993632514, 0.22215007423873875, 0.669908875319395]
    rotation_rpy_rad: [-1.829141491270624, -0.030710815638681055, -0.008629581901726358]
    quaternion_xyzw: [-0.7922404010191403, -0.005950152295085325, -0.014797777943837697, 0.6100006298755946]
trajectory_tum: jeeves_corridor.trajectory.tum
scenario:
  name: jeeves_corridor
  world: corridor
  robot: jeeves
  motion: corridor_shuttle
  duration_s: 25.309
  requested_duration_s: null
  format: mcap
  start_time_ns: 1700000000000000000
  truth_rate_hz: 50.0
  odom_in_world:
    translation_m: [-13.0, 0.0, 0.0]
    rotation_rpy_rad: [0.0, 0.0, 0.0]
  floor_z_in_base_m: 0.0
  calibtool_version: 0.1.0
  nominal_odometry:
    model: diff_drive
    params: {left_wheel_radius_m: 0.2413, right_wheel_radius_m: 0.2413, track_width_m: 0.5382}
  effective:
    world:
      name: corridor
      description: 30 m x 2 m x 2.6 m corridor with ceiling, door frames and one bench
      floor:
        size_m: [34.0, 4.0]
        center_m: [0.0, 0.0]
        reflectivity: 0.3
      ceiling: {height_m: 2.6, size_m: null, center_m: null, reflectivity: 0.7}
      enclosure:
        size_m: [30.0, 2.0]
        height_m: 2.6
        center_m: [0.0, 0.0]
        thickness_m: 0.15
        reflectivity: 0.6
      objects:
      - type: box
        name: door_frame_1
        center_m: [-9.0, 0.97, 1.05]
        size_m: [0.1, 0.06, 2.1]
        rotation_rpy_rad: [0.0, 0.0, 0.0]
        reflectivity: 0.5
      - type: box
        name: door_frame_2
        center_m: [-1.0, -0.97, 1.05]
        size_m: [0.1, 0.06, 2.1]
        rotation_rpy_rad: [0.0, 0.0, 0.0]
        reflectivity: 0.5
      - type: box
        name: door_frame_3
        center_m: [7.0, 0.97, 1.05]
        size_m: [0.1, 0.06, 2.1]
        rotation_rpy_rad: [0.0, 0.0, 0.0]
        reflectivity: 0.5
      - type: box
        name: bench
        center_m: [4.0, -0.8, 0.225]
        size_m: [1.5, 0.35, 0.45]
        rotation_rpy_rad: [0.0, 0.0, 0.0]
        reflectivity: 0.4
      start_pose:
        xy_m: [-13.0, 0.0]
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
      name: corridor_shuttle
      description: straight 6 m, spin 180 deg, straight 3 m
      limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
      primitives:
      - wait: {duration_s: 1.0}
      - straight: {distance_m: 6.0, v_mps: null}
      - spin: {angle_rad: 3.141592653589793, w_radps: null}
      - straight: {distance_m: 3.0, v_mps: null}
      schedule: null
seed: 3
