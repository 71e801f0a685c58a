# dyn-friction-task: Dynamics gap (friction) and task gap: arm1/euclid -> arm1-friction/manhattan
# Run: rc-offline run recipes/dyn-friction-task.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: dyn-friction-task
title: "Dynamics gap (friction) and task gap: arm1/euclid -> arm1-friction/manhattan"
description: >
  Source arm1 on Task 1 (euclid); target arm1-friction on Task 2 (manhattan). The robot gap is a worn gearbox: dry friction of 0.4 N m on both joints, 80% of the motors' torque, chosen by measurement so that the zero-shot source policy loses clearly. Both delta_r_dynamics and delta_r_task are active.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1-friction, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  dyn_friction_task_low_r_algo: {budget: low_r}
  dyn_friction_task_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: no delta_r_dynamics
  dyn_friction_task_low_r_online: {budget: low_r, source_online: true}  # DARC's setting: the source simulator stepped too
  dyn_friction_task_low_r_online_no_dyn: {budget: low_r, source_online: true, dynamics_compensation: false}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
