"""Locomotion worlds: a (base-model robot card, locomotion task card) pair as a Gymnasium env,
and a batched stepper; unshifted cards step exactly like ``gymnasium.make(base)``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from rc_offline.base_models import BASE_DYNAMICS, BaseDynamics
from rc_offline.cards import (
    AnyRobotCard,
    AnyTaskCard,
    BaseModelCard,
    LocomotionTaskCard,
    check_pair,
    load_robot,
    load_task,
)
from rc_offline.envs.locomotion.model import build_locomotion_model
from rc_offline.envs.locomotion.rewards import LocomotionSignals, locomotion_reward
from rc_offline.envs.world import integration_state, reseed, set_integration_state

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
    """The v5 observation of each world (any leading shape: (n, nq) rows of a batch, or one
    world's (nq,)): qpos without the leading position(s), qvel (clipped for Hopper/Walker2d),
    and Ant's clipped external contact forces of every body but the world (``contact``:
    (..., nbody, 6), already clipped)."""
    vel = qvel if dyn.clip_qvel is None else np.clip(qvel, -dyn.clip_qvel, dyn.clip_qvel)
    parts = [qpos[..., dyn.skip_qpos:], vel]
    if dyn.contact_forces:
        parts.append(contact[..., 1:, :].reshape(*qpos.shape[:-1], -1))
    return np.concatenate(parts, axis=-1)


def is_healthy(dyn: BaseDynamics, qpos: np.ndarray, qvel: np.ndarray) -> Any:
    """Gymnasium v5's ``is_healthy`` of each world (any leading shape; strict bounds, except
    Ant's z): the rule of :func:`healthy_from_obs` on the unclipped state, plus the
    finiteness of the positions the observation leaves out (Ant checks its whole state)."""
    if dyn.health == "none":  # healthy_from_obs's rule, without building the state it skips
        first = qpos[..., dyn.skip_qpos]
        return first == first
    ok = healthy_from_obs(dyn, np.concatenate([qpos[..., dyn.skip_qpos:], qvel], axis=-1))
    if dyn.health == "ant":
        ok &= np.isfinite(qpos[..., : dyn.skip_qpos]).all(axis=-1)
    return ok


def healthy_from_obs(dyn: BaseDynamics, obs: Any) -> Any:
    """Gymnasium v5's health rule read from observations (numpy or torch, (..., obs_dim):
    qpos without its leading position(s), then qvel), also for steps no simulator took (a
    dynamics model's predictions). From a real observation it is exact for HalfCheetah,
    Walker2d and Ant; Hopper's observation clips qvel to +-10, inside the +-100 health
    bound, so only a velocity beyond 100 (which falls anyway) is missed."""
    if dyn.health == "none":
        return obs[..., 0] == obs[..., 0]  # all true, same type and shape
    z = obs[..., 0]  # the first observed qpos: z (Hopper, Walker2d: qpos[1]; Ant: qpos[2])
    (zlo, zhi), (alo, ahi) = dyn.healthy_z_range, dyn.healthy_angle_range
    if dyn.health == "ant":
        return _isfinite(obs).all(-1) & (zlo <= z) & (z <= zhi)
    angle = obs[..., 1]
    ok = (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)
    if dyn.health == "hopper":
        slo, shi = dyn.healthy_state_range
        rest = obs[..., 1:]
        ok = ok & ((slo < rest) & (rest < shi)).all(-1)
    return ok


def _isfinite(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return np.isfinite(x)
    import torch  # only for tensors: a Gymnasium user stepping a world never loads torch

    return torch.isfinite(x)


def obs_dim_of(model: mujoco.MjModel, dyn: BaseDynamics) -> int:
    """Length of the v5 observation of ``model``."""
    return (model.nq - dyn.skip_qpos + model.nv
            + ((model.nbody - 1) * 6 if dyn.contact_forces else 0))


def world_spaces(model: mujoco.MjModel, dyn: BaseDynamics) -> tuple[gym.spaces.Box,
                                                                     gym.spaces.Box]:
    """One world's observation and action spaces, as Gymnasium's v5 env has them (the action
    bounds are the actuators' ctrlrange, float32)."""
    low, high = model.actuator_ctrlrange.copy().astype(np.float32).T
    return (gym.spaces.Box(-np.inf, np.inf, (obs_dim_of(model, dyn),), np.float64),
            gym.spaces.Box(low=low, high=high, dtype=np.float32))


def reset_data(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray,
               qvel: np.ndarray) -> None:
    """``data`` at (qpos, qvel) as Gymnasium's reset leaves it: ``mj_resetData`` (which also
    clears the solver's warm start), the state, ``mj_forward``."""
    mujoco.mj_resetData(model, data)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)


def reward_position(dyn: BaseDynamics, data: mujoco.MjData) -> tuple[float, float]:
    """The x (and y) the reward differentiates: ``qpos[0]``; Ant: its main body's xpos, as
    the last substep of the step left it (y is 0 for the planar robots)."""
    if dyn.x_body is None:
        return data.qpos[0], 0.0
    x, y = data.xpos[dyn.x_body, :2]
    return x, y


class _BatchPhysics:
    """N worlds in one ``mujoco.batch.Batch``: a single C call steps them all and qpos/qvel
    are live (n, nq)/(n, nv) views of its state rows, so no Python runs per world. MuJoCo
    keeps each world's whole integration state (warm start included), so the result is bit
    for bit one ``MjData`` per world. The bases whose observation reads no contact forces."""

    contact = None

    def __init__(self, model: mujoco.MjModel, dyn: BaseDynamics, n: int, threads: int = 1):
        from mujoco.batch import Batch

        # by default one thread, the caller's: a collection or a vector env shares the
        # machine with its learner; more threads give the same bits, MuJoCo's batch promises
        self.batch = Batch(model, n, nthread=threads)
        self.qpos, self.qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        self.xy = np.zeros((n, 2))

    def reset(self, i: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """:func:`reset_data` of world i: reset (mj_resetData), the state, mj_forward."""
        self.batch.reset([i], stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[i], self.qvel[i] = qpos, qvel
        self.batch.forward([i])
        self.xy[i, 0] = self.qpos[i, 0]

    def step(self, actions: np.ndarray, nstep: int) -> None:
        self._ctrl[:] = actions
        self.batch.step(nstep=nstep)
        self.xy[:, 0] = self.qpos[:, 0]


class _DataLoopPhysics:
    """One ``MjData`` per world stepped in a Python loop, for Ant: its observation and cost
    read the contact forces that ``mj_rnePostConstraint`` computes after the step, which a
    ``mujoco.batch.Batch`` never calls."""

    def __init__(self, model: mujoco.MjModel, dyn: BaseDynamics, n: int, threads: int = 1):
        self.model, self.dyn = model, dyn  # one thread: the loop holds the GIL between steps
        self.datas = [mujoco.MjData(model) for _ in range(n)]
        self.qpos, self.qvel = np.zeros((n, model.nq)), np.zeros((n, model.nv))
        self.contact = np.zeros((n, model.nbody, 6)) if dyn.contact_forces else None
        self.xy = np.zeros((n, 2))

    def reset(self, i: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        reset_data(self.model, self.datas[i], qpos, qvel)
        self._read(i, self.datas[i])

    def step(self, actions: np.ndarray, nstep: int) -> None:
        model, contact = self.model, self.contact is not None
        for i, data in enumerate(self.datas):
            data.ctrl[:] = actions[i]
            mujoco.mj_step(model, data, nstep=nstep)
            if contact:
                mujoco.mj_rnePostConstraint(model, data)
            self._read(i, data)

    def _read(self, i: int, data: mujoco.MjData) -> None:
        self.qpos[i], self.qvel[i] = data.qpos, data.qvel
        if self.contact is not None:
            self.contact[i] = data.cfrc_ext
        self.xy[i] = reward_position(self.dyn, data)


class BatchedLocomotionWorlds:
    """N copies of one locomotion world stepped together; world i equals
    :class:`LocomotionWorld` reset with ``seeds[i]``, bit for bit.

    The physics of all N worlds is one ``mujoco.batch`` call (``mj_step`` with the base's
    frame skip); Ant, whose observation and cost read the contact forces, steps a loop
    over N ``MjData`` with ``mj_rnePostConstraint`` after each step (the other bases read
    only qpos/qvel, which it does not touch). Observations, health and reward are then
    vectorised over worlds. Each world counts its own steps: a world that terminated or
    truncated steps on until :meth:`reset_worlds` resets it. ``threads`` > 1 steps the
    batch's worlds on that many threads (the caller's included), with the same results.
    """

    def __init__(self, robot: str | AnyRobotCard, task: str | AnyTaskCard, n: int,
                 episode_steps: int | None = EPISODE_STEPS, threads: int = 1):
        self.robot, self.task = load_pair(robot, task)
        self.model = build_locomotion_model(self.robot)
        self.dyn = BASE_DYNAMICS[self.robot.base]
        self.n, self.episode_steps = n, episode_steps
        self.frame_skip = self.dyn.frame_skip
        self.dt = self.model.opt.timestep * self.frame_skip
        physics = _DataLoopPhysics if self.dyn.contact_forces else _BatchPhysics
        self._physics = physics(self.model, self.dyn, n, threads)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.t = np.zeros(n, int)
        self._obs = np.zeros((n, self.obs_dim))

    @property
    def obs_dim(self) -> int:
        return obs_dim_of(self.model, self.dyn)

    @property
    def action_low_high(self) -> tuple[np.ndarray, np.ndarray]:
        """The actuator ctrlrange, as Gymnasium's action space (float32)."""
        action_space = self.single_spaces[1]
        return action_space.low, action_space.high

    @property
    def single_spaces(self) -> tuple[gym.spaces.Box, gym.spaces.Box]:
        """The observation and action spaces of one world (:class:`LocomotionWorld`'s)."""
        return world_spaces(self.model, self.dyn)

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
        reseed(self.rngs, indices, seeds)
        for i in indices:
            self.set_state(int(i), *initial_state(self.model, self.dyn, self.rngs[i]))
        if len(indices):
            self._obs[indices] = self._observe(indices)
        return self._obs.copy()

    def set_state(self, i: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """World i at (qpos, qvel), as :func:`reset_data` leaves it; step count 0."""
        self._physics.reset(i, qpos, qvel)
        self.t[i] = 0

    def _observe(self, rows: np.ndarray | slice) -> np.ndarray:
        physics, contact = self._physics, None
        if physics.contact is not None:
            lo, hi = self.dyn.contact_force_range
            contact = np.clip(physics.contact[rows], lo, hi)
        return observe(self.dyn, physics.qpos[rows], physics.qvel[rows], contact)

    def step(self, actions: np.ndarray):
        """Step every world once; returns ``(obs, reward, terminated, truncated, signals)``,
        arrays over worlds. ``actions`` keep their dtype for the control cost (Gymnasium's
        are float32); MuJoCo clamps them to ctrlrange as Gymnasium's env does."""
        actions = np.asarray(actions).reshape(self.n, self.model.nu)
        before = self._physics.xy.copy()
        self._physics.step(actions, self.frame_skip)
        self.t += 1
        self._obs = self._observe(slice(None))
        signals = self._signals(before)
        reward = locomotion_reward(self.task, signals, actions)
        terminated = ~signals.healthy & self.task.terminate_when_unhealthy
        truncated = self.t >= (self.episode_steps or np.inf)
        return self._obs.copy(), reward, terminated, truncated, signals

    def _signals(self, before: np.ndarray) -> LocomotionSignals:
        physics = self._physics
        velocity = (physics.xy - before) / self.dt
        if physics.contact is not None:
            lo, hi = self.dyn.contact_force_range
            flat = np.clip(physics.contact, lo, hi).reshape(self.n, -1)
            contact_sq = np.square(flat).sum(axis=1)
        else:
            contact_sq = np.zeros(self.n)
        return LocomotionSignals(before[:, 0], physics.xy[:, 0].copy(), velocity[:, 0],
                                 velocity[:, 1], contact_sq,
                                 is_healthy(self.dyn, physics.qpos, physics.qvel))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Full qpos, qvel of every world, (n, nq) and (n, nv): the observation leaves out x."""
        return self._physics.qpos.copy(), self._physics.qvel.copy()


_NO_CONTACT = np.float64(0.0)  # the contact signal of the bases without contact forces


class LocomotionWorld(gym.Env):
    """One locomotion world; an unshifted card with its ``*-forward`` task steps exactly like
    ``gymnasium.make(base)`` (TimeLimit included): the same observations, rewards,
    terminations and truncations from the same seed.

    ``terminated`` when unhealthy (Hopper, Walker2d, Ant, if the task says
    ``terminate_when_unhealthy``), ``truncated`` after ``episode_steps`` steps (None: never,
    the time limit is a ``TimeLimit`` wrapper's, as behind a Gymnasium id), kept apart as
    Gymnasium's TimeLimit keeps them. ``info['signals']`` holds the step's
    :class:`LocomotionSignals`, what a dataset stores to recompute rewards.

    It steps its own ``MjData`` with the same functions, in the same order, as a world of
    :class:`BatchedLocomotionWorlds` (so the two agree bit for bit), without the batch's
    per-call bookkeeping, which would cost a single world half its speed.
    """

    metadata = {"render_modes": []}

    def __init__(self, robot: str | AnyRobotCard = "halfcheetah-v5",
                 task: str | AnyTaskCard = "halfcheetah-forward",
                 episode_steps: int | None = EPISODE_STEPS):
        self.robot, self.task = load_pair(robot, task)
        self.model = build_locomotion_model(self.robot)
        self.data = mujoco.MjData(self.model)
        self.dyn = BASE_DYNAMICS[self.robot.base]
        self.episode_steps = episode_steps
        self.frame_skip = self.dyn.frame_skip
        self.dt = self.model.opt.timestep * self.frame_skip
        self.observation_space, self.action_space = world_spaces(self.model, self.dyn)
        self._t, self._xy = 0, (0.0, 0.0)
        self._obs = np.zeros(self.observation_space.shape)
        # views of the MjData's own arrays (they never move), made once instead of per step
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        reset_data(self.model, self.data, *initial_state(self.model, self.dyn, self.np_random))
        self._t = 0
        self._xy = reward_position(self.dyn, self.data)
        self._obs, _ = self._observe()
        return self._obs.copy(), {"x_position": float(self._xy[0])}

    def _observe(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The observation and, for Ant, the clipped contact forces it holds."""
        dyn, contact = self.dyn, None
        if dyn.contact_forces:
            contact = np.clip(self.data.cfrc_ext, *dyn.contact_force_range)
        return observe(dyn, self._qpos, self._qvel, contact), contact

    def step(self, action):
        action = np.asarray(action)
        if action.shape != self._ctrl.shape:
            raise ValueError(f"action must have shape {self._ctrl.shape}, got {action.shape}")
        model, data, dyn = self.model, self.data, self.dyn
        x_before, y_before = self._xy
        self._ctrl[:] = action
        mujoco.mj_step(model, data, nstep=self.frame_skip)
        if dyn.contact_forces:
            mujoco.mj_rnePostConstraint(model, data)
        self._xy = x_after, y_after = reward_position(dyn, data)
        self._t += 1
        obs, contact = self._observe()
        self._obs = obs
        contact_sq = _NO_CONTACT if contact is None else np.square(contact).sum()
        signals = LocomotionSignals(x_before, x_after, (x_after - x_before) / self.dt,
                                    (y_after - y_before) / self.dt, contact_sq,
                                    is_healthy(dyn, self._qpos, self._qvel))
        reward = float(locomotion_reward(self.task, signals, action))
        terminated = self.task.terminate_when_unhealthy and not signals.healthy
        truncated = self.episode_steps is not None and self._t >= self.episode_steps
        info = {"signals": signals, "x_velocity": float(signals.x_velocity)}
        return obs.copy(), reward, terminated, truncated, info

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def checkpoint_state(self) -> dict:
        """JSON-able mid-episode state: MuJoCo's integration state, the step count, the
        observation as seen and the reward's x (and y) position, which Ant reads from the
        last stage of the step and no state restore recomputes."""
        return {"physics": integration_state(self.model, self.data).tolist(), "t": self._t,
                "world_obs": self._obs.tolist(), "xy": [float(v) for v in self._xy]}

    def restore_checkpoint_state(self, state: dict) -> None:
        """Inverse of :meth:`checkpoint_state`: the next step is the checkpointed one's."""
        set_integration_state(self.model, self.data, state["physics"])
        self._obs = np.array(state["world_obs"], dtype=np.float64)
        x, y = state["xy"]
        self._xy = (np.float64(x), np.float64(y))
        self._t = int(state["t"])
