# v10: Multiple transfer, Algorithm 3, with compensation-driven exploration
# Run: rc-offline run recipes/v10.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v10
title: "Multiple transfer, Algorithm 3, with compensation-driven exploration"
description: >
  Paper V10 (Figure 14). The V8 setup with the entropy coefficient modulated by |delta_r|
  (explore_theta > 0).
algorithm: multi
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
  - {robot: arm2, task: manhattan, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1, task: manhattan}
  - {robot: arm2, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
  explore_theta: 1.0
seeds: 5
variants:
  v10_low_r_algo: {budget: low_r}
  v10_high_r_algo: {budget: high_r, updates: high_r}
  target: {algorithm: single, baseline: target, budget: low_r}
  target_high_r: {algorithm: single, baseline: target, budget: high_r, updates: high_r}
  # zero-shot: the same-task source M22 = arm2/manhattan on M12 = arm1/manhattan
  source: {algorithm: single, baseline: source, source: [arm2-manhattan-mixed]}
