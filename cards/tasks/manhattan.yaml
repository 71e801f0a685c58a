name: manhattan
description: Task 2 - reach goals in region B (back half, x < 0); reward is minus the Manhattan (L1) distance
metric: manhattan
control_weight: 0.05
reward_from: next_state
goals:
  r_min: 0.06
  r_max: 0.19
  angle_min_deg: 90.0
  angle_max_deg: 270.0
