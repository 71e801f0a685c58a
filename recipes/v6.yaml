# v6: Compensation-driven exploration on the V5 setups (and 'vica' = reversed)
# Run: rc-offline run recipes/v6.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v6
title: "Compensation-driven exploration on the V5 setups (and 'vica' = reversed)"
description: >
  Paper V6 (Figures 11-12). The V5a setup (arm1/euclid -> arm2/manhattan) and, tagged
  vica, the reversed V5b setup (arm2/manhattan -> arm1/euclid), with the entropy
  coefficient modulated per sample by |delta_r|: alpha(s,a) = alpha (1 + theta |delta_r| /
  scale). Compare with runs/v5a and runs/v5b.
algorithm: single
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
  - {robot: arm2, task: manhattan, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm2, task: manhattan}
  - {robot: arm1, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
  explore_theta: 1.0
seeds: 5
variants:
  v6_low_r_algo: {source: [arm1-euclid-mixed], budget: low_r}
  v6_high_r_algo: {source: [arm1-euclid-mixed], budget: high_r, updates: high_r}
  v6_vica_low_r_algo: {robot: arm1, task: euclid, source: [arm2-manhattan-mixed], budget: low_r}
  v6_vica_high_r_algo: {robot: arm1, task: euclid, source: [arm2-manhattan-mixed], budget: high_r, updates: high_r}
  target: {baseline: target, budget: low_r}
  target_high_r: {baseline: target, budget: high_r, updates: high_r}
  target_vica: {robot: arm1, task: euclid, baseline: target, budget: low_r}
  target_vica_high_r: {robot: arm1, task: euclid, baseline: target, budget: high_r, updates: high_r}
  source: {source: [arm1-euclid-mixed], baseline: source}
  source_vica: {robot: arm1, task: euclid, source: [arm2-manhattan-mixed], baseline: source}
