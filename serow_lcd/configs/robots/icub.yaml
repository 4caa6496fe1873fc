# iCub (IIT) from example-robot-data: a second humanoid, to keep the project from being TALOS-only.
# Paths are relative to example_robot_data.getModelPath().
name: icub
urdf: icub_description/robots/icub_reduced.urdf
srdf: icub_description/srdf/icub.srdf
reference_posture: half_sitting
base_frame: root_link              # iCub convention: x backward, z up
imu:
  frame: imu_frame                # on the chest: base-to-IMU depends on the torso joints
  R_frame_imu: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
feet:
  left:
    sole_frame: l_sole
    ft_frame: l_foot_ft_sensor
    imu_frame: l_sole
    contact: flat
    length_m: 0.12
    width_m: 0.06
  right:
    sole_frame: r_sole
    ft_frame: r_foot_ft_sensor
    imu_frame: r_sole
    contact: flat
    length_m: 0.12
    width_m: 0.06
topics:
  base_imu: /base_imu
  joint_states: /joint_states
  ft: {left: /left_ankle_ft, right: /right_ankle_ft}
  foot_imu: {left: /left_foot_imu, right: /right_foot_imu}
  mocap: /mocap/base_pose
  ground_truth: /ground_truth/base_odom
  labels: {left: /ground_truth/left_contact, right: /ground_truth/right_contact}
joint_map: {}
noise:
  accel_noise_m_s2_sqrt_hz: 0.0008
  gyro_noise_rad_s_sqrt_hz: 0.0005
  accel_bias_rw_m_s3_sqrt_hz: 0.0001
  gyro_bias_rw_rad_s2_sqrt_hz: 0.0006
  ft_force_noise_n_sqrt_hz: 0.07
  ft_torque_noise_nm_sqrt_hz: 0.003
  ft_force_bias_rw_n_s_sqrt_hz: 0.0001
  ft_torque_bias_rw_nm_s_sqrt_hz: 0.0001
  encoder_noise_rad: 0.0001
  encoder_velocity_noise_rad_s: 0.01
  effort_noise_nm: 0.05
  mocap_position_noise_m: 0.001
  mocap_orientation_noise_rad: 0.0017
contact:
  threshold_fz_weight_fraction: 0.25
  schmitt_low_weight_fraction: 0.1
  schmitt_high_weight_fraction: 0.35
