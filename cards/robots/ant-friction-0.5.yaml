name: ant-friction-0.5
description: Ant-v5 with every geom's friction halved, the floor's included (the default 1 .5 .5 -> .5 .25 .25), as ODRL (OffDynamicsRL/off-dynamics-rl@34bba73) envs/mujoco/assets/ant_friction_0.5.xml
base: Ant-v5
friction_scale: 0.5
