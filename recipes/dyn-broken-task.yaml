# dyn-broken-task: Dynamics gap (broken) and task gap: arm1/euclid -> arm1-broken/manhattan
# Run: rc-offline run recipes/dyn-broken-task.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: dyn-broken-task
title: "Dynamics gap (broken) and task gap: arm1/euclid -> arm1-broken/manhattan"
description: >
  Source arm1 on Task 1 (euclid); target arm1-broken on Task 2 (manhattan). The robot gap is DARC's broken reacher: the target arm's base motor has no effect (the base joint is passive); its zero-shot source policy still scores about 81, so the gap is mild in score terms. The compensated variants use dyn-stop's learner settings (feasibility-weighted behaviour cloning, classifier input noise 0.3), which lift dyn-broken from 84.6 to 91.7 (docs/RESULTS.md). Both delta_r_dynamics and delta_r_task are active.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1-broken, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
  bc_feasibility: true   # as recipes/dyn-stop.yaml
  classifier_noise: 0.3
seeds: 5
variants:
  dyn_broken_task_low_r_algo: {budget: low_r}
  dyn_broken_task_low_r_plain: {budget: low_r, bc_feasibility: false, classifier_noise: 1.0}  # ablation: DARC's noise, unweighted BC
  dyn_broken_task_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: no delta_r_dynamics
  dyn_broken_task_low_r_online: {budget: low_r, source_online: true}  # DARC's setting: the source simulator stepped too
  dyn_broken_task_low_r_online_no_dyn: {budget: low_r, source_online: true, dynamics_compensation: false}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
