# Reference returns of worlds where the model-based expert may fall short of
# near-optimal (an under-actuated arm, a post in the workspace): the best evaluation
# return of a long target-only SAC run on that world, with the command that
# produced it. The 100 of the normalised score is the better of this and the
# expert. Written by benchmarks/store_reference.py; an entry holds only for the
# card fingerprints.
arm1-broken/euclid:
  at_updates: 25000
  command: rc-offline transfer --baseline target --robot arm1-broken --task euclid --budget 30k --updates 30000 --eval-every 5000 --seed 0
  date: '2026-12-16'
  episodes: 50
  final_return: -3.4841
  machine: 2-vCPU Intel Xeon (AVX-512), KVM, 1 torch thread
  return: -3.0118
  robot_fingerprint: 4f51dfd5a85867e1
  task_fingerprint: 96ce38891fab5553
arm1-broken/manhattan:
  at_updates: 25000
  command: rc-offline transfer --baseline target --robot arm1-broken --task manhattan --budget 30k --updates 30000 --eval-every 5000 --seed 0
  date: '2026-12-16'
  episodes: 50
  final_return: -9.5962
  machine: 2-vCPU Intel Xeon (AVX-512), KVM, 1 torch thread
  return: -9.4803
  robot_fingerprint: 4f51dfd5a85867e1
  task_fingerprint: 7602bce30a92da9a
arm1-obstacle/euclid:
  at_updates: 30000
  command: rc-offline transfer --baseline target --robot arm1-obstacle --task euclid --budget 30k --updates 30000 --eval-every 5000 --seed 0
  date: '2026-12-16'
  episodes: 50
  final_return: -1.8745
  machine: 2-vCPU Intel Xeon (AVX-512), KVM, 1 torch thread, other runs sharing the cores
  return: -1.8745
  robot_fingerprint: e623f9cb3917d461
  task_fingerprint: 96ce38891fab5553
arm1-obstacle/manhattan:
  at_updates: 30000
  command: rc-offline transfer --baseline target --robot arm1-obstacle --task manhattan --budget 30k --updates 30000 --eval-every 5000 --seed 0
  date: '2026-12-16'
  episodes: 50
  final_return: -3.8507
  machine: 2-vCPU Intel Xeon (AVX-512), KVM, 1 torch thread, other runs sharing the cores
  return: -3.8507
  robot_fingerprint: e623f9cb3917d461
  task_fingerprint: 7602bce30a92da9a
halfcheetah-v5/halfcheetah-backward:
  at_updates: 50000
  command: rc-offline transfer --baseline target --robot halfcheetah-v5 --task halfcheetah-backward --budget 50k --updates 50000 --eval-every 5000 --eval-episodes 10 --checkpoint-every 5000 --seed 0
  date: '2026-12-17'
  episodes: 10
  final_return: 4234.7064
  machine: 'D: 2-vCPU AMD EPYC (AVX2), 1 torch thread, other runs sharing the cores'
  return: 4234.7064
  robot_fingerprint: b1257387259e9b77
  task_fingerprint: 1af741e2a96544ae
hopper-v5/hopper-target-speed:
  at_updates: 30000
  command: rc-offline transfer --baseline target --robot hopper-v5 --task hopper-target-speed --budget 50k --updates 50000 --eval-every 5000 --eval-episodes 10 --checkpoint-every 5000 --seed 0
  date: '2026-12-17'
  episodes: 10
  final_return: 95.695
  machine: 'D: 2-vCPU AMD EPYC (AVX2), 1 torch thread, other runs sharing the cores'
  return: 97.5001
  robot_fingerprint: 37e5c2f37d03995f
  task_fingerprint: ff31de73d2efb15a
