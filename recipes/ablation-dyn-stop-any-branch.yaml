# ablation-dyn-stop-any-branch: dyn-stop's learner changes on data that reaches both ways equally
# Run: .venv/bin/python benchmarks/bench_transfer.py --recipes ablation-dyn-stop-any-branch --seeds 5 --updates 5000
id: ablation-dyn-stop-any-branch
title: "Ablations on dyn-stop with either-branch data: arm1/euclid -> arm1-stop/euclid"
description: >
  The elbow-stop pair with source experts that draw the elbow branch per episode, half and
  half (mixed-any-branch, the data dyn-stop used before it took mixed-minus-branch), with
  DARC's defaults (plain) and with dyn-stop's learner changes (feasibility-weighted
  behaviour cloning, classifier input noise 0.3), offline and online.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed-any-branch, episodes: 1000, seed: 0}
targets:
  - {robot: arm1-stop, task: euclid}
config:
  updates: 10000
  budget: 1000
seeds: 5
variants:
  plain: {}
  no_dyn: {dynamics_compensation: false}
  bcf_noise_03: {bc_feasibility: true, classifier_noise: 0.3}
  online_plain: {source_online: true}
  online_no_dyn: {source_online: true, dynamics_compensation: false}
  online_bcf_noise_03: {source_online: true, bc_feasibility: true, classifier_noise: 0.3}
  source: {baseline: source}
