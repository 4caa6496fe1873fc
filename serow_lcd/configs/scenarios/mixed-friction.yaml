name: mixed-friction
description: >
  Omnidirectional walk over a floor of 0.8 m square patches whose friction coefficients (0.05 to 1.2) are drawn
  from the seed; the four cells around the start keep mu = 1.0.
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
