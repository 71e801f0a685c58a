# v5b: Both gaps, Algorithm 1, reverse: arm2/manhattan -> arm1/euclid
# Run: rc-offline run recipes/v5b.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v5b
title: "Both gaps, Algorithm 1, reverse: arm2/manhattan -> arm1/euclid"
description: >
  Paper V5-b (Figure 10). Arm2 on Task 2 transfers to arm1 on Task 1 with Algorithm 1.
algorithm: single
sources:
  - {robot: arm2, task: manhattan, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v5b_low_r_algo: {budget: low_r}
  v5b_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: task/target data only
  v5b_high_r_algo: {budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
