# dyn-obstacle: Dynamics gap (obstacle): arm1/euclid -> arm1-obstacle/euclid
# Run: rc-offline run recipes/dyn-obstacle.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: dyn-obstacle
title: "Dynamics gap (obstacle): arm1/euclid -> arm1-obstacle/euclid"
description: >
  Source arm1 on Task 1 (euclid); target arm1-obstacle on the same task. The robot gap is a fixture: a post of 2.5 cm radius at (0.03, 0.08) m that the target's links and fingertip collide with, placed by measurement across the path of the elbow-minus reaches to the left front goals (arm1's expert with the minus branch forced scores 34.5 there against the unobstructed arm, with the plus branch 94.7: docs/references/dynamics-gaps-obstacle.txt); it is DARC's obstacle setting. The zero-shot source policy scores 71.1, just above the dynamics-gap bar's 70 (docs/RESULTS.md). The source demonstrators reach with either elbow branch, the minus one in 65% of episodes (mixed-minus-branch, the data of dyn-stop), so the data holds a way round the post, in the minority. The compensated variants use dyn-stop's learner settings (feasibility-weighted behaviour cloning, classifier input noise 0.3). Only delta_r_dynamics is active.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed-minus-branch, episodes: 1000, seed: 0}  # either elbow branch, mostly the infeasible one
targets:
  - {robot: arm1-obstacle, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
  bc_feasibility: true   # BC weighted by the classifiers' feasibility odds
  classifier_noise: 0.3  # DARC's 1.0 hides the branch-deciding transitions
seeds: 5
variants:
  dyn_obstacle_low_r_algo: {budget: low_r}
  dyn_obstacle_low_r_plain: {budget: low_r, bc_feasibility: false, classifier_noise: 1.0}  # ablation: DARC's noise, unweighted BC
  dyn_obstacle_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: no delta_r_dynamics
  dyn_obstacle_low_r_model: {budget: low_r, compensation: model}  # a target dynamics model's rollouts instead of delta_r_dynamics
  dyn_obstacle_low_r_both: {budget: low_r, compensation: both}  # delta_r_dynamics and the model's rollouts
  dyn_obstacle_low_r_online: {budget: low_r, source_online: true}  # DARC's setting: the source simulator stepped too
  dyn_obstacle_low_r_online_no_dyn: {budget: low_r, source_online: true, dynamics_compensation: false}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
