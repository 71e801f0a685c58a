"""Task rewards, goal sampling and goal relabelling on the shared 10-dim observation.

Observation layout (Gymnasium Reacher-v5): ``[cos q0, cos q1, sin q0, sin q1, goal_x, goal_y,
qd0, qd1, (tip-goal)_x, (tip-goal)_y]``. Everything here works on numpy arrays or torch
tensors with any leading batch shape, so data, compensation and evaluation share one formula.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rc_offline.cards import TaskCard

OBS_DIM = 10
ACTION_DIM = 2
GOAL = slice(4, 6)
TIP_MINUS_GOAL = slice(8, 10)
ROBOT_STATE = [0, 1, 2, 3, 6, 7]  # joint angles (as cos/sin) and velocities: no goal features
# The robot state without the base angle q0: a planar arm on an unlimited base hinge with no
# in-plane gravity has dynamics that do not depend on q0, so a classifier that sees q0 can
# tell two domains apart by *where* the arm works (task regions) instead of how it moves.
INVARIANT_STATE = [1, 3, 6, 7]


def _xp(x: Any):
    if isinstance(x, np.ndarray):
        return np
    import torch

    return torch


def distance(task: TaskCard, obs: Any) -> Any:
    """Fingertip-goal distance in the task's own metric."""
    vec = obs[..., TIP_MINUS_GOAL]
    xp = _xp(vec)
    if task.metric == "euclid":
        return xp.sqrt((vec**2).sum(-1))
    return xp.abs(vec).sum(-1)


def task_reward(task: TaskCard, obs: Any, action: Any, next_obs: Any) -> Any:
    """r(s, a, s') of ``task``: ``-w * dist - c * ||a||^2``."""
    where = next_obs if task.reward_from == "next_state" else obs
    ctrl = (action**2).sum(-1)
    return -task.distance_weight * distance(task, where) - task.control_weight * ctrl


def relabel_goal(obs: Any, goal: Any) -> Any:
    """The same robot state seen with another goal: goals do not affect dynamics."""
    tip = obs[..., TIP_MINUS_GOAL] + obs[..., GOAL]
    out = obs.copy() if isinstance(obs, np.ndarray) else obs.clone()
    out[..., GOAL] = goal
    out[..., TIP_MINUS_GOAL] = tip - goal
    return out


def rotate_about_base(obs: Any, angle: Any) -> Any:
    """The same arm state and goal turned by ``angle`` (radians, one per row) about the base
    joint: q0 shifts, goal and fingertip-goal vectors rotate, q1 and velocities stay.

    Every card's base is an unlimited vertical hinge with no in-plane gravity, so the turned
    transition is one the same robot would make with the same action (tested in test_envs).
    """
    xp = _xp(obs)
    c, s = xp.cos(angle), xp.sin(angle)
    out = obs.copy() if isinstance(obs, np.ndarray) else obs.clone()

    def turn(x_i: int, y_i: int) -> None:
        x, y = obs[..., x_i], obs[..., y_i]
        out[..., x_i], out[..., y_i] = c * x - s * y, s * x + c * y

    turn(0, 2)  # (cos q0, sin q0): q0 + angle
    turn(4, 5)  # goal
    turn(8, 9)  # fingertip - goal
    return out


def relabel_transitions(obs: Any, next_obs: Any, goals: Any, rotate: bool) -> tuple[Any, Any]:
    """Source transitions seen with target-task goals, the same goal for s and s'.

    ``rotate=False`` moves only the goal (the recorded action was taken for another goal);
    ``rotate=True`` turns the whole transition about the base so that its recorded goal
    points where ``goals`` point: the goal keeps its distance from the base, and the action
    stays the one the behaviour policy chose for that goal.
    """
    if not rotate:
        return relabel_goal(obs, goals), relabel_goal(next_obs, goals)
    xp = _xp(obs)
    recorded = obs[..., GOAL]
    angle = (xp.arctan2(goals[..., 1], goals[..., 0])
             - xp.arctan2(recorded[..., 1], recorded[..., 0]))
    return rotate_about_base(obs, angle), rotate_about_base(next_obs, angle)


def sample_goal(task: TaskCard, rng: np.random.Generator) -> np.ndarray:
    """One goal from the task's region.

    ``gymnasium-disc`` replays Reacher-v5's exact draws, so a shared seed gives the same goals.
    """
    g = task.goals
    if g.sampler == "gymnasium-disc":
        while True:
            goal = rng.uniform(low=-g.r_max, high=g.r_max, size=2)
            if np.linalg.norm(goal) < g.r_max:
                return goal
    u, v = rng.uniform(size=2)
    radius = math.sqrt(g.r_min**2 + u * (g.r_max**2 - g.r_min**2))  # uniform in area
    angle = math.radians(g.angle_min_deg + v * (g.angle_max_deg - g.angle_min_deg))
    return np.array([radius * math.cos(angle), radius * math.sin(angle)])


def sample_goals(task: TaskCard, n: int, rng: np.random.Generator) -> np.ndarray:
    return np.stack([sample_goal(task, rng) for _ in range(n)]) if n else np.zeros((0, 2))


def joint_state(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles and velocities recovered from observations."""
    q = np.arctan2(obs[..., 2:4], obs[..., 0:2])
    return q, obs[..., 6:8]


def sample_goals_torch(task: TaskCard, n: int, generator, device=None):
    """``n`` goals from the task's region as a float32 tensor, on the learner's device (used
    to relabel source batches each update, so it must be vectorised)."""
    import torch

    g = task.goals
    if g.sampler == "gymnasium-disc":  # uniform in the disc, like the rejection sampler
        u = torch.rand(n, generator=generator, device=device)
        v = torch.rand(n, generator=generator, device=device)
        radius = g.r_max * u.sqrt()
        angle = 2 * math.pi * v
    else:
        u = torch.rand(n, generator=generator, device=device)
        v = torch.rand(n, generator=generator, device=device)
        radius = (g.r_min**2 + u * (g.r_max**2 - g.r_min**2)).sqrt()
        angle = math.radians(g.angle_min_deg) + v * math.radians(g.angle_max_deg - g.angle_min_deg)
    return torch.stack([radius * angle.cos(), radius * angle.sin()], dim=-1)
