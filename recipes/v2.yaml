# v2: Different dynamics, same reward, reverse: arm2/manhattan -> arm1/manhattan
# Run: rc-offline run recipes/v2.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v2
title: "Different dynamics, same reward, reverse: arm2/manhattan -> arm1/manhattan"
description: >
  Paper V2 (Figure 8), as SPEC section 6 fixes it. Source arm2 on Task 2 (manhattan);
  target arm1 on the same task: the dynamics transfer in the other direction.
algorithm: single
sources:
  - {robot: arm2, task: manhattan, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v2_low_r_algo: {budget: low_r}
  v2_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: task/target data only
  v2_high_r_algo: {budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
