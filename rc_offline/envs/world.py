"""Reacher worlds: a (robot card, task card) pair as a Gymnasium env, and a batched stepper."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from rc_offline.cards import RobotCard, TaskCard, card_family, check_pair, load_robot, load_task
from rc_offline.envs.mjcf import build_model
from rc_offline.envs.tasks import ACTION_DIM, OBS_DIM, distance, sample_goal, task_reward
from rc_offline.errors import RcOfflineError

EPISODE_STEPS = 50


@dataclass(frozen=True)
class WorldSpec:
    """What identifies a world; cards are resolved once."""

    robot: RobotCard
    task: TaskCard

    @classmethod
    def of(cls, robot: str | RobotCard, task: str | TaskCard) -> WorldSpec:
        robot, task = load_robot(robot), load_task(task)
        check_pair(robot, task)
        if card_family(robot) != "reacher":
            raise RcOfflineError(f"robot card {robot.name!r} is a {card_family(robot)} robot; "
                                 "reacher worlds take reacher cards (arm1, arm2, reacher-v5, ...)")
        return cls(robot, task)

    @property
    def name(self) -> str:
        return f"{self.robot.name}/{self.task.name}"


def initial_state(model: mujoco.MjModel, task: TaskCard,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """qpos, qvel at reset, drawn in Reacher-v5's order so a shared seed gives a shared start."""
    qpos = rng.uniform(low=-0.1, high=0.1, size=model.nq) + model.qpos0
    qpos[-2:] = sample_goal(task, rng)
    qvel = rng.uniform(low=-0.005, high=0.005, size=model.nv)
    qvel[-2:] = 0.0
    return qpos, qvel


def observe(data: mujoco.MjData, fingertip: int, target: int) -> np.ndarray:
    theta = data.qpos[:2]
    vec = data.xipos[fingertip] - data.xipos[target]
    return np.concatenate([np.cos(theta), np.sin(theta), data.qpos[2:], data.qvel[:2], vec[:2]])


def reseed(rngs: list[np.random.Generator | None], indices: np.ndarray,
           seeds: list[int] | np.ndarray | None) -> None:
    """The reset generators of worlds ``indices`` of a batch: ``seeds[k]`` seeds world
    ``indices[k]`` afresh (Gymnasium's ``reset(seed=...)``); ``seeds`` None keeps each world's
    own, whose stream the reset continues (Gymnasium's ``reset()``)."""
    if seeds is not None and len(seeds) != len(indices):
        raise ValueError(f"need {len(indices)} seeds, got {len(seeds)}")
    for k, i in enumerate(indices):
        if seeds is not None:
            rngs[i] = np.random.default_rng(int(seeds[k]))
        if rngs[i] is None:
            raise ValueError(f"world {i} was never seeded; pass seeds")


_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


def integration_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo's full integration state of ``data`` (what a bit-exact resume needs)."""
    physics = np.zeros(mujoco.mj_stateSize(model, _INTEGRATION))
    mujoco.mj_getState(model, data, physics, _INTEGRATION)
    return physics


def set_integration_state(model: mujoco.MjModel, data: mujoco.MjData, physics) -> None:
    mujoco.mj_setState(model, data, np.asarray(physics, dtype=np.float64), _INTEGRATION)


def world_spaces() -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """One reacher world's observation and action spaces (Reacher-v5's)."""
    return (gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64),
            gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32))


class ReacherWorld(gym.Env):
    """One world; ``reacher-v5`` × ``reacher-v5`` steps exactly like Gymnasium's Reacher-v5.

    Episodes are truncated (never terminated) after ``episode_steps`` steps, as in Reacher-v5
    (None: never, the time limit is a ``TimeLimit`` wrapper's, as behind a Gymnasium id).
    """

    metadata = {"render_modes": []}

    def __init__(self, robot: str | RobotCard = "arm1", task: str | TaskCard = "euclid",
                 episode_steps: int | None = EPISODE_STEPS):
        self.spec_ = WorldSpec.of(robot, task)
        self.robot, self.task = self.spec_.robot, self.spec_.task
        self.model = build_model(self.robot)
        self.data = mujoco.MjData(self.model)
        self._tip = self.model.body("fingertip").id
        self._target = self.model.body("target").id
        self.episode_steps = episode_steps
        self.dt = self.robot.control_dt
        self.observation_space, self.action_space = world_spaces()
        self._t = 0
        self._obs = np.zeros(OBS_DIM)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        qpos, qvel = initial_state(self.model, self.task, self.np_random)
        if options and "goal" in options:
            qpos[-2:] = options["goal"]
        self.set_state(qpos, qvel)
        self._t = 0
        return self._obs.copy(), {}

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._obs = observe(self.data, self._tip, self._target)

    def checkpoint_state(self) -> dict:
        """JSON-able mid-episode state: the whole integration state (warm starts included),
        the step count and the observation as it was seen."""
        return {"physics": integration_state(self.model, self.data).tolist(), "t": self._t,
                "world_obs": self._obs.tolist()}

    def restore_checkpoint_state(self, state: dict) -> None:
        """Inverse of :meth:`checkpoint_state`: the next step is bit-identical to the one
        the checkpointed world would have taken (the observation is not recomputed)."""
        set_integration_state(self.model, self.data, state["physics"])
        self._obs = np.array(state.get("world_obs", state["obs"]), dtype=np.float64)
        self._t = int(state["t"])

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        obs = self._obs
        self.data.ctrl[:] = action
        mujoco.mj_step(self.model, self.data, nstep=self.robot.frame_skip)
        mujoco.mj_rnePostConstraint(self.model, self.data)
        self._obs = observe(self.data, self._tip, self._target)
        self._t += 1
        reward = float(task_reward(self.task, obs, action, self._obs))
        info = {"distance": float(distance(self.task, self._obs))}
        truncated = self.episode_steps is not None and self._t >= self.episode_steps
        return self._obs.copy(), reward, False, truncated, info


class BatchedWorlds:
    """N copies of one world stepped together; world i equals ``ReacherWorld`` reset with
    ``seeds[i]``, bit for bit.

    A tight loop over N ``MjData``: ``mujoco.rollout`` is no faster per step here (the
    physics, 4 RK4 stages x 2 substeps, is ~14 us of the step), and after ``mj_step`` the
    fingertip position Reacher-v5 observes comes from the last RK4 stage, which only the
    ``MjData`` itself holds.
    """

    def __init__(self, robot: str | RobotCard, task: str | TaskCard, n: int,
                 episode_steps: int | None = EPISODE_STEPS):
        self.spec_ = WorldSpec.of(robot, task)
        self.robot, self.task = self.spec_.robot, self.spec_.task
        self.model = build_model(self.robot)
        self.n = n
        self.episode_steps = episode_steps
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        self._tip = self.model.body("fingertip").id
        self._target = self.model.body("target").id
        self._obs = np.zeros((n, OBS_DIM))
        self._qpos = np.zeros((n, self.model.nq))
        self._qvel = np.zeros((n, 2))
        self._vec = np.zeros((n, 2))
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.t = np.zeros(n, int)

    @property
    def single_spaces(self) -> tuple[gym.spaces.Box, gym.spaces.Box]:
        """The observation and action spaces of one world (:class:`ReacherWorld`'s)."""
        return world_spaces()

    def reset(self, seeds: list[int] | np.ndarray, goals: np.ndarray | None = None) -> np.ndarray:
        """Reset every world; ``goals`` (n, 2) overrides the task's goals (goals do not
        affect dynamics, so a source world may be rolled out with target-task goals)."""
        if len(seeds) != self.n:
            raise ValueError(f"need {self.n} seeds, got {len(seeds)}")
        return self.reset_worlds(np.arange(self.n), seeds, goals)

    def reset_worlds(self, indices: list[int] | np.ndarray,
                     seeds: list[int] | np.ndarray | None = None,
                     goals: np.ndarray | None = None) -> np.ndarray:
        """Reset the worlds ``indices`` only, world ``indices[k]`` from a generator seeded
        with ``seeds[k]`` (``ReacherWorld.reset(seed=...)``) or, with ``seeds`` None, from its
        own generator, as Gymnasium's ``reset()`` without a seed continues its stream.
        Returns the observations of all worlds."""
        indices = np.asarray(indices, int).reshape(-1)
        reseed(self.rngs, indices, seeds)
        for k, i in enumerate(indices):
            qpos, qvel = initial_state(self.model, self.task, self.rngs[i])
            if goals is not None:
                qpos[-2:] = goals[k]
            data = self.datas[i]
            data.qpos[:], data.qvel[:], data.time = qpos, qvel, 0.0
            mujoco.mj_forward(self.model, data)
            self._obs[i] = observe(data, self._tip, self._target)
        self.t[indices] = 0
        return self._obs.copy()

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions, dtype=np.float64).reshape(self.n, ACTION_DIM)
        obs = self._obs.copy()
        model, nstep, tip, target = self.model, self.robot.frame_skip, self._tip, self._target
        qpos, qvel, vec = self._qpos, self._qvel, self._vec
        for i, data in enumerate(self.datas):
            data.ctrl[:] = actions[i]
            mujoco.mj_step(model, data, nstep=nstep)
            qpos[i] = data.qpos
            qvel[i] = data.qvel[:2]
            vec[i] = data.xipos[tip, :2] - data.xipos[target, :2]
        # the same arithmetic as observe(), vectorised over worlds
        theta = qpos[:, :2]
        self._obs = np.concatenate([np.cos(theta), np.sin(theta), qpos[:, 2:], qvel, vec], axis=1)
        self.t += 1
        reward = task_reward(self.task, obs, actions, self._obs)
        truncated = self.t >= (self.episode_steps or np.inf)
        return self._obs.copy(), reward, np.zeros(self.n, bool), truncated

    def qpos(self) -> np.ndarray:
        """Full qpos (joints and goal) of every world, (n, nq): what a camera view replays."""
        return np.stack([d.qpos for d in self.datas])

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact qpos[:2], qvel[:2] of every world (observations only hold cos/sin)."""
        return (np.stack([d.qpos[:2] for d in self.datas]),
                np.stack([d.qvel[:2] for d in self.datas]))
