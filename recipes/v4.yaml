# v4: Same dynamics, different reward: arm2/manhattan -> arm2/euclid
# Run: rc-offline run recipes/v4.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v4
title: "Same dynamics, different reward: arm2/manhattan -> arm2/euclid"
description: >
  Paper V4 (Figure 9). Same robot (arm2); the task changes from manhattan to euclid: task
  transfer in the other direction.
algorithm: single
sources:
  - {robot: arm2, task: manhattan, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v4_low_r_algo: {budget: low_r}
  v4_high_r_algo: {budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
