# TALOS (PAL Robotics) from example-robot-data. Paths are relative to example_robot_data.getModelPath().
name: talos
urdf: talos_data/robots/talos_reduced.urdf
srdf: talos_data/srdf/talos.srdf
reference_posture: half_sitting
base_frame: base_link
imu:
  frame: imu_link                 # base IMU; on torso_2_link, so base-to-IMU depends on the torso joints
  R_frame_imu: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]   # mounting rotation: IMU sensor axes in the frame above
  accel_range_m_s2: 156.96        # optional: measurement range, readings at +-range are saturated (default 16 g)
  gyro_range_rad_s: 34.907        # optional (default 2000 deg/s)
feet:
  left:
    sole_frame: left_sole_link    # contact frame (flat sole, z normal up)
    ft_frame: leg_left_6_link     # ankle F/T sensor (no F/T frame in the URDF: modelled at the ankle link)
    imu_frame: left_sole_link     # foot IMU
    contact: flat                 # flat | point
    length_m: 0.21
    width_m: 0.13
  right:
    sole_frame: right_sole_link
    ft_frame: leg_right_6_link
    imu_frame: right_sole_link
    contact: flat
    length_m: 0.21
    width_m: 0.13
topics:
  base_imu: /base_imu
  joint_states: /joint_states
  ft: {left: /left_ankle_ft, right: /right_ankle_ft}
  foot_imu: {left: /left_foot_imu, right: /right_foot_imu}
  mocap: /mocap/base_pose
  ground_truth: /ground_truth/base_odom
  labels: {left: /ground_truth/left_contact, right: /ground_truth/right_contact}
joint_map: {}                     # log joint name -> model joint name, for logs that name joints differently
noise:                            # continuous-time densities (paper table "Simulation noise standard deviations")
  accel_noise_m_s2_sqrt_hz: 0.0008
  gyro_noise_rad_s_sqrt_hz: 0.0005
  accel_bias_rw_m_s3_sqrt_hz: 0.0001
  gyro_bias_rw_rad_s2_sqrt_hz: 0.0006
  ft_force_noise_n_sqrt_hz: 0.07
  ft_torque_noise_nm_sqrt_hz: 0.003
  ft_force_bias_rw_n_s_sqrt_hz: 0.0001
  ft_torque_bias_rw_nm_s_sqrt_hz: 0.0001
  encoder_noise_rad: 0.0001       # joint position noise (std)
  encoder_velocity_noise_rad_s: 0.01
  effort_noise_nm: 0.1
  mocap_position_noise_m: 0.001
  mocap_orientation_noise_rad: 0.0017
contact:                          # contact-source defaults (thresholds as fractions of the robot's weight)
  threshold_fz_weight_fraction: 0.25
  schmitt_low_weight_fraction: 0.1
  schmitt_high_weight_fraction: 0.35
