"""Locomotion rewards from recorded signals, on numpy arrays or torch tensors.

A locomotion observation leaves out what the reward needs (the x position, the contact
forces' cost), so each step also yields :class:`LocomotionSignals`; a dataset stores them
next to the action, and :func:`locomotion_reward` turns them into the reward of any task for
the same base. The worlds compute their own reward through the same function, so recorded
data and live stepping agree bit for bit.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from rc_offline.cards import LocomotionTaskCard

SIGNAL_NAMES = ("x_before", "x_after", "x_velocity", "y_velocity", "contact_sq", "healthy")


class LocomotionSignals(NamedTuple):
    """Per step, with any leading batch shape (numpy or torch).

    ``x_before``/``x_after`` are the x position the base's v5 reward differentiates
    (``qpos[0]``; Ant: the torso's ``xpos``, as Ant-v5's ``main_body``), ``x_velocity`` =
    (after - before) / dt and ``y_velocity`` its y counterpart (0 except Ant).
    ``contact_sq`` is the sum of squared external contact forces, clipped to the base's
    ``contact_force_range`` (Ant; 0 elsewhere): Ant-v5's contact cost without its weight.
    ``healthy`` is Gymnasium's ``is_healthy`` after the step (always true for HalfCheetah).
    The control cost is not a signal: it comes from the recorded action.
    """

    x_before: Any
    x_after: Any
    x_velocity: Any
    y_velocity: Any
    contact_sq: Any
    healthy: Any

    def index(self, i: Any) -> LocomotionSignals:
        """The signals of row(s) ``i`` of a batch."""
        return LocomotionSignals(*(v[i] for v in self))


_NUMPY_TYPES = (np.ndarray, np.generic, float, int, bool)  # built once: a world calls per step


def _xp(x: Any):
    if isinstance(x, _NUMPY_TYPES):
        return np
    import torch

    return torch


def progress(task: LocomotionTaskCard, x_velocity: Any) -> Any:
    """The task's progress term from the x velocity (m/s)."""
    w = task.forward_reward_weight
    if task.reward == "forward":
        return w * x_velocity
    if task.reward == "backward":
        return -w * x_velocity
    return -w * _xp(x_velocity).abs(x_velocity - task.target_speed)


def _sum_of_squares(xp: Any, action: Any) -> Any:
    """``square(a).sum(-1)``; for numpy the ufunc reduce that ``ndarray.sum`` calls (the
    same bits) without the Python wrapper around it, which a single world pays each step."""
    if xp is np:
        return np.add.reduce(np.square(action), axis=-1)
    return xp.square(action).sum(-1)


def locomotion_reward(task: LocomotionTaskCard, signals: LocomotionSignals, action: Any) -> Any:
    """r(s, a, s') of ``task`` from the step's signals and action.

    The operations are Gymnasium v5's, in its order (``(progress + healthy) - (ctrl +
    contact)``, the control cost in the action's own dtype, as ``np.sum(np.square(a))`` on
    Gymnasium's float32 actions), so ``forward`` on an unshifted base is bit for bit the
    reward ``gymnasium.make(base)`` returns.
    """
    xp = _xp(signals.x_velocity)
    healthy = signals.healthy * task.healthy_reward
    rewards = progress(task, signals.x_velocity) + healthy
    ctrl = task.ctrl_cost_weight * _sum_of_squares(xp, action)
    if task.contact_cost_weight:
        return rewards - (ctrl + task.contact_cost_weight * signals.contact_sq)
    return rewards - ctrl
