"""Roll behaviour policies out in batched worlds and return flat transitions (for collect)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rc_offline.cards import card_dict, load_robot, load_task
from rc_offline.data.transitions import Transitions
from rc_offline.envs.policies import MIXTURE, MIXTURES, Policy, make_policy
from rc_offline.envs.world import BatchedWorlds


def episode_seeds(seed: int, first: int, count: int) -> np.ndarray:
    """Reset seeds of episodes ``first..first+count`` of a collection run with ``seed``:
    independent streams per episode, so runs with nearby seeds do not overlap."""
    return np.array([np.random.SeedSequence([seed, k]).generate_state(1)[0]
                     for k in range(first, first + count)], dtype=np.uint64)


def mixture_counts(episodes: int, shares: dict[str, float] = MIXTURE) -> dict[str, int]:
    """Episodes per behaviour policy of ``mixed``; largest remainders keep the total exact."""
    raw = {k: episodes * v for k, v in shares.items()}
    counts = {k: int(v) for k, v in raw.items()}
    for k in sorted(raw, key=lambda k: raw[k] - counts[k], reverse=True)[:episodes - sum(counts.values())]:
        counts[k] += 1
    return counts


_FIELDS = ("observation", "action", "next_observation", "reward", "done", "truncated")


def _rollout(worlds: BatchedWorlds, policy: Policy, seeds: np.ndarray,
             rng: np.random.Generator, poses: bool = False) -> dict[str, np.ndarray]:
    """One batch of episodes; ``poses`` adds ``qpos`` (B, T, nq), the full joint positions
    at each frame's observation, for rendering camera views afterwards (reading them changes
    nothing in the simulation)."""
    obs = worlds.reset(seeds)
    policy.reset(obs, rng)
    steps, qpos = [], []
    for _ in range(worlds.episode_steps):
        if poses:
            qpos.append(worlds.qpos())
        action = np.clip(policy.act(obs), -1.0, 1.0)
        next_obs, reward, terminated, truncated = worlds.step(action)
        steps.append((obs, action, next_obs, reward, terminated, truncated))
        obs = next_obs
    # (T, B, ...) -> (B, T, ...): episode-major order
    out = {name: np.swapaxes(np.stack([s[i] for s in steps]), 0, 1)
           for i, name in enumerate(_FIELDS)}
    if poses:
        out["qpos"] = np.swapaxes(np.stack(qpos), 0, 1)
    return out


def rollout_transitions(robot: str, task: str, policy: str | Policy, episodes: int, seed: int = 0,
                        batch: int = 64, progress: Callable[[int], None] | None = None,
                        policy_name: str | None = None) -> Transitions:
    """``episodes`` episodes of ``policy`` in world (robot, task), episode-major.

    ``policy`` is a behaviour policy name (``mixed`` = :data:`MIXTURE`) or a Policy object.
    ``progress(n)`` is called after every batch of n finished episodes.
    """
    return _rollout_all(robot, task, policy, episodes, seed, batch, progress, policy_name)[0]


def rollout_with_poses(robot: str, task: str, policy: str | Policy, episodes: int,
                       seed: int = 0, batch: int = 64,
                       progress: Callable[[int], None] | None = None,
                       policy_name: str | None = None) -> tuple[Transitions, np.ndarray]:
    """:func:`rollout_transitions` plus each transition's qpos (N, nq) at its observation:
    the same transitions, bit for bit, and what camera views are rendered from."""
    transitions, qpos = _rollout_all(robot, task, policy, episodes, seed, batch, progress,
                                     policy_name, poses=True)
    return transitions, qpos


def _rollout_all(robot, task, policy, episodes, seed, batch, progress, policy_name,
                 poses: bool = False) -> tuple[Transitions, np.ndarray | None]:
    robot_card, task_card = load_robot(robot), load_task(task)
    if isinstance(policy, str) and policy in MIXTURES:
        plan = [(name, n) for name, n in mixture_counts(episodes, MIXTURES[policy]).items()
                if n]
    else:
        plan = [(policy, episodes)]
    chunks, labels, first = [], [], 0
    for item, count in plan:
        pol = make_policy(item, robot_card, task_card) if isinstance(item, str) else item
        for start in range(0, count, batch):
            n = min(batch, count - start)
            worlds = BatchedWorlds(robot_card, task_card, n)
            rng = np.random.default_rng([seed, first, 1])
            chunks.append(_rollout(worlds, pol, episode_seeds(seed, first, n), rng, poses))
            labels += [item if isinstance(item, str) else (policy_name or "custom")] * n
            first += n
            if progress is not None:
                progress(n)
    if not chunks:
        raise ValueError("rollout_transitions needs at least one episode")
    steps = chunks[0]["reward"].shape[1]
    arrays = {k: np.concatenate([c[k] for c in chunks]).reshape(episodes * steps, -1)
              for k in chunks[0]}
    qpos = arrays.pop("qpos", None)
    for k in ("reward", "done", "truncated"):
        arrays[k] = arrays[k].reshape(-1)
    name = policy if isinstance(policy, str) else (policy_name or "custom")
    metadata = {
        "robot": card_dict(robot_card), "task": card_dict(task_card), "policy": name,
        "seed": int(seed), "episodes": int(episodes), "episode_policies": labels,
        "mixture": dict(MIXTURES[name]) if name in MIXTURES else None,
    }
    from rc_offline import __version__

    metadata["rc_offline_version"] = __version__
    return Transitions(
        episode_index=np.repeat(np.arange(episodes, dtype=np.int64), steps),
        frame_index=np.tile(np.arange(steps, dtype=np.int64), episodes),
        metadata=metadata, **arrays), qpos
