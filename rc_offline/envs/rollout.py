"""Roll behaviour policies out in batched worlds and return flat transitions (for collect).

Reacher worlds run in batches of whole 50-step episodes (they never terminate). Locomotion
worlds (``BatchedLocomotionWorlds``) end an episode at termination (a hopper that fell) or
at the 1000-step limit, so episode lengths differ: ``batch`` worlds run at once and a world
whose episode ended is reset for the next episode still to collect (auto-reset), each
episode from its own seed (:func:`episode_seeds`), so a collection is a function of
``(seed, batch, episodes)``. Transitions come out episode-major either way (contiguous per
episode, ``frame_index`` 0, 1, ...), locomotion ones with their reward signals.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rc_offline.cards import (
    AnyRobotCard,
    AnyTaskCard,
    card_dict,
    card_family,
    check_pair,
    load_robot,
    load_task,
)
from rc_offline.data.transitions import Transitions
from rc_offline.envs.policies import MIXTURE, MIXTURES, Policy, RunLoader, make_policy
from rc_offline.envs.world import BatchedWorlds
from rc_offline.errors import RcOfflineError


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


def rollout_transitions(robot: str | AnyRobotCard, task: str | AnyTaskCard,
                        policy: str | Policy, episodes: int, seed: int = 0, batch: int = 64,
                        progress: Callable[[int], None] | None = None,
                        policy_name: str | None = None, *,
                        episode_steps: int | None = None,
                        load_run: RunLoader | None = None) -> Transitions:
    """``episodes`` episodes of ``policy`` in world (robot, task), episode-major.

    ``policy`` is a behaviour policy name (``mixed`` = :data:`MIXTURE`; a locomotion robot
    takes ``random``, ``zero``, ``run:PATH``) or a Policy object. ``progress(n)`` is called
    as n episodes finish (reacher: after every batch). ``episode_steps`` shortens the time
    limit of a locomotion world (tests; None: the world's 1000 steps). ``load_run`` reads
    the policy of a ``run:PATH`` name (``rc_offline.transfer.rundir.load_policy``; None:
    such names are refused).
    """
    robot_card, task_card = load_robot(robot), load_task(task)
    if _is_locomotion(robot_card, task_card):
        return _locomotion_transitions(robot_card, task_card, policy, episodes, seed, batch,
                                       progress, policy_name, episode_steps, load_run)
    return _rollout_all(robot, task, policy, episodes, seed, batch, progress, policy_name,
                        load_run=load_run)[0]


def _is_locomotion(robot: AnyRobotCard, task: AnyTaskCard) -> bool:
    """A locomotion world; a reacher robot with a locomotion task (or the other way round)
    is refused in one line."""
    check_pair(robot, task)
    return card_family(robot) == "locomotion"


def rollout_with_poses(robot: str, task: str, policy: str | Policy, episodes: int,
                       seed: int = 0, batch: int = 64,
                       progress: Callable[[int], None] | None = None,
                       policy_name: str | None = None, *,
                       load_run: RunLoader | None = None) -> tuple[Transitions, np.ndarray]:
    """:func:`rollout_transitions` plus each transition's qpos (N, nq) at its observation:
    the same transitions, bit for bit, and what camera views are rendered from (reacher
    worlds only)."""
    if _is_locomotion(load_robot(robot), load_task(task)):
        raise RcOfflineError(f"robot {load_robot(robot).name!r}: camera views are rendered for "
                             "reacher robots only; collect locomotion data state-only")
    transitions, qpos = _rollout_all(robot, task, policy, episodes, seed, batch, progress,
                                     policy_name, poses=True, load_run=load_run)
    return transitions, qpos


def _rollout_all(robot, task, policy, episodes, seed, batch, progress, policy_name,
                 poses: bool = False, load_run: RunLoader | None = None,
                 ) -> tuple[Transitions, np.ndarray | None]:
    robot_card, task_card = load_robot(robot), load_task(task)
    if isinstance(policy, str) and policy in MIXTURES:
        plan = [(name, n) for name, n in mixture_counts(episodes, MIXTURES[policy]).items()
                if n]
    else:
        plan = [(policy, episodes)]
    chunks, labels, first = [], [], 0
    for item, count in plan:
        pol = (make_policy(item, robot_card, task_card, load_run=load_run)
               if isinstance(item, str) else item)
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


# ---------------------------------------------------------------------------------------
# Locomotion: auto-reset batches of worlds whose episodes end at different steps


def _wave_size(episodes: int, batch: int) -> int:
    """Worlds to run: at most ``batch``, spread so every wave of resets fills them (100
    episodes in batches of 64: 50 worlds, two waves of 50, no world idling for a wave)."""
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    waves = math.ceil(episodes / batch)
    return math.ceil(episodes / waves)


def _run_locomotion(robot, task, policy: Policy, seeds: np.ndarray, batch: int,
                    rng: np.random.Generator, record: bool,
                    progress: Callable[[int], None] | None, episode_steps: int | None):
    """Episodes of ``policy`` from ``seeds`` (episode k from seeds[k], started in order)
    in ``min(batch, len(seeds))`` worlds, a world reset for the next episode when its
    episode ends. Returns (returns (E,) float64, columns or None): the columns, when
    ``record``, hold every step of every episode, episode-major."""
    from rc_offline.envs.locomotion import EPISODE_STEPS, BatchedLocomotionWorlds

    total = len(seeds)
    n = _wave_size(total, batch)
    worlds = BatchedLocomotionWorlds(robot, task, n, episode_steps or EPISODE_STEPS)
    low, high = worlds.action_low_high  # float32: actions are stepped (and stored) as float32
    obs = worlds.reset(seeds[:n])
    policy.reset(obs, rng)
    episode = np.arange(n)  # the episode each world runs; -1: idle (nothing left to start)
    started, returns = n, np.zeros(total)
    log: list[tuple] = []
    while True:
        live = episode >= 0
        action = np.clip(np.asarray(policy.act(obs), dtype=np.float32), low, high)
        action[~live] = 0.0  # idle worlds step on until the last episode ends; unrecorded
        next_obs, reward, terminated, truncated, signals = worlds.step(action)
        returns[episode[live]] += reward[live]
        if record:
            log.append((episode.copy(), obs, action, next_obs, reward, terminated, truncated,
                        np.stack(signals, axis=1)))
        ended = np.flatnonzero(live & (terminated | truncated))
        obs = next_obs
        if ended.size:
            episode[ended] = -1
            restart = ended[:max(0, total - started)]
            if restart.size:
                obs = worlds.reset_worlds(restart, seeds[started:started + restart.size])
                episode[restart] = np.arange(started, started + restart.size)
                started += restart.size
            if progress is not None:
                progress(int(ended.size))
            if not (episode >= 0).any():
                break
    return returns, (_episode_major(log) if record else None)


_LOG_FIELDS = ("observation", "action", "next_observation", "reward", "done", "truncated",
               "signals")


def _episode_major(log: list[tuple]) -> dict[str, np.ndarray]:
    """Steps logged world by world (T, n, ...) as flat episode-major columns."""
    episode = np.stack([entry[0] for entry in log]).reshape(-1)  # (T * n,), time-major
    keep = np.flatnonzero(episode >= 0)
    order = keep[np.argsort(episode[keep], kind="stable")]  # by episode, then by step
    out = {}
    for i, name in enumerate(_LOG_FIELDS, start=1):
        col = np.stack([entry[i] for entry in log])
        out[name] = col.reshape(-1, *col.shape[2:])[order]
    out["episode_index"] = episode[order].astype(np.int64)
    starts = np.flatnonzero(np.r_[True, out["episode_index"][1:] != out["episode_index"][:-1]])
    lengths = np.diff(np.r_[starts, order.size])
    out["frame_index"] = np.arange(order.size, dtype=np.int64) - np.repeat(starts, lengths)
    return out


def _locomotion_policy(policy: str | Policy, robot, task, load_run: RunLoader | None) -> Policy:
    if isinstance(policy, str):
        return make_policy(policy, robot, task, load_run=load_run)
    return policy


def _locomotion_transitions(robot, task, policy: str | Policy, episodes: int, seed: int,
                            batch: int, progress, policy_name: str | None,
                            episode_steps: int | None,
                            load_run: RunLoader | None) -> Transitions:
    if episodes < 1:
        raise ValueError("rollout_transitions needs at least one episode")
    pol = _locomotion_policy(policy, robot, task, load_run)
    rng = np.random.default_rng([seed, 0, 1])
    _, cols = _run_locomotion(robot, task, pol, episode_seeds(seed, 0, episodes), batch, rng,
                              True, progress, episode_steps)
    name = policy if isinstance(policy, str) else (policy_name or "custom")
    from rc_offline import __version__

    metadata = {
        "robot": card_dict(robot), "task": card_dict(task), "policy": name,
        "seed": int(seed), "episodes": int(episodes), "episode_policies": [name] * episodes,
        "mixture": None, "rc_offline_version": __version__,
    }
    if episode_steps is not None:
        metadata["episode_steps"] = int(episode_steps)
    return Transitions(metadata=metadata, **cols)


def episode_returns_of(robot: str | AnyRobotCard, task: str | AnyTaskCard, policy: Policy,
                       seeds: np.ndarray | list[int], batch: int | None = None,
                       rng: np.random.Generator | None = None) -> np.ndarray:
    """Undiscounted return of ``policy`` in each episode started from ``seeds``, for either
    family (what evaluation needs; nothing is recorded).

    Reacher: batches of ``batch`` worlds (None: all at once) of whole episodes, as
    ``evaluation.episode_returns`` steps them (with ``seeds = EVAL_SEED + arange(E)`` and
    ``batch`` None the same returns, bit for bit). Locomotion: ``batch`` worlds (None: one
    per seed) with auto-reset, each episode ending at termination or the time limit.
    ``rng`` is the policy's generator (default: seeded with ``seeds[0]``, as evaluation's).
    """
    robot, task = load_robot(robot), load_task(task)
    seeds = np.asarray(seeds)
    if seeds.size == 0:
        return np.zeros(0)
    batch = int(seeds.size) if batch is None else int(batch)
    rng = rng if rng is not None else np.random.default_rng(int(seeds[0]))
    if _is_locomotion(robot, task):
        return _run_locomotion(robot, task, policy, seeds, batch, rng, False, None, None)[0]
    returns = []
    for start in range(0, seeds.size, batch):
        chunk = seeds[start:start + batch]
        worlds = BatchedWorlds(robot, task, len(chunk))
        obs = worlds.reset(chunk)
        policy.reset(obs, rng)
        total = np.zeros(len(chunk))
        for _ in range(worlds.episode_steps):
            obs, reward, _, _ = worlds.step(np.clip(policy.act(obs), -1.0, 1.0))
            total += reward
        returns.append(total)
    return np.concatenate(returns)
