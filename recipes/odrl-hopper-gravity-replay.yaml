# odrl-hopper-gravity-replay: ODRL gravity shift: hopper-v5/hopper-forward medium-replay -> hopper-gravity-0.5
# Run: rc-offline run recipes/odrl-hopper-gravity-replay.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/odrl-hopper-gravity-replay
id: odrl-hopper-gravity-replay
title: "ODRL gravity shift: hopper-v5/hopper-forward medium-replay -> hopper-gravity-0.5"
description: >
  Hopper under ODRL's gravity scaled x0.5 (ODRL gravity_0.5), the field's off-dynamics benchmark (OffDynamicsRL/off-dynamics-rl, commit 34bba73), at its middle level; same task, so only the dynamics gap is compensated. Source: `medium-replay`, the replay buffer of a source SAC trained until it scored 33 with two target steps per update (export-replay of runs/sources/hopper-v5-utd0.5: 200k transitions; the `medium` dataset is sampled from the same training's final policy): how the source's quality moves the result. Scores on ODRL's scale (cards/odrl-references.yaml).
algorithm: single
sources:
  - {robot: hopper-v5, task: hopper-forward, policy: "replay:runs/sources/hopper-v5-utd0.5", dataset: hopper-medium-replay}  # every step of the source SAC's training
source_runs:  # trained first where a dataset above is missing and its run is too
  - {out: runs/sources/hopper-v5-utd0.5, robot: hopper-v5, task: hopper-forward, budget: 480k, updates: 300000, stop_score: 33, seed: 0}  # SAC, 2 world steps per update, stopped at a D4RL-style 'medium' score
targets:
  - {robot: hopper-gravity-0.5, task: hopper-forward}
budgets:
  low_r: 1000     # one to a few episodes
  high_r: 10000   # ten times as many
config:
  updates: 5000          # ODRL runs 1M gradient steps; 5000 fit 2 shared cores (docs/RESULTS.md)
  start_updates: 500
  eval_every: 1000
  eval_episodes: 10
  checkpoint_every: 1000
  actor_rows: source     # target steps and model rollouts train the critics only (docs/RESULTS.md 'The field's shifts')
  init: pretrained       # every transfer starts from the learner pretrained once on its source dataset (learners/<dataset>)
  bc_weight: 0.4         # the pretrained learner's own balance of BC and Q (TD3+BC's)
  select_margin: 1.0     # do no harm: the start is kept only where it beats the final policy by more than one standard error of their paired selection episodes (docs/METHOD.md)
pretrain: {}             # rc-offline pretrain's defaults (docs/RESULTS.md 'Pretrained learners')
start_learners:          # a second start per source dataset, made once (learners/<dataset>-policy)
  policy: {from_run: runs/sources/hopper-v5-utd0.5}  # the SAC policy at the end of the training whose steps are the data
seeds: 3
variants:
  low_r_algo: {budget: low_r, select_steps: 250}  # Delta r_dyn (classifiers)
  low_r_algo_policy: {budget: low_r, select_steps: 250, init: policy}  # Delta r_dyn from the policy at the end of the data's training
  low_r_scratch: {budget: low_r, init: "", bc_weight: 2.5}  # Delta r_dyn learning the source from scratch in the run's own updates (no pretrained start, no selection)
  low_r_no_dyn: {budget: low_r, dynamics_compensation: false, select_steps: 250}  # ablation: no dynamics compensation
  low_r_no_dyn_policy: {budget: low_r, dynamics_compensation: false, select_steps: 250, init: policy}  # no dynamics compensation from the policy at the end of the data's training
  low_r_no_dyn_policy_bc0: {budget: low_r, dynamics_compensation: false, select_steps: 250, init: policy, bc_weight: 0.0}  # the same without BC towards the data's actions: is it the BC that makes the actor fall?
  low_r_no_dyn_policy_rowsall: {budget: low_r, dynamics_compensation: false, select_steps: 250, init: policy, actor_rows: all}  # the same with target rows training the actor too
  low_r_model: {budget: low_r, compensation: model, select_steps: 250}  # a target dynamics model's rollouts instead of Delta r_dyn
  low_r_both: {budget: low_r, compensation: both, select_steps: 250}  # Delta r_dyn and the model's rollouts
  low_r_online: {budget: low_r, source_online: true, select_steps: 250}  # DARC's setting: the source simulator stepped too
  high_r_algo: {budget: high_r, select_steps: 2000}  # Delta r_dyn (classifiers)
  high_r_algo_policy: {budget: high_r, select_steps: 2000, init: policy}  # Delta r_dyn from the policy at the end of the data's training
  high_r_no_dyn: {budget: high_r, dynamics_compensation: false, select_steps: 2000}  # ablation: no dynamics compensation
  high_r_no_dyn_policy: {budget: high_r, dynamics_compensation: false, select_steps: 2000, init: policy}  # no dynamics compensation from the policy at the end of the data's training
  high_r_model: {budget: high_r, compensation: model, select_steps: 2000}  # a target dynamics model's rollouts instead of Delta r_dyn
  high_r_both: {budget: high_r, compensation: both, select_steps: 2000}  # Delta r_dyn and the model's rollouts
  high_r_online: {budget: high_r, source_online: true, select_steps: 2000}  # DARC's setting: the source simulator stepped too
  target: {baseline: target, budget: low_r, init: ""}  # SAC on the target only, same budget
  target_high_r: {baseline: target, budget: high_r, init: ""}
  target_100k: {baseline: target, budget: 100000, updates: 100000, init: ""}  # the reference a user would otherwise pay for
  source: {baseline: source, init: "", bc_weight: 2.5}  # source data uncompensated, zero-shot on the target
