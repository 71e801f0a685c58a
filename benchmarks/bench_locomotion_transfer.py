"""Wall time of a HalfCheetah transfer against a reacher transfer of as many updates.

Both are Algorithm 1 with both compensations on, 1000 target steps, one torch thread, run
one after the other in this process (interleaved when ``--rounds`` > 1): V5a (arm1/euclid
mixed -> arm2/manhattan) and HalfCheetah (halfcheetah-v5/forward random source ->
halfcheetah-gravity-0.5/backward). The HalfCheetah source is ``--episodes`` random episodes
(100 = 100k transitions), collected first and timed as ``collect``. The ratio is the figure
that carries over between machines; the target is <= 1.5x.

    .venv/bin/python benchmarks/bench_locomotion_transfer.py [--updates 10000] [--rounds 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.data.lerobot_io import write_dataset  # noqa: E402
from rc_offline.envs.rollout import rollout_transitions  # noqa: E402
from rc_offline.transfer.config import DEFAULT_SOURCE, TransferConfig  # noqa: E402
from rc_offline.transfer.loop import run_transfer  # noqa: E402
from rc_offline.transfer.sources import ensure_default_source  # noqa: E402


def timed_transfer(config: TransferConfig, out: Path) -> tuple[float, dict]:
    start = time.perf_counter()
    _, summary = run_transfer(config, 0, out, overwrite=True, progress=False, video=False)
    return time.perf_counter() - start, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=10_000)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--episodes", type=int, default=100, help="HalfCheetah source episodes")
    args = parser.parse_args()
    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="bench-loco-"))
    start = time.perf_counter()
    cheetah = rollout_transitions("halfcheetah-v5", "halfcheetah-forward", "random",
                                  episodes=args.episodes, seed=0)
    rolled = time.perf_counter() - start
    source = write_dataset(cheetah, work / "halfcheetah-random")
    print(f"collect {len(cheetah)} HalfCheetah transitions: rollout {rolled:.1f} s, "
          f"rollout + LeRobot write {time.perf_counter() - start:.1f} s", flush=True)
    ensure_default_source(Path(DEFAULT_SOURCE))
    common = dict(updates=args.updates, budget=1000, eval_every=args.updates // 2,
                  checkpoint_every=args.updates, eval_episodes=10, threads=1)
    configs = {
        "reacher V5a": TransferConfig(**common),
        "halfcheetah": TransferConfig(source=[str(source)], robot="halfcheetah-gravity-0.5",
                                      task="halfcheetah-backward", **common),
    }
    walls: dict[str, list[float]] = {name: [] for name in configs}
    for r in range(args.rounds):
        for name, config in configs.items():
            wall, summary = timed_transfer(config, work / f"{name.split()[0]}-{r}")
            walls[name].append(wall)
            print(f"round {r}: {name}: {wall:.1f} s ({args.updates / wall:.1f} updates/s incl. "
                  f"evaluations), final return {float(summary['final_return']):.1f}", flush=True)
    reacher, cheetah_s = (statistics.median(walls[n]) for n in configs)
    print(f"median: reacher {reacher:.1f} s, halfcheetah {cheetah_s:.1f} s, ratio "
          f"{cheetah_s / reacher:.2f}x (target <= 1.5x)")


if __name__ == "__main__":
    main()
