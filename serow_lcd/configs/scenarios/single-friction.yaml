name: single-friction
description: Omnidirectional walk on a uniform low-friction floor, mu = 0.2 (like the paper's training walk).
floor:
  default_mu: 0.2
gait:
  step_duration_s: [0.85, 1.0]
  double_support_ratio: 0.40
  random:
    segment_s: [4, 9]
