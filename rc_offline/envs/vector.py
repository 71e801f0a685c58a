"""N worlds of one (robot, task) as a Gymnasium vector env: the batched steppers
(:class:`~rc_offline.envs.world.BatchedWorlds`,
:class:`~rc_offline.envs.locomotion.BatchedLocomotionWorlds`) behind every rc-offline id's
``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``.

Gymnasium's semantics, as ``SyncVectorEnv`` of N single worlds has them: batched spaces,
``reset(seed=s)`` seeds world i with s + i (a list: one seed each; None continues each
world's stream), and next-step autoreset (``AutoresetMode.NEXT_STEP``): the step after a
world's episode ends resets that world instead of stepping it, with reward 0 and neither
flag set. So N worlds from ``reset(seed=s)`` step exactly like N single worlds seeded
s, s+1, ... that reset (without a seed) when their episode ends.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from rc_offline.cards import (
    AnyRobotCard,
    AnyTaskCard,
    card_family,
    check_pair,
    load_robot,
    load_task,
)


def batched_worlds(robot: str | AnyRobotCard, task: str | AnyTaskCard, n: int,
                   episode_steps: int | None = None, threads: int = 1):
    """The batched stepper of (robot, task), of whichever family the cards are, with
    ``episode_steps`` (None: the family's time limit); ``threads`` applies to the
    locomotion worlds' MuJoCo batch (a reacher steps on the caller's thread)."""
    robot, task = load_robot(robot), load_task(task)
    check_pair(robot, task)
    if card_family(robot) == "reacher":
        from rc_offline.envs.world import EPISODE_STEPS, BatchedWorlds

        return BatchedWorlds(robot, task, n, episode_steps or EPISODE_STEPS)
    from rc_offline.envs.locomotion import EPISODE_STEPS, BatchedLocomotionWorlds

    return BatchedLocomotionWorlds(robot, task, n, episode_steps or EPISODE_STEPS, threads)


class WorldVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` worlds of (robot, task) stepped by the project's batched stepper.

    ``max_episode_steps`` (what ``make_vec`` passes from a card's id) or ``episode_steps``
    set the time limit, else the world's own (50 steps for a reacher, 1000 for a
    locomotion robot). ``info`` of a step holds, per world, the locomotion worlds'
    ``x_velocity`` and ``signals`` (a :class:`LocomotionSignals` of (N,) arrays, what a
    single world's ``info['signals']`` holds) or a reacher's fingertip-goal ``distance``,
    each with Gymnasium's ``_name`` mask (False for the worlds that were reset instead).
    ``num_threads`` > 1 steps a locomotion batch on that many threads, the same bits (one by
    default: the vector env shares its machine with the learner).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, robot: str | AnyRobotCard, task: str | AnyTaskCard,
                 max_episode_steps: int | None = None, episode_steps: int | None = None,
                 num_threads: int = 1):
        self.worlds = batched_worlds(robot, task, num_envs, max_episode_steps or episode_steps,
                                     num_threads)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = self.worlds.single_spaces
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._locomotion = card_family(self.worlds.robot) == "locomotion"
        self._ended = np.zeros(num_envs, bool)  # episodes that ended at the last step

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if options and "reset_mask" in options:
            raise ValueError("reset_mask is not supported: reset() resets every world, and a "
                             "world whose episode ended resets itself at the next step")
        seeds = self._seeds(seed)
        fresh = [i for i, s in enumerate(seeds) if s is not None]
        if fresh:
            obs = self.worlds.reset_worlds(fresh, [seeds[i] for i in fresh])
        streams = [i for i, s in enumerate(seeds) if s is None]
        if streams:
            obs = self.worlds.reset_worlds(streams)
        self._ended[:] = False
        return obs, {}

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        """One seed per world, as ``SyncVectorEnv`` hands them out; a world never seeded
        and given None draws a seed from the OS, as a Gymnasium env does."""
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
        return [np.random.SeedSequence().entropy if s is None and rng is None else s
                for s, rng in zip(seeds, self.worlds.rngs, strict=True)]

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        ended = np.flatnonzero(self._ended) if self._ended.any() else ()
        if len(ended) == self.num_envs:  # every world starts its next episode (a reacher's)
            obs = self.worlds.reset_worlds(ended)
            reward, terminated = np.zeros(self.num_envs), np.zeros(self.num_envs, bool)
            truncated, info = terminated.copy(), {}
        else:
            # the ended worlds step too, then reset: a locomotion reset clears the whole
            # state (mj_resetData), so the step leaves no trace; a reacher world cannot get
            # here, its worlds' episodes all end together
            obs, reward, terminated, truncated, *extra = self.worlds.step(np.asarray(actions))
            stepped = np.ones(self.num_envs, bool)  # the mask of every info entry
            info = self._step_info(obs, extra, stepped)
            if len(ended):
                obs = self.worlds.reset_worlds(ended)
                reward[ended], terminated[ended], truncated[ended] = 0.0, False, False
                stepped[ended] = False
        self._ended = terminated | truncated
        return obs, reward, terminated, truncated, info

    def _step_info(self, obs: np.ndarray, extra: list, stepped: np.ndarray) -> dict[str, Any]:
        if self._locomotion:
            (signals,) = extra
            return {"x_velocity": signals.x_velocity, "_x_velocity": stepped,
                    "signals": signals, "_signals": stepped}
        from rc_offline.envs.tasks import distance

        return {"distance": distance(self.worlds.task, obs), "_distance": stepped}
