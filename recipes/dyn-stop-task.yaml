# dyn-stop-task: Dynamics gap (stop) and task gap: arm1/euclid -> arm1-stop/manhattan
# Run: rc-offline run recipes/dyn-stop-task.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: dyn-stop-task
title: "Dynamics gap (stop) and task gap: arm1/euclid -> arm1-stop/manhattan"
description: >
  Source arm1 on Task 1 (euclid); target arm1-stop on Task 2 (manhattan). The robot gap is an elbow stop: the target's elbow bends one way only (range 0 to 2.9 rad), chosen by measurement so that the zero-shot source policy loses clearly. The source demonstrators reach with either elbow branch but have a habit: the minus branch, which the target cannot bend into, in 65% of episodes (mixed-minus-branch), so the data holds a feasible way of reaching every goal, in the minority. The compensated variants clone behaviour weighted by the classifiers' feasibility odds (bc_feasibility) and train the classifiers with less input noise (0.3): the transitions that decide the branch differ from feasible ones by a few hundredths of a radian, which DARC's noise of 1.0 hides (docs/BENCHMARKS.md, 'Dynamics gaps'). Both delta_r_dynamics and delta_r_task are active.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed-minus-branch, episodes: 1000, seed: 0}  # either elbow branch, mostly the infeasible one
targets:
  - {robot: arm1-stop, task: manhattan}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
  bc_feasibility: true   # BC weighted by the classifiers' feasibility odds
  classifier_noise: 0.3  # DARC's 1.0 hides the branch-deciding transitions
seeds: 5
variants:
  dyn_stop_task_low_r_algo: {budget: low_r}
  dyn_stop_task_low_r_plain: {budget: low_r, bc_feasibility: false, classifier_noise: 1.0}  # ablation: DARC's noise, unweighted BC
  dyn_stop_task_low_r_no_dyn: {budget: low_r, dynamics_compensation: false}  # ablation: no delta_r_dynamics
  dyn_stop_task_low_r_online: {budget: low_r, source_online: true}  # DARC's setting: the source simulator stepped too
  dyn_stop_task_low_r_online_no_dyn: {budget: low_r, source_online: true, dynamics_compensation: false}
  target: {baseline: target, budget: low_r}      # SAC on the target only
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  source: {baseline: source}     # source data, uncompensated, zero-shot
