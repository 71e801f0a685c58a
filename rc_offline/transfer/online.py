"""Online source mode: the free source simulator stepped with the current policy.

This is the paper's Algorithm 1 line 4 (D_source <- D_source U ROLLOUT(pi, M_source)): the
source robot practises with target-task goals (goals do not change dynamics), its rewards
are the source task's, and compensation converts them like any other source transition.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from rc_offline.cards import TaskCard
from rc_offline.data.transitions import Transitions
from rc_offline.envs.tasks import sample_goals
from rc_offline.envs.world import BatchedWorlds
from rc_offline.transfer.sources import SourceData


class _LoggedRollouts:
    """What both online sources share: their finished episodes written as a dataset."""

    def transitions(self, metadata: dict) -> Transitions | None:
        raise NotImplementedError

    def write_dataset(self, out: Path, metadata: dict) -> Path | None:
        from rc_offline.data.lerobot_io import write_dataset

        tr = self.transitions(metadata)
        return None if tr is None else write_dataset(tr, out)


class OnlineSource(_LoggedRollouts):
    """N source worlds, one step each per call; transitions go into ``source``."""

    def __init__(self, source: SourceData, goal_task: TaskCard, n: int, seed: int):
        self.source, self.goal_task = source, goal_task
        self.worlds = BatchedWorlds(source.robot, source.task, n)
        self.rng = np.random.default_rng([seed, 3])
        self.episodes = 0
        self.steps = 0
        self.obs = self._reset()
        self._log: list[tuple] = []

    def _reset(self) -> np.ndarray:
        n = self.worlds.n
        seeds = [np.random.SeedSequence([int(self.rng.integers(2**31)), self.episodes + i])
                 .generate_state(1)[0] for i in range(n)]
        self.episodes += n
        return self.worlds.reset(seeds, goals=sample_goals(self.goal_task, n, self.rng))

    def step(self, act: Callable[[np.ndarray], np.ndarray]) -> None:
        action = np.clip(act(self.obs), -1.0, 1.0)
        next_obs, reward, done, truncated = self.worlds.step(action)
        device = self.source.obs.device

        def t(x):
            return torch.as_tensor(np.asarray(x), dtype=torch.float32, device=device)

        self.source.append(obs=t(self.obs), action=t(action), reward=t(reward),
                           next_obs=t(next_obs), done=t(done))
        self._log.append((self.obs, action, next_obs, reward, done, truncated))
        self.steps += self.worlds.n
        self.obs = self._reset() if truncated[0] else next_obs

    def transitions(self, metadata: dict) -> Transitions | None:
        """Finished online episodes, episode-major, for logging as a LeRobot dataset."""
        steps = self.worlds.episode_steps
        full = len(self._log) // steps * steps
        if full == 0:
            return None
        cols = [np.stack([entry[i] for entry in self._log[:full]]) for i in range(6)]
        n, chunks = self.worlds.n, full // steps
        # (chunks*steps, n, ...) -> (chunks, n, steps, ...) -> flat episode-major
        def flat(x):
            x = x.reshape(chunks, steps, n, *x.shape[2:]).swapaxes(1, 2)
            return x.reshape(chunks * n * steps, *x.shape[3:])

        obs, action, next_obs, reward, done, truncated = (flat(c) for c in cols)
        episodes = chunks * n
        return Transitions(obs, action, next_obs, reward, done, truncated,
                           episode_index=np.repeat(np.arange(episodes), steps),
                           frame_index=np.tile(np.arange(steps), episodes), metadata=metadata)

class OnlineLocomotionSource(_LoggedRollouts):
    """:class:`OnlineSource` for a locomotion source world: N worlds, each reset on its own
    when it falls or hits the time limit; steps keep their reward signals, so the target
    task's reward is recomputed on them as on the fixed data."""

    def __init__(self, source: SourceData, n: int, seed: int):
        from rc_offline.envs.locomotion import BatchedLocomotionWorlds

        self.source = source
        self.worlds = BatchedLocomotionWorlds(source.robot, source.task, n)
        self.low, self.high = self.worlds.action_low_high
        rng = np.random.default_rng([seed, 3])
        self.obs = self.worlds.reset(rng.integers(2**31, size=n))
        self.steps = 0
        self._running: list[list[tuple]] = [[] for _ in range(n)]
        self._finished: list[list[tuple]] = []

    def step(self, act: Callable[[np.ndarray], np.ndarray]) -> None:
        action = np.clip(act(self.obs), self.low, self.high).astype(np.float32)
        next_obs, reward, done, truncated, signals = self.worlds.step(action)
        signals = np.stack([np.asarray(v, np.float64) for v in signals], axis=1)
        device = self.source.obs.device

        def t(x):
            return torch.as_tensor(np.asarray(x), dtype=torch.float32, device=device)

        self.source.append(obs=t(self.obs), action=t(action), reward=t(reward),
                           next_obs=t(next_obs), done=t(done), signals=t(signals))
        ended = done | truncated
        for i in range(self.worlds.n):
            self._running[i].append((self.obs[i], action[i], next_obs[i], reward[i], done[i],
                                     truncated[i], signals[i]))
            if ended[i]:
                self._finished.append(self._running[i])
                self._running[i] = []
        self.steps += self.worlds.n
        self.obs = (self.worlds.reset_worlds(np.flatnonzero(ended)) if ended.any()
                    else next_obs)

    def transitions(self, metadata: dict) -> Transitions | None:
        """Finished online episodes in the order they ended."""
        if not self._finished:
            return None
        cols = [np.stack([row[i] for ep in self._finished for row in ep]) for i in range(7)]
        lengths = [len(ep) for ep in self._finished]
        obs, action, next_obs, reward, done, truncated, signals = cols
        return Transitions(obs, action, next_obs, reward, done.astype(bool),
                           truncated.astype(bool),
                           episode_index=np.repeat(np.arange(len(lengths)), lengths),
                           frame_index=np.concatenate([np.arange(n) for n in lengths]),
                           metadata=metadata, signals=signals)


def online_source(source: SourceData, goal_task: TaskCard, n: int, seed: int):
    """The free source simulator of ``source``'s world, of whichever family it is."""
    from rc_offline.cards import card_family

    if card_family(source.robot) == "locomotion":
        return OnlineLocomotionSource(source, n, seed)
    return OnlineSource(source, goal_task, n, seed)
