# dyn-friction: Dynamics gap (friction): arm1/euclid -> arm1-friction/euclid
# Run: rc-offline run recipes/dyn-friction.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: dyn-friction
title: "Dynamics gap (friction): arm1/euclid -> arm1-friction/euclid"
description: >
  Source arm1 on Task 1 (euclid); target arm1-friction on the same task. The robot gap is a worn gearbox: dry friction of 0.4 N m on both joints, 80% of the motors' torque, chosen by measurement so that the zero-shot source policy loses clearly. Only delta_r_dynamics is active.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1-friction, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  dyn_friction_low_r_algo: {budget: low_r}
  dyn_friction_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: no delta_r_dynamics
  dyn_friction_low_r_model: {budget: low_r, compensation: model}  # a target dynamics model's rollouts instead of delta_r_dynamics
  dyn_friction_low_r_both: {budget: low_r, compensation: both}  # delta_r_dynamics and the model's rollouts
  dyn_friction_low_r_online: {budget: low_r, source_online: true}  # DARC's setting: the source simulator stepped too
  dyn_friction_low_r_online_no_dyn: {budget: low_r, source_online: true, dynamics_compensation: false}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
