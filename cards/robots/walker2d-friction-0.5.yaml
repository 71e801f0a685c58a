name: walker2d-friction-0.5
description: Walker2d-v5 with every geom's friction halved, the floor's included (its default .7 .1 .1 -> .35 .05 .05; torso, thighs, legs .9 -> .45; feet 1.9 -> .95), as ODRL (OffDynamicsRL/off-dynamics-rl@34bba73) envs/mujoco/assets/walker2d_friction_0.5.xml, whose gym model gave the right foot .9 (-> .45) where Gymnasium's v5 gives both feet 1.9
base: Walker2d-v5
friction_scale: 0.5
