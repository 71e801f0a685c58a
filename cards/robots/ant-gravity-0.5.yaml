name: ant-gravity-0.5
description: Ant-v5 under half gravity (-4.905 m/s^2), as ODRL (OffDynamicsRL/off-dynamics-rl@34bba73) envs/mujoco/assets/ant_gravity_0.5.xml
base: Ant-v5
gravity_scale: 0.5
