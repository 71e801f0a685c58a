# odrl-halfcheetah-morph: ODRL morph shift: halfcheetah-v5/halfcheetah-forward medium -> halfcheetah-morph-medium
# Run: rc-offline run recipes/odrl-halfcheetah-morph.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/odrl-halfcheetah-morph
id: odrl-halfcheetah-morph
title: "ODRL morph shift: halfcheetah-v5/halfcheetah-forward medium -> halfcheetah-morph-medium"
description: >
  HalfCheetah under ODRL's torso resized (ODRL morph_torso, medium), the field's off-dynamics benchmark (OffDynamicsRL/off-dynamics-rl, commit 34bba73), at its middle level; same task, so only the dynamics gap is compensated. Source: the robot's `medium` dataset (rc-offline's own SAC stopped at a third of the expert, docs/RESULTS.md 'Source policies and D4RL-style datasets'; made on demand from runs/sources/halfcheetah-v5-utd0.25). Scores on ODRL's scale (cards/odrl-references.yaml).
algorithm: single
sources:
  - {robot: halfcheetah-v5, task: halfcheetah-forward, policy: "run-stochastic:runs/sources/halfcheetah-v5-utd0.25", episodes: 100, dataset: halfcheetah-medium}  # SAC stopped at score 33 (4 target steps per update), sampled
source_runs:  # trained first where a dataset above is missing and its run is too
  - {out: runs/sources/halfcheetah-v5-utd0.25, robot: halfcheetah-v5, task: halfcheetah-forward, budget: 960k, updates: 300000, stop_score: 33, seed: 1}  # SAC, 4 world steps per update, stopped at a D4RL-style 'medium' score (568 s here)
targets:
  - {robot: halfcheetah-morph-medium, task: halfcheetah-forward}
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
start_learners:          # more starts per source dataset, made once (learners/<dataset>-<name>)
  policy: {from_run: runs/sources/halfcheetah-v5-utd0.25}  # the SAC policy that wrote the data, no offline update
  ln: {critic_layer_norm: true}  # the learner with LayerNorm critics (18.0 zero-shot here, docs/RESULTS.md 'Pretrained learners')
seeds: 3
variants:
  low_r_algo: {budget: low_r, select_steps: 250}  # Delta r_dyn (classifiers)
  low_r_scratch: {budget: low_r, init: "", bc_weight: 2.5}  # Delta r_dyn learning the source from scratch in the run's own updates (no pretrained start, no selection)
  low_r_no_dyn: {budget: low_r, dynamics_compensation: false, select_steps: 250}  # ablation: no dynamics compensation
  low_r_algo_policy: {budget: low_r, init: policy, select_steps: 250}  # Delta r_dyn from the policy that wrote the data
  low_r_no_dyn_policy: {budget: low_r, init: policy, dynamics_compensation: false, select_steps: 250}  # no compensation, from the same start
  low_r_inverse_policy: {budget: low_r, init: policy, compensation: inverse, select_steps: 250}  # the inverse mode from the same start
  low_r_model: {budget: low_r, compensation: model, select_steps: 250}  # a target dynamics model's rollouts instead of Delta r_dyn
  low_r_inverse: {budget: low_r, compensation: inverse, select_steps: 250}  # source actions relabelled by an inverse dynamics model of the target steps
  low_r_inverse_avg: {budget: low_r, compensation: inverse, select_steps: 250, actor_average: 0.001}  # the same, ending with the actor averaged over its updates (a window of about 1000)
  low_r_both: {budget: low_r, compensation: both, select_steps: 250}  # Delta r_dyn and the model's rollouts
  low_r_online: {budget: low_r, source_online: true, select_steps: 250}  # DARC's setting: the source simulator stepped too
  high_r_algo: {budget: high_r, select_steps: 2000}  # Delta r_dyn (classifiers)
  high_r_no_dyn: {budget: high_r, dynamics_compensation: false, select_steps: 2000}  # ablation: no dynamics compensation
  high_r_no_dyn_avg: {budget: high_r, dynamics_compensation: false, select_steps: 2000, actor_average: 0.001}  # the same, ending with the actor averaged over its updates (a window of about 1000)
  high_r_algo_policy: {budget: high_r, init: policy, select_steps: 2000}  # Delta r_dyn from the policy that wrote the data
  high_r_algo_policy_avg: {budget: high_r, init: policy, select_steps: 2000, actor_average: 0.001}  # the same, ending with the actor averaged over its updates (a window of about 1000)
  high_r_no_dyn_policy: {budget: high_r, init: policy, dynamics_compensation: false, select_steps: 2000}  # no compensation, from the same start
  high_r_no_dyn_policy_avg: {budget: high_r, init: policy, dynamics_compensation: false, select_steps: 2000, actor_average: 0.001}  # the same, ending with the actor averaged over its updates (a window of about 1000)
  high_r_inverse_policy: {budget: high_r, init: policy, compensation: inverse, select_steps: 2000}  # the inverse mode from the same start
  high_r_no_dyn_ln: {budget: high_r, init: ln, dynamics_compensation: false, select_steps: 2000}  # no compensation, from the learner with LayerNorm critics
  high_r_inverse_ln: {budget: high_r, init: ln, compensation: inverse, select_steps: 2000}  # the inverse mode from the same start
  high_r_model: {budget: high_r, compensation: model, select_steps: 2000}  # a target dynamics model's rollouts instead of Delta r_dyn
  high_r_inverse: {budget: high_r, compensation: inverse, select_steps: 2000}  # source actions relabelled by an inverse dynamics model of the target steps
  high_r_inverse_avg: {budget: high_r, compensation: inverse, select_steps: 2000, actor_average: 0.001}  # the same, ending with the actor averaged over its updates (a window of about 1000)
  high_r_inverse_20k: {budget: high_r, compensation: inverse, select_steps: 2000, updates: 20000, eval_every: 5000, checkpoint_every: 2000}  # the inverse mode with four times the updates (what more compute buys at 10k)
  high_r_both: {budget: high_r, compensation: both, select_steps: 2000}  # Delta r_dyn and the model's rollouts
  high_r_online: {budget: high_r, source_online: true, select_steps: 2000}  # DARC's setting: the source simulator stepped too
  target: {baseline: target, budget: low_r, init: ""}  # SAC on the target only, same budget
  target_high_r: {baseline: target, budget: high_r, init: ""}
  target_100k: {baseline: target, budget: 100000, updates: 100000, init: ""}  # the reference a user would otherwise pay for
  source: {baseline: source, init: "", bc_weight: 2.5}  # source data uncompensated, zero-shot on the target
