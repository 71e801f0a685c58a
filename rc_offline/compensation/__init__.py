"""Reward compensation (SPEC §3): domain classifiers for dynamics, task rewards, their sum."""

from rc_offline.compensation.classifiers import ClassifierConfig, DomainClassifiers
from rc_offline.compensation.combined import alpha_scale, combined_reward
from rc_offline.compensation.task import (
    RewardModel,
    RewardModelConfig,
    delta_r_task,
    delta_r_task_learned,
    relabel_goals,
)

__all__ = ["ClassifierConfig", "DomainClassifiers", "RewardModel", "RewardModelConfig",
           "alpha_scale", "combined_reward", "delta_r_task", "delta_r_task_learned",
           "relabel_goals"]
