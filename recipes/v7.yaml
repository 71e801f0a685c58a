# v7: Co-training, Algorithm 2 (Transfer_1): arm1/euclid <-> arm2/manhattan
# Run: rc-offline run recipes/v7.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v7
title: "Co-training, Algorithm 2 (Transfer_1): arm1/euclid <-> arm2/manhattan"
description: >
  Paper V7 (Figure 13). Robot arm1 knows Task 1, the target arm2 must learn Task 2. Two
  directions, each with its own dynamics and task compensation; pi_target starts as
  pi_source and every r_co updates one direction's compensation is mixed with the reverse
  direction's (beta). Baselines run with Algorithm 1's loop.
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
seeds: 5
variants:
  v7_low_r_algo: {budget: low_r}
  v7_high_r_algo: {budget: high_r, updates: high_r}
  target: {algorithm: single, baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {algorithm: single, baseline: target, budget: high_r, updates: high_r}
  source: {algorithm: single, baseline: source}     # source data, uncompensated, zero-shot
