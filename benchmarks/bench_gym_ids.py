"""Env steps/s through the Gymnasium ids: rc-offline's world of a base against Gymnasium's own
env of that base, one env and a vector env of N, zero and random actions.

- one env: ``gymnasium.make(BASE)`` against ``gymnasium.make("rc_offline/<Base>-v5-v0")``
  (the same wrappers: TimeLimit, OrderEnforcing, PassiveEnvChecker) and the bare
  ``LocomotionWorld``; an episode that ends is reset, as a training loop does;
- N envs: ``gymnasium.make_vec(BASE, N, vectorization_mode="sync")`` (Gymnasium's
  ``SyncVectorEnv`` of N Gymnasium envs) against ``gymnasium.make_vec(rc-offline id, N,
  vectorization_mode="vector_entry_point")`` (the batched stepper), both autoresetting;
  and the floor under both: MuJoCo's ``mujoco.batch`` stepping N copies of the model with
  the same actions and no Python around the physics (no observation, reward or reset).

Side by side in one process on one thread, interleaved rounds (their order reversed every
other round): the median steps/s of each, and the median over rounds of each env's ratio to
its Gymnasium peer in the same round (which cancels the load drifting between rounds); the
ratios are the figures that carry over between machines, since the machine is shared. ``--threads T`` adds the vector env on T threads (MuJoCo's batch
pool, the same bits), which only a machine with T free cores speeds up. The load average
before and after is printed. Usage:
    .venv/bin/python benchmarks/bench_gym_ids.py [--base HalfCheetah-v5] [--n 8]
        [--steps 1000] [--rounds 21] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: numpy's BLAS stays single-threaded

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from bench_locomotion import rate_single  # noqa: E402  (one env, reset when an episode ends)

import rc_offline  # noqa: E402, F401  (registers the rc_offline/ ids)
from rc_offline.envs.ids import id_of  # noqa: E402
from rc_offline.envs.locomotion import LocomotionWorld  # noqa: E402


def rate_vector(env: gym.vector.VectorEnv, actions: np.ndarray) -> float:
    """Env steps/s of a vector env over ``actions`` (steps, n, nu); it autoresets."""
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return actions.shape[0] * actions.shape[1] / (time.perf_counter() - start)


class PhysicsOnly:
    """N copies of ``model`` in one ``mujoco.batch.Batch``, stepped ``frame_skip`` substeps a
    step with nothing else: the physics every stepper of this base pays."""

    def __init__(self, model, n: int, frame_skip: int):
        from mujoco.batch import Batch

        self.batch, self.frame_skip = Batch(model, n, nthread=1), frame_skip
        self.ctrl = self.batch.bind("ctrl")

    def reset(self, seed: int) -> None:
        self.batch.reset()

    def step(self, actions: np.ndarray) -> None:
        self.ctrl[:] = actions
        self.batch.step(nstep=self.frame_skip)


def make_envs(base: str, n: int, threads: int) -> dict[str, tuple[Callable, gym.Env | LocomotionWorld]]:
    """name -> (rate function, env); Gymnasium's are made in a temporary folder (compiling
    HalfCheetah's XML, MuJoCo logs the settotalmass deprecation to ./MUJOCO_LOG.TXT)."""
    card = f"{base.split('-v')[0].lower()}-v5"
    ours = id_of(card, base)
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        gym_single, gym_vector = gym.make(base), gym.make_vec(base, n, vectorization_mode="sync")
        os.chdir(here)
    envs = {
        "gymnasium": (rate_single, gym_single),
        "rc-offline id": (rate_single, gym.make(ours)),
        "LocomotionWorld": (rate_single, LocomotionWorld(card, gym.spec(ours).kwargs["task"])),
        f"gymnasium sync x{n}": (rate_vector, gym_vector),
    }
    for t in sorted({1, threads}):
        label = f"rc-offline vector x{n}" + ("" if t == 1 else f", {t} threads")
        envs[label] = (rate_vector, gym.make_vec(ours, n, num_threads=t,
                                                 vectorization_mode="vector_entry_point"))
    world = envs["LocomotionWorld"][1]
    envs[f"physics alone (mujoco.batch) x{n}"] = (
        rate_vector, PhysicsOnly(world.model, n, world.frame_skip))
    return envs


def measure(envs: dict, actions: dict[str, np.ndarray], rounds: int) -> dict[str, list[float]]:
    """Steps/s of each env in each of the interleaved rounds, order reversed every other."""
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for r in range(rounds):
        for name in (list(envs) if r % 2 == 0 else list(reversed(envs))):
            rate, env = envs[name]
            rates[name].append(rate(env, actions["vector" if rate is rate_vector else "one"]))
    return rates


def peer_of(name: str, n: int) -> str:
    return f"gymnasium sync x{n}" if name.endswith(f"x{n}") or "threads" in name else \
        "gymnasium"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default="HalfCheetah-v5", help="Gymnasium v5 base model")
    parser.add_argument("--n", type=int, default=8, help="envs in each vector env")
    parser.add_argument("--steps", type=int, default=1000, help="env steps per round and env")
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--threads", type=int, default=1, help="also the vector env on T threads")
    args = parser.parse_args()

    envs = make_envs(args.base, args.n, args.threads)
    space = envs["gymnasium"][1].action_space
    rng = np.random.default_rng(0)
    load_before = os.getloadavg()
    print(f"{args.base}, one thread, median of {args.rounds} interleaved rounds of "
          f"{args.steps} env steps (python {sys.version.split()[0]}, "
          f"gymnasium {gym.__version__}):")
    for kind in ("zero", "random"):
        draw = (np.zeros if kind == "zero" else
                lambda shape: rng.uniform(space.low, space.high, shape))
        actions = {"one": draw((args.steps, *space.shape)).astype(np.float32),
                   "vector": draw((args.steps // args.n, args.n, *space.shape)).astype(np.float32)}
        rates = measure(envs, actions, args.rounds)
        print(f"  {kind} actions (steps/s, then the median per-round ratio to Gymnasium's)")
        for name, values in rates.items():
            ratios = np.divide(values, rates[peer_of(name, args.n)])
            print(f"    {name:32s} {statistics.median(values):9.0f}  "
                  f"x{statistics.median(ratios):.2f}  (rounds: x{ratios.min():.2f} to "
                  f"x{ratios.max():.2f})")
    print(f"load average (1 min) {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after")


if __name__ == "__main__":
    main()
