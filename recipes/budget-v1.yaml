# budget-v1: the budget curve of V1 (arm1/euclid -> arm2/euclid, dynamics only)
# Run: rc-offline run recipes/budget-v1.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: budget-v1
title: "Budget curve: V1 (arm1/euclid -> arm2/euclid, dynamics only)"
description: >
  Final score against the target budget: compensated transfer with and
  without delta_r_dynamics at 0 (task compensation only, no classifiers), 50, 100, 250, 1000 and
  10000 target steps, next to target-only SAC and the zero-shot source policy. Where the
  dynamics term does its work, the curve with it rises with the budget.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: euclid}
config:
  updates: 10000
seeds: 5
variants:
  b0_no_dyn: {budget: 0, dynamics_compensation: false}
  b50_algo: {budget: 50}
  b50_no_dyn: {budget: 50, dynamics_compensation: false}
  b100_algo: {budget: 100}
  b100_no_dyn: {budget: 100, dynamics_compensation: false}
  b250_algo: {budget: 250}
  b250_no_dyn: {budget: 250, dynamics_compensation: false}
  b1000_algo: {budget: 1000}
  b1000_no_dyn: {budget: 1000, dynamics_compensation: false}
  b10000_algo: {budget: 10000}
  b10000_no_dyn: {budget: 10000, dynamics_compensation: false}
  target_b1000: {baseline: target, budget: 1000}
  target_b10000: {baseline: target, budget: 10000}
  source: {baseline: source}
