# h2: Human-like demonstrations across both gaps: human/euclid -> arm2/manhattan
# Run: rc-offline run recipes/h2.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: h2
title: "Human-like demonstrations across both gaps: human/euclid -> arm2/manhattan"
description: >
  Paper Figure 3 with both gaps: human-like demonstrations on the human arm (Task 1)
  transfer to arm2 on Task 2 with dynamics and task compensation; a reward-free variant
  learns r_tgt from the budgeted target transitions.
algorithm: single
sources:
  - {robot: human, task: euclid, policy: human-like, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  h2_low_r_algo: {budget: low_r}
  h2_high_r_algo: {budget: high_r, updates: high_r}
  # reward-free demonstrations: every source reward from a reward model fit on the target budget
  h2_reward_free_low_r_algo: {budget: low_r, source_rewards: false}
  target: {baseline: target, budget: low_r}
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}
