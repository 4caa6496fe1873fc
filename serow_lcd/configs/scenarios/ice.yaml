name: ice
description: >
  Walk on a normal floor (mu = 0.8) where, from 3 s on, 35 % of the steps land on an ice patch (mu 0.03 to 0.1)
  laid under the planned footstep, so the foot slips while it takes the robot's weight.
floor:
  default_mu: 0.8
  footstep_patches:
    probability: 0.35
    mu: [0.03, 0.1]
    size_m: [0.40, 0.30]
    start_after_s: 3.0
gait:
  step_duration_s: [0.85, 1.0]
  double_support_ratio: 0.40
  random:
    segment_s: [4, 9]
    modes: {forward: 5, turn: 1, sideways: 1, backward: 1, turn_in_place: 0, stop: 0.5}
