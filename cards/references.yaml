# Reference returns (the 100 of the normalised score) of worlds whose model-based
# expert does not apply (an under-actuated arm, a post it steers into): the best
# evaluation return of a long target-only SAC run
# on that world, with the command that produced it. Written by
# benchmarks/store_reference.py; an entry holds only for the card fingerprints.
arm1-broken/euclid:
  at_updates: 25000
  command: rc-offline transfer --baseline target --robot arm1-broken --task euclid --budget 30k --updates 30000 --eval-every 5000 --seed 0
  date: '2026-12-16'
  episodes: 50
  final_return: -3.4841
  machine: 2-vCPU Intel Xeon (fifth session), 1 torch thread
  return: -3.0118
  robot_fingerprint: 4f51dfd5a85867e1
  task_fingerprint: 96ce38891fab5553
arm1-broken/manhattan:
  at_updates: 25000
  command: rc-offline transfer --baseline target --robot arm1-broken --task manhattan --budget 30k --updates 30000 --eval-every 5000 --seed 0
  date: '2026-12-16'
  episodes: 50
  final_return: -9.5962
  machine: 2-vCPU Intel Xeon (fifth session), 1 torch thread
  return: -9.4803
  robot_fingerprint: 4f51dfd5a85867e1
  task_fingerprint: 7602bce30a92da9a
