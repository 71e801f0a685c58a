# v1: Different dynamics, same reward: arm1/euclid -> arm2/euclid
# Run: rc-offline run recipes/v1.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v1
title: "Different dynamics, same reward: arm1/euclid -> arm2/euclid"
description: >
  Paper V1 (Figure 8). Source arm1 on Task 1 (euclid); target arm2 on the same task. Only
  the dynamics differ, so only delta_r_dynamics is active (task compensation switches
  itself off for identical task cards).
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v1_low_r_algo: {budget: low_r}
  v1_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: task/target data only
  v1_high_r_algo: {budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
