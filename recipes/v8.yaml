# v8: Multiple transfer, Algorithm 3 (Transfer_2): M11, M22 -> M12, M21
# Run: rc-offline run recipes/v8.yaml [--seeds 5] [--jobs 2]; report: rc-offline report runs/
id: v8
title: "Multiple transfer, Algorithm 3 (Transfer_2): M11, M22 -> M12, M21"
description: >
  Paper V8 (Figure 13). Sources M11 = arm1/euclid and M22 = arm2/manhattan; targets M12 =
  arm1/manhattan (task compensation from M11, dynamics compensation from M22) and M21 =
  arm2/euclid, four policies trained together with shared classifiers. Curves and scores
  are those of the run's target world M12 (robot/task).
algorithm: multi
sources:
  - {robot: arm1, task: euclid, policy: mixed, episodes: 1000, seed: 0}
  - {robot: arm2, task: manhattan, policy: mixed, episodes: 1000, seed: 0}
targets:
  - {robot: arm1, task: manhattan}
  - {robot: arm2, task: euclid}
budgets:
  low_r: 1000     # 20 episodes of 50 steps
  high_r: 10000   # "one-to-one": as many target steps as learner updates
config:
  updates: 10000
seeds: 5
variants:
  v8_low_r_algo: {budget: low_r}
  v8_high_r_algo: {budget: high_r, updates: high_r}
  target: {algorithm: single, baseline: target, budget: low_r}
  target_high_r: {algorithm: single, baseline: target, budget: high_r, updates: high_r}
  # zero-shot: the same-task source M22 = arm2/manhattan on M12 = arm1/manhattan
  source: {algorithm: single, baseline: source, source: [arm2-manhattan-mixed]}
