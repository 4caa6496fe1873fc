name: real-sensors
description: >
  The mixed-friction walk with the sensor effects of a real robot on top of the paper's noise model: foot IMU
  noise at the level of real TALOS foot IMUs in stance (0.05 rad/s, 0.3 m/s^2), uncalibrated F/T sensors
  (offsets of 15 N and 1 N m per axis, 3 % gain error), and 0.3 ms of stamp jitter on every sensor stream.
floor:
  default_mu: 1.0
  grid:
    cell_m: 0.8
    mu_values: [0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.0, 1.2]
    weights:   [0.25, 0.35, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0]
    clear_radius_m: 0.6
gait:
  step_duration_s: [0.85, 1.0]
  double_support_ratio: 0.40
  random:
    segment_s: [4, 9]
sensors:
  foot_imu_gyro_noise_rad_s: 0.05
  foot_imu_accel_noise_m_s2: 0.3
  ft_force_offset_n: 15.0
  ft_torque_offset_nm: 1.0
  ft_scale_std: 0.03
  stamp_jitter_s: 0.0003
