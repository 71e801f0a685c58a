# ODRL's reference returns for the robot cards that match an ODRL task and level: scores on
# ODRL's scale are 100 (R - min) / (max - min). Read from OffDynamicsRL/off-dynamics-rl,
# commit 34bba73, envs/infos.py (REF_MIN_SCORE / REF_MAX_SCORE). ODRL measured them on gym
# 0.18's MuJoCo models (mujoco-py); our worlds are Gymnasium's v5 models, whose random
# policy is measured next to these floors in docs/RESULTS.md, "Beyond the reacher".
# The unshifted cards are ODRL's source domains; ODRL has no entry of their own, so they
# take the floor and expert that ODRL gives every kinematic and morphology level of the robot.
source: OffDynamicsRL/off-dynamics-rl@34bba73 envs/infos.py
worlds:
  halfcheetah-v5: {task: halfcheetah-forward, odrl: halfcheetah-kinematic-thighjnt-medium (shared), min: -280.178953, max: 12135.0}
  halfcheetah-gravity-0.5: {task: halfcheetah-forward, odrl: halfcheetah-gravity-0.5, min: -280.178953, max: 9509.15}
  halfcheetah-friction-0.5: {task: halfcheetah-forward, odrl: halfcheetah-friction-0.5, min: -280.178953, max: 7357.0712890625}
  halfcheetah-kinematic-medium: {task: halfcheetah-forward, odrl: halfcheetah-kinematic-thighjnt-medium, min: -280.178953, max: 12135.0}
  halfcheetah-morph-medium: {task: halfcheetah-forward, odrl: halfcheetah-morph-torso-medium, min: -280.178953, max: 12135.0}
  hopper-v5: {task: hopper-forward, odrl: hopper-kinematic-legjnt-medium (shared), min: -26.3360015397715, max: 3234.3}
  hopper-gravity-0.5: {task: hopper-forward, odrl: hopper-gravity-0.5, min: -26.3360015397715, max: 3234.3}
  hopper-friction-0.5: {task: hopper-forward, odrl: hopper-friction-0.5, min: -26.3360015397715, max: 3234.3}
  hopper-kinematic-medium: {task: hopper-forward, odrl: hopper-kinematic-legjnt-medium, min: -26.3360015397715, max: 3234.3}
  hopper-morph-medium: {task: hopper-forward, odrl: hopper-morph-torso-medium, min: -26.3360015397715, max: 3234.3}
  walker2d-v5: {task: walker2d-forward, odrl: walker2d-kinematic-footjnt-medium (shared), min: 10.079455055289959, max: 4592.3}
  ant-v5: {task: ant-forward, odrl: ant-kinematic-anklejnt-medium (shared), min: -325.6, max: 5139.832}
  walker2d-gravity-0.5: {task: walker2d-forward, odrl: walker2d-gravity-0.5, min: 10.079455055289959, max: 5194.713}
  walker2d-friction-0.5: {task: walker2d-forward, odrl: walker2d-friction-0.5, min: 10.079455055289959, max: 4229.348}
  walker2d-kinematic-medium: {task: walker2d-forward, odrl: walker2d-kinematic-footjnt-medium, min: 10.079455055289959, max: 4592.3}
  walker2d-morph-medium: {task: walker2d-forward, odrl: walker2d-morph-torso-medium, min: 10.079455055289959, max: 4592.3}
  ant-gravity-0.5: {task: ant-forward, odrl: ant-gravity-0.5, min: -325.6, max: 4317.065}
  ant-friction-0.5: {task: ant-forward, odrl: ant-friction-0.5, min: -325.6, max: 8301.338}
