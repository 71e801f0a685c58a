# v3: Same dynamics, different reward: arm1/euclid -> arm1/manhattan
# Run: rc-offline run recipes/v3.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v3
title: "Same dynamics, different reward: arm1/euclid -> arm1/manhattan"
description: >
  Paper V3 (Figure 9). Same robot (arm1); the task changes from euclid (region A, L2
  reward) to manhattan (region B, L1 reward): only delta_r_task (with goal relabelling) is
  active.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v3_low_r_algo: {budget: low_r}
  v3_high_r_algo: {budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
