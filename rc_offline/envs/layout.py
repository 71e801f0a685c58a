"""What a world's data looks like, for every world family: the names (and so the sizes) of its
observation, action and reward signals, its episode length and whether it terminates.

Everything outside ``envs/`` that sizes a tensor, a LeRobot feature, a Minari space or an
MCAP channel asks :func:`layout_of` (robot card, task card) instead of assuming the reacher's
10 numbers and 2 torques. Two families stand behind it:

- ``reacher``: the planar two-link arms generated from rc-offline's own robot cards
  (Gymnasium Reacher-v5's 10-number observation, 2 torques, 50-step episodes that never
  terminate);
- ``locomotion``: Gymnasium's MuJoCo v5 robots from a base model (``base: HalfCheetah-v5``
  ...), whose observation comes from the compiled model and which terminate when unhealthy
  (Hopper, Walker2d, Ant). Their reward needs signals the observation leaves out (the x
  position, contact forces), recorded as the ``signals`` of each step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

from rc_offline.cards import AnyRobotCard, AnyTaskCard, BaseModelCard, card_family

# The 10 observation entries of every reacher world (envs/tasks.py layout) and its 2 actions.
REACHER_OBSERVATION_NAMES = ("cos_q0", "cos_q1", "sin_q0", "sin_q1", "goal_x", "goal_y", "qd0",
                             "qd1", "tip_minus_goal_x", "tip_minus_goal_y")
REACHER_ACTION_NAMES = ("torque0", "torque1")
REACHER_EPISODE_STEPS = 50


@dataclass(frozen=True)
class WorldLayout:
    """Names of a world's observation, action and signal entries, in order."""

    family: str  # 'reacher' or 'locomotion'
    observation_names: tuple[str, ...]
    action_names: tuple[str, ...]
    signal_names: tuple[str, ...]  # per-step reward signals a dataset stores (none: reacher)
    episode_steps: int  # the time limit (a truncation)
    terminates: bool  # episodes may end early (termination), e.g. a hopper that falls
    action_limit: float = 1.0  # every action entry lies in [-limit, limit]

    @property
    def obs_dim(self) -> int:
        return len(self.observation_names)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)

    @property
    def goal_conditioned(self) -> bool:
        """The observation holds a goal that a task may relabel (the reacher's)."""
        return self.family == "reacher"


REACHER_LAYOUT = WorldLayout("reacher", REACHER_OBSERVATION_NAMES, REACHER_ACTION_NAMES, (),
                             REACHER_EPISODE_STEPS, False)


def layout_of(robot: AnyRobotCard, task: AnyTaskCard | None = None) -> WorldLayout:
    """The layout of the world (robot, task); the observation depends on the robot alone."""
    if card_family(robot) == "reacher":
        return REACHER_LAYOUT
    return _locomotion_layout(robot)


@cache
def _locomotion_layout(robot: BaseModelCard) -> WorldLayout:
    import mujoco
    import numpy as np

    from rc_offline.base_models import BASE_DYNAMICS
    from rc_offline.envs.locomotion import EPISODE_STEPS, SIGNAL_NAMES
    from rc_offline.envs.locomotion.model import build_locomotion_model

    model, dyn = build_locomotion_model(robot), BASE_DYNAMICS[robot.base]
    qpos, qvel = [], []
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        nq = {0: 7, 1: 4}.get(int(model.jnt_type[j]), 1)  # free, ball, else 1
        nv = {0: 6, 1: 3}.get(int(model.jnt_type[j]), 1)
        qpos += [name] if nq == 1 else [f"{name}_{k}" for k in range(nq)]
        qvel += [f"{name}_vel"] if nv == 1 else [f"{name}_vel_{k}" for k in range(nv)]
    names = qpos[dyn.skip_qpos:] + qvel
    if dyn.contact_forces:
        for b in range(1, model.nbody):
            body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            names += [f"cfrc_{body}_{k}" for k in range(6)]
    actions = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
                    for a in range(model.nu))
    limit = float(np.abs(model.actuator_ctrlrange).max()) if model.nu else 1.0
    return WorldLayout("locomotion", tuple(names), actions, tuple(SIGNAL_NAMES), EPISODE_STEPS,
                       dyn.health != "none", limit)
