name: euclid
description: Task 1 - reach goals in region A (front half, x > 0); reward is minus the Euclidean distance
metric: euclid
control_weight: 0.05
reward_from: next_state
goals:
  r_min: 0.06
  r_max: 0.19
  angle_min_deg: -90.0
  angle_max_deg: 90.0
