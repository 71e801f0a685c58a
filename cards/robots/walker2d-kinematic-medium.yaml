name: walker2d-kinematic-medium
description: Walker2d-v5 with both foot joints' ranges halved (-45..45 -> -22.5..22.5 degrees), as ODRL (OffDynamicsRL/off-dynamics-rl@34bba73) envs/mujoco/assets/walker2d_kinematic_footjnt_medium.xml
base: Walker2d-v5
joint_range_scale:
  foot_joint: 0.5
  foot_left_joint: 0.5
