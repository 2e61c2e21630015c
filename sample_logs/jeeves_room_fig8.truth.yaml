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
    translation_m: [0.011920134560764586, 0.008483165779194845, 1.1411705183338758]
    rotation_rpy_rad: [-0.04084368709474704, -0.025871212000002863, -0.019583282670696506]
    quaternion_xyzw: [-0.02054436565412473, -0.012731998509202098, -0.010052754674434219, 0.9996573249755574]
  kinect:
    frame_id: kinect_depth_optical_frame
    parent_frame: base_link
    translation_m: [0.3086176446804276, 0.03789794406850442, 0.8594594944654779]
    rotation_rpy_rad: [-1.9535272183205628, -0.03905148714239837, -1.5822319887598806]
    quaternion_xyzw: [-0.5902727332529718, 0.5815181164087361, -0.4093287522237881, 0.38192244405038356]
  xtion:
    frame_id: xtion_depth_optical_frame
    parent_frame: base_link
    translation_m: [-0.11754188709661226, 0.17662438624068713, 0.7002271301969293]
    rotation_rpy_rad: [-1.8891521678335703, -0.048183178314365804, -0.00868349278291669]
    quaternion_xyzw: [-0.8100670940846418, -0.010601392245070201, -0.022061995261593748, 0.5858260679833287]
trajectory_tum: jeeves_room_fig8.trajectory.tum
scenario:
  name: jeeves_room_fig8
  world: room
  robot: jeeves
  motion: room_fig8
  duration_s: 35.379
  requested_duration_s: null
  format: mcap
  start_time_ns: 1700000000000000000
  truth_rate_hz: 50.0
  odom_in_world:
    translation_m: [0.0, 0.0, 0.0]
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
      name: room_fig8
      description: spin 360 deg, figure-eight of radius 0.9 m, spin -180 deg
      limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
      primitives:
      - wait: {duration_s: 0.5}
      - spin: {angle_rad: 6.283185307179586, w_radps: null}
      - figure_eight: {radius_m: 0.9, loops: 1, v_mps: null}
      - spin: {angle_rad: -3.141592653589793, w_radps: null}
      schedule: null
seed: 1
