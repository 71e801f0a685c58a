"""Gymnasium's MuJoCo v5 locomotion robots (HalfCheetah, Hopper, Walker2d, Ant) as robot cards
with ODRL's shifts, their locomotion tasks, and worlds that step exactly like Gymnasium's."""

from rc_offline.base_models import BASE_DYNAMICS, BaseDynamics
from rc_offline.base_models.mjspec import model_names
from rc_offline.envs.locomotion.model import build_locomotion_model, shifted_spec
from rc_offline.envs.locomotion.rewards import SIGNAL_NAMES, LocomotionSignals, locomotion_reward
from rc_offline.envs.locomotion.world import (
    EPISODE_STEPS,
    BatchedLocomotionWorlds,
    LocomotionWorld,
    initial_state,
    load_pair,
)

__all__ = [
    "BASE_DYNAMICS", "EPISODE_STEPS", "SIGNAL_NAMES", "BaseDynamics", "BatchedLocomotionWorlds",
    "LocomotionSignals", "LocomotionWorld", "build_locomotion_model", "initial_state",
    "load_pair", "locomotion_reward", "model_names", "shifted_spec",
]
