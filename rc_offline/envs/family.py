"""One world interface over the two world families (``reacher``, ``locomotion``).

Code above ``envs/`` builds worlds, computes a task's reward and asks what a task family
allows through these functions, never by testing which family a card belongs to:

- :func:`make_world`: a Gymnasium env of (robot, task) with ``reset(seed=)``, ``step``,
  and ``checkpoint_state()`` / ``restore_checkpoint_state()`` for a bit-exact resume;
- :func:`target_reward`: r(s, a, s') of a task from a transition and, where the family needs
  them, the step's recorded reward signals (locomotion: x velocity, health, contacts);
- :func:`terminated`: whether a step ending in an observation ends its episode (for steps
  a dynamics model predicted);
- :func:`relabels_goals`: whether a task family has goals a source transition can be seen
  with (the reacher's goal region; rotation about the base joint is a reacher thing).
"""

from __future__ import annotations

from typing import Any

from rc_offline.cards import AnyRobotCard, AnyTaskCard, card_family, check_pair
from rc_offline.envs.layout import layout_of


def make_world(robot: AnyRobotCard, task: AnyTaskCard):
    """The Gymnasium env of (robot, task), of whichever family the cards are."""
    check_pair(robot, task)
    if card_family(robot) == "reacher":
        from rc_offline.envs.world import ReacherWorld

        return ReacherWorld(robot, task)
    from rc_offline.envs.locomotion import LocomotionWorld

    return LocomotionWorld(robot, task)


def relabels_goals(task: AnyTaskCard) -> bool:
    """The task family has goals that a source transition can be relabelled with."""
    return card_family(task) == "reacher"


def target_reward(task: AnyTaskCard, obs: Any, action: Any, next_obs: Any,
                  signals: Any = None) -> Any:
    """r(s, a, s') of ``task`` (numpy or torch, any batch shape); ``signals`` (..., S) are
    the step's recorded reward signals in the world layout's ``signal_names`` order, which
    a locomotion task needs (its observation leaves out the x position)."""
    if card_family(task) == "reacher":
        from rc_offline.envs.tasks import task_reward

        return task_reward(task, obs, action, next_obs)
    from rc_offline.envs.locomotion import LocomotionSignals, locomotion_reward

    if signals is None:
        raise ValueError(f"task {task.name!r} needs the recorded reward signals of each step")
    columns = [signals[..., i] for i in range(signals.shape[-1])]
    return locomotion_reward(task, LocomotionSignals(*columns), action)


def terminated(robot: AnyRobotCard, task: AnyTaskCard, next_obs: Any) -> Any:
    """Whether a step that ends in ``next_obs`` ends its episode (numpy or torch bools), for
    steps no simulator took (a dynamics model's rollouts): a reacher runs to its time
    limit; a locomotion task whose robot falls ends there (Gymnasium's ``is_healthy``)."""
    if card_family(robot) == "reacher" or not getattr(task, "terminate_when_unhealthy", False):
        return next_obs[..., 0] != next_obs[..., 0]  # all false, same type and shape
    from rc_offline.base_models import BASE_DYNAMICS
    from rc_offline.envs.locomotion.world import healthy_from_obs

    return ~healthy_from_obs(BASE_DYNAMICS[robot.base], next_obs)


__all__ = ["layout_of", "make_world", "relabels_goals", "target_reward", "terminated"]
