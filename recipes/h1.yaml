# h1: Learning from human-like demonstrations: human/euclid -> arm1/euclid
# Run: rc-offline run recipes/h1.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: h1
title: "Learning from human-like demonstrations: human/euclid -> arm1/euclid"
description: >
  Paper Figure 3, offline extension (SPEC section 5). The source is a dataset of human-
  like demonstrations (minimum-jerk reaches, tremor, reaction delay, imperfect endpoints)
  on the differently scaled human arm; the target is arm1 on the same task with a small
  budget. A reward-free variant learns the target reward from the budgeted target
  transitions.
algorithm: single
sources:
  - {robot: human, task: euclid, policy: human-like, episodes: 1000, seed: 0}
targets:
  - {robot: arm1, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  h1_low_r_algo: {budget: low_r}
  h1_high_r_algo: {budget: high_r, updates: high_r}
  # reward-free demonstrations: every source reward from a reward model fit on the target budget
  h1_reward_free_low_r_algo: {budget: low_r, source_rewards: false}
  target: {baseline: target, budget: low_r}
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}
