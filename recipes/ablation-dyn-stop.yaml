# ablation-dyn-stop: the learner and estimator changes tried on dyn-stop, each alone
# Run: .venv/bin/python benchmarks/bench_transfer.py --recipes ablation-dyn-stop --seeds 1 --updates 5000
id: ablation-dyn-stop
title: "Ablations on dyn-stop: arm1/euclid (mostly the infeasible elbow branch) -> arm1-stop/euclid"
description: >
  The world pair and data of recipes/dyn-stop.yaml with DARC's defaults (classifier input
  noise 1.0, behaviour cloning on every source sample), and one change per variant: the
  feasibility-weighted behaviour cloning and the classifier noise that dyn-stop ships, the
  dynamics weight, the temperature scaling, and the replay oracle that tells the estimator from
  the learner. Seed 0 at 5000 updates: single-seed differences under ~8 points are noise
  (docs/BENCHMARKS.md, "Dynamics gaps").
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed-minus-branch-80, episodes: 1000, seed: 0}  # the minus branch in 80% of episodes
targets:
  - {robot: arm1-stop, task: euclid}
config:
  updates: 10000
  budget: 1000
seeds: 1
variants:
  plain: {}                                      # DARC's classifier noise, BC on every sample
  no_dyn: {dynamics_compensation: false}
  bcf: {bc_feasibility: true}
  noise_03: {classifier_noise: 0.3}
  noise_01: {classifier_noise: 0.1}
  bcf_noise_03: {bc_feasibility: true, classifier_noise: 0.3}   # what dyn-stop ships
  bcf_noise_01: {bc_feasibility: true, classifier_noise: 0.1}
  w_dyn_5: {w_dynamics: 5.0}
  bcf_w_dyn_5: {bc_feasibility: true, w_dynamics: 5.0}
  no_temperature: {dynamics_temperature: false}
  oracle: {dynamics_oracle: true}
  oracle_bcf: {dynamics_oracle: true, bc_feasibility: true}
  online_plain: {source_online: true}
  online_no_dyn: {source_online: true, dynamics_compensation: false}
  online_bcf: {source_online: true, bc_feasibility: true}
  online_w_dyn_5: {source_online: true, w_dynamics: 5.0}
  online_no_temperature: {source_online: true, dynamics_temperature: false}
  online_oracle: {source_online: true, dynamics_oracle: true}
  source: {baseline: source}
