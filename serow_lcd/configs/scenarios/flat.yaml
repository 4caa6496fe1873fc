name: flat
description: Omnidirectional walk on a uniform floor, mu = 1.0 everywhere.
floor:
  default_mu: 1.0
gait:
  step_duration_s: [0.85, 1.0]
  double_support_ratio: 0.40
  random:
    segment_s: [4, 9]
