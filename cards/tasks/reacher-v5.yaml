name: reacher-v5
description: Gymnasium's Reacher-v5 task - distance after the step, control weight 1, goals in a 0.2 m disc
metric: euclid
control_weight: 1.0
reward_from: next_state
goals:
  r_min: 0.0
  r_max: 0.2
  sampler: gymnasium-disc
