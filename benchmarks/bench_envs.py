"""Env steps/s: Gymnasium's Reacher-v5 vs one rc-offline world vs the batched stepper.

Side by side in one process, interleaved rounds, median of each; the figure that matters is
the ratio to Gymnasium (this machine is noisy). Usage:
    .venv/bin/python benchmarks/bench_envs.py [--steps 5000] [--n 64] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

from rc_offline.envs.world import BatchedWorlds, ReacherWorld


def steps_per_s_single(env, actions: np.ndarray) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        *_, truncated, _ = env.step(a)
        if truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def steps_per_s_batched(worlds: BatchedWorlds, actions: np.ndarray) -> float:
    worlds.reset(np.arange(worlds.n))
    start = time.perf_counter()
    for t, a in enumerate(actions):
        worlds.step(a)
        if (t + 1) % worlds.episode_steps == 0:
            worlds.reset(np.arange(worlds.n))
    return actions.size // 2 / (time.perf_counter() - start)


def physics_floor(worlds: BatchedWorlds, actions: np.ndarray, nthread: int) -> float:
    """Open-loop mujoco.rollout over the same worlds: the C physics alone, no policy loop."""
    model, spec = worlds.model, mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros((worlds.n, mujoco.mj_stateSize(model, spec)))
    for i, d in enumerate(worlds.datas):
        mujoco.mj_getState(model, d, state[i], spec)
    control = np.repeat(np.swapaxes(actions, 0, 1), worlds.robot.frame_skip, axis=1)
    with rollout.Rollout(nthread=nthread) as r:
        datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
        start = time.perf_counter()
        r.rollout(model, datas, state, control)
    return actions.size // 2 / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="single-env steps per round")
    parser.add_argument("--n", type=int, default=64, help="worlds in the batched stepper")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    single_actions = rng.uniform(-1, 1, (args.steps, 2))
    batched_actions = rng.uniform(-1, 1, (max(args.steps // args.n, 50), args.n, 2))
    gym_env = gym.make("Reacher-v5")
    ours = ReacherWorld("reacher-v5", "reacher-v5")
    batched = BatchedWorlds("reacher-v5", "reacher-v5", args.n)
    results: dict[str, list[float]] = {k: [] for k in (
        "gymnasium Reacher-v5 (gym.make)", "rc-offline ReacherWorld",
        f"rc-offline BatchedWorlds N={args.n}",
        f"physics floor: mujoco.rollout N={args.n}, 1 thread",
        f"physics floor: mujoco.rollout N={args.n}, 2 threads")}
    names = list(results)
    for _ in range(args.rounds):
        results[names[0]].append(steps_per_s_single(gym_env, single_actions))
        results[names[1]].append(steps_per_s_single(ours, single_actions))
        results[names[2]].append(steps_per_s_batched(batched, batched_actions))
        results[names[3]].append(physics_floor(batched, batched_actions, 1))
        results[names[4]].append(physics_floor(batched, batched_actions, 2))
    base = statistics.median(results[names[0]])
    print(f"| stepper | steps/s (median of {args.rounds}) | ratio to Gymnasium |")
    print("|---|---:|---:|")
    for name, values in results.items():
        med = statistics.median(values)
        print(f"| {name} | {med:,.0f} | {med / base:.2f}x |")
    print(f"\ncommand: `python benchmarks/bench_envs.py {' '.join(sys.argv[1:])}`".rstrip())


if __name__ == "__main__":
    main()
