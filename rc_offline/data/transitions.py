"""The in-memory form of experience shared by envs (rollouts), data (I/O) and transfer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Transitions:
    """Flat arrays of N transitions, in episode order (numpy, float32 on disk)."""

    observation: np.ndarray  # (N, 10)
    action: np.ndarray  # (N, 2)
    next_observation: np.ndarray  # (N, 10)
    reward: np.ndarray  # (N,)
    done: np.ndarray  # (N,) bool: the true MDP ended (never in reacher worlds)
    truncated: np.ndarray  # (N,) bool: time limit hit; bootstrap through it
    episode_index: np.ndarray  # (N,) int64
    frame_index: np.ndarray  # (N,) int64
    metadata: dict = field(default_factory=dict)  # robot/task cards, policy, seed, version

    def __len__(self) -> int:
        return int(self.observation.shape[0])

    @property
    def num_episodes(self) -> int:
        return int(np.unique(self.episode_index).size)

    def episode_returns(self) -> np.ndarray:
        _, inverse = np.unique(self.episode_index, return_inverse=True)
        return np.bincount(inverse, weights=self.reward.astype(np.float64))

    @staticmethod
    def concatenate(parts: list[Transitions]) -> Transitions:
        """Join parts, renumbering episodes so they stay distinct."""
        offset, episodes = 0, []
        for p in parts:
            episodes.append(p.episode_index - p.episode_index.min() + offset if len(p) else
                            p.episode_index)
            offset += p.num_episodes
        cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in
               ("observation", "action", "next_observation", "reward", "done", "truncated",
                "frame_index")}
        return Transitions(episode_index=np.concatenate(episodes), metadata=dict(parts[0].metadata),
                           **cat)
