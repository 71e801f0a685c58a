"""MuJoCo reacher worlds generated from robot and task cards (no learning code here)."""

import gymnasium as gym

ENV_ID = "rc_offline/Reacher-v0"

if ENV_ID not in gym.registry:
    # gymnasium.make("rc_offline/Reacher-v0", robot="arm2", task="manhattan")
    gym.register(ENV_ID, entry_point="rc_offline.envs.world:ReacherWorld")
