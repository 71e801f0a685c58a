"""MuJoCo reacher worlds generated from robot and task cards (no learning code here)."""

from rc_offline import register_envs

ENV_ID = "rc_offline/Reacher-v0"

# ``import rc_offline`` registers it too (lazily); this module imports Gymnasium anyway
register_envs()
