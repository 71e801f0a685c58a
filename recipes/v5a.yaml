# v5a: Both gaps, Algorithm 1: arm1/euclid -> arm2/manhattan
# Run: rc-offline run recipes/v5a.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v5a
title: "Both gaps, Algorithm 1: arm1/euclid -> arm2/manhattan"
description: >
  Paper V5-a (Figure 10). Arm1 on Task 1 transfers to arm2 on Task 2 with Algorithm 1: r~
  = r_src + delta_r_dynamics + delta_r_task. This is the project's main job (`make demo`).
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v5a_low_r_algo: {budget: low_r}
  v5a_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: task/target data only
  v5a_high_r_algo: {budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
