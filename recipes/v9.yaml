# v9: Co-training, Algorithm 2, with compensation-driven exploration
# Run: rc-offline run recipes/v9.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v9
title: "Co-training, Algorithm 2, with compensation-driven exploration"
description: >
  Paper V9 (Figure 14). The V7 setup with the entropy coefficient modulated by |delta_r|
  (explore_theta > 0).
algorithm: cotrain
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
  explore_theta: 1.0
seeds: 5
variants:
  v9_low_r_algo: {budget: low_r}
  v9_high_r_algo: {budget: high_r, updates: high_r}
  target: {algorithm: single, baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {algorithm: single, baseline: target, budget: high_r, updates: high_r}
  source: {algorithm: single, baseline: source}     # source data, uncompensated, zero-shot
