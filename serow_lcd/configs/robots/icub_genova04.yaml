# iCub "iCubGenova04" (IIT), the real robot of ../shared/datasets/icub-real (com_sinusoid.bag).
# Model: icub_genova04/icub_genova04.urdf, the model.urdf that ships with the data of
# github.com/ami-iit/paper_ramadoss_2021_icra_proprioceptive-base-estimator (commit c81846f), BSD-3-Clause
# (icub_genova04/LICENSE, icub_genova04/README.md). Paths are relative to this file.
# How to write such a file for another robot: docs/robot-config.md.
name: icub_genova04
urdf: icub_genova04/icub_genova04.urdf
srdf: null                         # no SRDF: joints the log lacks (wrists) are held at zero
base_frame: root_link              # the frame the Vicon pose is of; iCub convention: x backward, z up
imu:
  sensor: root_link_imu_acc        # the XSens IMU: a URDF <sensor> on root_link (pose from its <origin>)
feet:
  left:
    sole_frame: l_sole             # contact frame, z normal to the sole
    ft_frame: l_sole               # the log has the normal force only, written in the sole frame
    contact: flat
    length_m: 0.12
    width_m: 0.06
  right:
    sole_frame: r_sole
    ft_frame: r_sole
    contact: flat
    length_m: 0.12
    width_m: 0.06
topics:
  base_imu: /base_imu
  joint_states: /joint_states
  ft: {left: /left_ankle_ft, right: /right_ankle_ft}
  mocap: /mocap/base_pose
joint_map: {}
noise:
  # IMU white noise measured on the first 2 s of com_sinusoid.bag (robot still; 100 Hz samples:
  # gyro std 0.005-0.0075 rad/s, accel std 0.07-0.11 m/s^2 per axis), as densities = std * sqrt(dt)
  accel_noise_m_s2_sqrt_hz: 0.009
  gyro_noise_rad_s_sqrt_hz: 0.0006
  accel_bias_rw_m_s3_sqrt_hz: 0.0001
  gyro_bias_rw_rad_s2_sqrt_hz: 0.0006
  ft_force_noise_n_sqrt_hz: 0.3
  ft_torque_noise_nm_sqrt_hz: 0.01
  ft_force_bias_rw_n_s_sqrt_hz: 0.0001
  ft_torque_bias_rw_nm_s_sqrt_hz: 0.0001
  # 12-bit absolute joint encoders: steps of 2 pi / 4096 = 1.53 mrad (the smallest change of every joint in
  # the log); the quantisation error is uniform over a step, std = step / sqrt(12)
  encoder_noise_rad: 0.00044
  encoder_velocity_noise_rad_s: 0.03
  effort_noise_nm: 0.05
  mocap_position_noise_m: 0.001
  mocap_orientation_noise_rad: 0.0017
contact:
  threshold_fz_weight_fraction: 0.25
  schmitt_low_weight_fraction: 0.1
  schmitt_high_weight_fraction: 0.35
