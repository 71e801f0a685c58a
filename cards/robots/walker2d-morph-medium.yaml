name: walker2d-morph-medium
description: Walker2d-v5 with a torso 1.6 times as long, grown up from the hip (z 1.05..1.69), and twice as thick (radius 0.1), as ODRL (OffDynamicsRL/off-dynamics-rl@34bba73) envs/mujoco/assets/walker2d_morph_torso_medium.xml
base: Walker2d-v5
geom_size_scale:
  torso: [1.6, 2.0]
