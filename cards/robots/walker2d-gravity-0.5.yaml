name: walker2d-gravity-0.5
description: Walker2d-v5 under half gravity (-4.905 m/s^2), as ODRL (OffDynamicsRL/off-dynamics-rl@34bba73) envs/mujoco/assets/walker2d_gravity_0.5.xml
base: Walker2d-v5
gravity_scale: 0.5
