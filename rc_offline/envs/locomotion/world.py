"""Locomotion worlds: a (base-model robot card, locomotion task card) pair as a Gymnasium env,
and a batched stepper; unshifted cards step exactly like ``gymnasium.make(base)``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from rc_offline.cards import (
    AnyRobotCard,
    AnyTaskCard,
    BaseModelCard,
    LocomotionTaskCard,
    check_pair,
    load_robot,
    load_task,
)
from rc_offline.envs.locomotion.model import BASE_DYNAMICS, BaseDynamics, build_locomotion_model
from rc_offline.envs.locomotion.rewards import LocomotionSignals, locomotion_reward
from rc_offline.envs.world import integration_state, set_integration_state

EPISODE_STEPS = 1000  # Gymnasium's max_episode_steps of every v5 locomotion env


def load_pair(robot: str | AnyRobotCard, task: str | AnyTaskCard
              ) -> tuple[BaseModelCard, LocomotionTaskCard]:
    """The two cards of a locomotion world; a reacher card or a task for another base is
    refused in one line (:func:`rc_offline.cards.check_pair`)."""
    robot, task = load_robot(robot), load_task(task)
    check_pair(robot, task)
    return robot, task  # type: ignore[return-value]


def initial_state(model: mujoco.MjModel, dyn: BaseDynamics,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """qpos, qvel at reset, drawn as the v5 env's ``reset_model`` draws them (qpos noise
    first, then qvel), so a shared seed gives a shared start."""
    s = dyn.reset_noise_scale
    qpos = model.qpos0 + rng.uniform(low=-s, high=s, size=model.nq)
    if dyn.qvel_noise == "normal":
        qvel = np.zeros(model.nv) + s * rng.standard_normal(model.nv)
    else:
        qvel = np.zeros(model.nv) + rng.uniform(low=-s, high=s, size=model.nv)
    return qpos, qvel


def observe(dyn: BaseDynamics, qpos: np.ndarray, qvel: np.ndarray,
            contact: np.ndarray | None) -> np.ndarray:
    """The v5 observation of each row: qpos without the leading position(s), qvel (clipped
    for Hopper/Walker2d), and Ant's clipped external contact forces of every body but the
    world (``contact``: (n, nbody, 6), already clipped)."""
    vel = qvel if dyn.clip_qvel is None else np.clip(qvel, -dyn.clip_qvel, dyn.clip_qvel)
    parts = [qpos[:, dyn.skip_qpos:], vel]
    if dyn.contact_forces:
        parts.append(contact[:, 1:].reshape(len(qpos), -1))
    return np.concatenate(parts, axis=1)


def is_healthy(dyn: BaseDynamics, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Gymnasium v5's ``is_healthy`` of each row (strict bounds, except Ant's z): the rule
    of :func:`healthy_from_obs` on the unclipped state, plus the finiteness of the
    positions the observation leaves out (Ant checks its whole state)."""
    ok = healthy_from_obs(dyn, np.concatenate([qpos[:, dyn.skip_qpos:], qvel], axis=1))
    if dyn.health == "ant":
        ok &= np.isfinite(qpos[:, : dyn.skip_qpos]).all(axis=1)
    return ok


def healthy_from_obs(dyn: BaseDynamics, obs: Any) -> Any:
    """Gymnasium v5's health rule read from observations (numpy or torch, (..., obs_dim):
    qpos without its leading position(s), then qvel), also for steps no simulator took (a
    dynamics model's predictions). From a real observation it is exact for HalfCheetah,
    Walker2d and Ant; Hopper's observation clips qvel to +-10, inside the +-100 health
    bound, so only a velocity beyond 100 (which falls anyway) is missed."""
    import torch

    if dyn.health == "none":
        return obs[..., 0] == obs[..., 0]  # all true, same type and shape
    z = obs[..., 0]  # the first observed qpos: z (Hopper, Walker2d: qpos[1]; Ant: qpos[2])
    (zlo, zhi), (alo, ahi) = dyn.healthy_z_range, dyn.healthy_angle_range
    finite = (torch.isfinite(obs) if isinstance(obs, torch.Tensor) else np.isfinite(obs))
    if dyn.health == "ant":
        return finite.all(-1) & (zlo <= z) & (z <= zhi)
    angle = obs[..., 1]
    ok = (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)
    if dyn.health == "hopper":
        slo, shi = dyn.healthy_state_range
        rest = obs[..., 1:]
        ok = ok & ((slo < rest) & (rest < shi)).all(-1)
    return ok


class BatchedLocomotionWorlds:
    """N copies of one locomotion world stepped together; world i equals
    :class:`LocomotionWorld` reset with ``seeds[i]``, bit for bit.

    A tight loop over N ``MjData`` (``mj_step`` with the base's frame skip, then, for Ant
    only, ``mj_rnePostConstraint`` for the contact forces its observation and cost read;
    the other bases read only qpos/qvel, which it does not touch), then vectorised
    observations, health and reward. Each world counts its own steps: a world that
    terminated or truncated steps on until :meth:`reset_worlds` resets it.
    """

    def __init__(self, robot: str | AnyRobotCard, task: str | AnyTaskCard, n: int,
                 episode_steps: int = EPISODE_STEPS):
        self.robot, self.task = load_pair(robot, task)
        self.model = build_locomotion_model(self.robot)
        self.dyn = BASE_DYNAMICS[self.robot.base]
        self.n, self.episode_steps = n, episode_steps
        self.frame_skip = self.dyn.frame_skip
        self.dt = self.model.opt.timestep * self.frame_skip
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        self.rngs: list[np.random.Generator | None] = [None] * n
        m = self.model
        self._qpos, self._qvel = np.zeros((n, m.nq)), np.zeros((n, m.nv))
        self._contact = np.zeros((n, m.nbody, 6)) if self.dyn.contact_forces else None
        self._xy = np.zeros((n, 2))  # the x (and y) of the reward, after the last step
        self.t = np.zeros(n, int)
        self._obs = np.zeros((n, self.obs_dim))

    @property
    def obs_dim(self) -> int:
        m = self.model
        return (m.nq - self.dyn.skip_qpos + m.nv
                + ((m.nbody - 1) * 6 if self.dyn.contact_forces else 0))

    @property
    def action_low_high(self) -> tuple[np.ndarray, np.ndarray]:
        """The actuator ctrlrange, as Gymnasium's action space (float32)."""
        low, high = self.model.actuator_ctrlrange.copy().astype(np.float32).T
        return low, high

    def reset(self, seeds: list[int] | np.ndarray) -> np.ndarray:
        """Reset every world, world i from a generator seeded with ``seeds[i]`` (Gymnasium's
        ``reset(seed=seeds[i])``); the generators are kept for :meth:`reset_worlds`."""
        if len(seeds) != self.n:
            raise ValueError(f"need {self.n} seeds, got {len(seeds)}")
        return self.reset_worlds(np.arange(self.n), seeds)

    def reset_worlds(self, indices: list[int] | np.ndarray,
                     seeds: list[int] | np.ndarray | None = None) -> np.ndarray:
        """Reset the worlds ``indices`` only (e.g. those that terminated); ``seeds`` None
        draws from each world's own generator, as Gymnasium's ``reset()`` without a seed
        continues its stream. Returns the observations of all worlds."""
        indices = np.asarray(indices, int).reshape(-1)
        if seeds is not None and len(seeds) != len(indices):
            raise ValueError(f"need {len(indices)} seeds, got {len(seeds)}")
        for k, i in enumerate(indices):
            if seeds is not None:
                self.rngs[i] = np.random.default_rng(int(seeds[k]))
            if self.rngs[i] is None:
                raise ValueError(f"world {i} was never seeded; pass seeds")
            self.set_state(int(i), *initial_state(self.model, self.dyn, self.rngs[i]))
        if len(indices):
            self._obs[indices] = self._observe(indices)
        return self._obs.copy()

    def set_state(self, i: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """World i at (qpos, qvel), as Gymnasium's reset leaves it: ``mj_resetData`` (which
        also clears the solver's warm start), the state, ``mj_forward``; step count 0."""
        data = self.datas[i]
        mujoco.mj_resetData(self.model, data)
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(self.model, data)
        self._read(i, data)
        self.t[i] = 0

    def _read(self, i: int, data: mujoco.MjData) -> None:
        self._qpos[i], self._qvel[i] = data.qpos, data.qvel
        if self._contact is not None:
            self._contact[i] = data.cfrc_ext
        if self.dyn.x_body is None:
            self._xy[i, 0] = data.qpos[0]
        else:  # Ant-v5: the main body's xpos, as the last stage of the step left it
            self._xy[i] = data.xpos[self.dyn.x_body, :2]

    def _observe(self, rows: np.ndarray | slice) -> np.ndarray:
        contact = None
        if self._contact is not None:
            lo, hi = self.dyn.contact_force_range
            contact = np.clip(self._contact[rows], lo, hi)
        return observe(self.dyn, self._qpos[rows], self._qvel[rows], contact)

    def step(self, actions: np.ndarray):
        """Step every world once; returns ``(obs, reward, terminated, truncated, signals)``,
        arrays over worlds. ``actions`` keep their dtype for the control cost (Gymnasium's
        are float32); MuJoCo clamps them to ctrlrange as Gymnasium's env does."""
        actions = np.asarray(actions).reshape(self.n, self.model.nu)
        model, nstep, contact = self.model, self.frame_skip, self._contact is not None
        before = self._xy.copy()
        for i, data in enumerate(self.datas):
            data.ctrl[:] = actions[i]
            mujoco.mj_step(model, data, nstep=nstep)
            if contact:
                mujoco.mj_rnePostConstraint(model, data)
            self._read(i, data)
        self.t += 1
        self._obs = self._observe(slice(None))
        signals = self._signals(before)
        reward = locomotion_reward(self.task, signals, actions)
        terminated = ~signals.healthy & self.task.terminate_when_unhealthy
        truncated = self.t >= self.episode_steps
        return self._obs.copy(), reward, terminated, truncated, signals

    def _signals(self, before: np.ndarray) -> LocomotionSignals:
        velocity = (self._xy - before) / self.dt
        if self._contact is not None:
            lo, hi = self.dyn.contact_force_range
            flat = np.clip(self._contact, lo, hi).reshape(self.n, -1)
            contact_sq = np.square(flat).sum(axis=1)
        else:
            contact_sq = np.zeros(self.n)
        return LocomotionSignals(before[:, 0], self._xy[:, 0].copy(), velocity[:, 0],
                                 velocity[:, 1], contact_sq,
                                 is_healthy(self.dyn, self._qpos, self._qvel))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Full qpos, qvel of every world, (n, nq) and (n, nv): the observation leaves out x."""
        return self._qpos.copy(), self._qvel.copy()


class LocomotionWorld(gym.Env):
    """One locomotion world; an unshifted card with its ``*-forward`` task steps exactly like
    ``gymnasium.make(base)`` (TimeLimit included): the same observations, rewards,
    terminations and truncations from the same seed.

    ``terminated`` when unhealthy (Hopper, Walker2d, Ant, if the task says
    ``terminate_when_unhealthy``), ``truncated`` after ``episode_steps`` steps, kept apart
    as Gymnasium's TimeLimit keeps them. ``info['signals']`` holds the step's
    :class:`LocomotionSignals`, what a dataset stores to recompute rewards.
    """

    metadata = {"render_modes": []}

    def __init__(self, robot: str | AnyRobotCard = "halfcheetah-v5",
                 task: str | AnyTaskCard = "halfcheetah-forward",
                 episode_steps: int = EPISODE_STEPS):
        self._worlds = BatchedLocomotionWorlds(robot, task, 1, episode_steps)
        self.robot, self.task = self._worlds.robot, self._worlds.task
        self.model, self.data = self._worlds.model, self._worlds.datas[0]
        self.episode_steps, self.dt = episode_steps, self._worlds.dt
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self._worlds.obs_dim,),
                                                np.float64)
        low, high = self._worlds.action_low_high
        self.action_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        worlds = self._worlds
        worlds.set_state(0, *initial_state(self.model, worlds.dyn, self.np_random))
        obs = worlds._observe(slice(None))
        worlds._obs = obs
        return obs[0].copy(), {"x_position": float(worlds._xy[0, 0])}

    def step(self, action):
        action = np.asarray(action)
        if action.shape != (self.model.nu,):
            raise ValueError(f"action must have shape ({self.model.nu},), got {action.shape}")
        obs, reward, terminated, truncated, signals = self._worlds.step(action[None])
        info = {"signals": signals.index(0), "x_velocity": float(signals.x_velocity[0])}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        qpos, qvel = self._worlds.state()
        return qpos[0], qvel[0]

    def checkpoint_state(self) -> dict:
        """JSON-able mid-episode state: MuJoCo's integration state, the step count, the
        observation as seen and the reward's x (and y) position, which Ant reads from the
        last stage of the step and no state restore recomputes."""
        worlds = self._worlds
        return {"physics": integration_state(self.model, self.data).tolist(),
                "t": int(worlds.t[0]), "world_obs": worlds._obs[0].tolist(),
                "xy": worlds._xy[0].tolist()}

    def restore_checkpoint_state(self, state: dict) -> None:
        """Inverse of :meth:`checkpoint_state`: the next step is the checkpointed one's."""
        worlds = self._worlds
        set_integration_state(self.model, self.data, state["physics"])
        worlds._read(0, self.data)
        worlds._obs[0] = state["world_obs"]
        worlds._xy[0] = state["xy"]
        worlds.t[0] = int(state["t"])
