# odrl-halfcheetah-task: Task gap: halfcheetah-v5/halfcheetah-forward medium -> halfcheetah-v5/halfcheetah-backward
# Run: rc-offline run recipes/odrl-halfcheetah-task.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/odrl-halfcheetah-task
id: odrl-halfcheetah-task
title: "Task gap: halfcheetah-v5/halfcheetah-forward medium -> halfcheetah-v5/halfcheetah-backward"
description: >
  HalfCheetah, same robot, a second task (halfcheetah-backward): only Delta r_task is active, recomputed from the recorded reward signals. Source: the robot's `medium` dataset (rc-offline's own SAC stopped at a third of the expert, docs/RESULTS.md 'Source policies and D4RL-style datasets'; made on demand from runs/sources/halfcheetah-v5-utd0.25). Scores on the stored long-SAC reference (cards/references.yaml) where one is stored, else raw returns.
algorithm: single
sources:
  - {robot: halfcheetah-v5, task: halfcheetah-forward, policy: "run-stochastic:runs/sources/halfcheetah-v5-utd0.25", episodes: 100, dataset: halfcheetah-medium}  # SAC stopped at score 33 (4 target steps per update), sampled
source_runs:  # trained first where a dataset above is missing and its run is too
  - {out: runs/sources/halfcheetah-v5-utd0.25, robot: halfcheetah-v5, task: halfcheetah-forward, budget: 960k, updates: 300000, stop_score: 33, seed: 1}  # SAC, 4 world steps per update, stopped at a D4RL-style 'medium' score (568 s here)
targets:
  - {robot: halfcheetah-v5, task: halfcheetah-backward}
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
seeds: 3
variants:
  low_r_algo: {budget: low_r, select_steps: 250}  # Delta r_dyn (classifiers) + Delta r_task
  low_r_scratch: {budget: low_r, init: "", bc_weight: 2.5}  # Delta r_dyn learning the source from scratch in the run's own updates (no pretrained start, no selection)
  high_r_algo: {budget: high_r, select_steps: 2000}  # Delta r_dyn (classifiers) + Delta r_task
  target: {baseline: target, budget: low_r, init: ""}  # SAC on the target only, same budget
  target_high_r: {baseline: target, budget: high_r, init: ""}
  target_100k: {baseline: target, budget: 100000, updates: 100000, init: ""}  # the reference a user would otherwise pay for
  source: {baseline: source, init: "", bc_weight: 2.5}  # source data uncompensated, zero-shot on the target
