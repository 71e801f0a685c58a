"""Wall time of the model mode of dynamics compensation against the classifier mode.

HalfCheetah (``--episodes`` random episodes of halfcheetah-v5/forward as the source ->
halfcheetah-gravity-0.5/forward, 1000 target steps), Algorithm 1 with ``--compensation``
classifier, model and both, one torch thread, run one after the other in this process and
interleaved over ``--rounds``. The ratios against the classifier mode carry over between
machines; the absolute times depend on the machine and its load.

    .venv/bin/python benchmarks/bench_model_mode.py [--updates 3000] [--rounds 2]
    .venv/bin/python benchmarks/bench_model_mode.py --model-step   # one model step, by shape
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

from bench_locomotion_transfer import timed_transfer  # noqa: E402

from rc_offline.compensation.model import DynamicsModel, DynamicsModelConfig  # noqa: E402
from rc_offline.data.lerobot_io import write_dataset  # noqa: E402
from rc_offline.envs.rollout import rollout_transitions  # noqa: E402
from rc_offline.transfer.config import TransferConfig  # noqa: E402

MODES = ("classifier", "model", "both")
SHAPES = (((200, 200, 200), 256), ((200, 200), 256), ((200, 200), 128))  # hidden, rows


def model_step_ms(hidden: tuple[int, ...], rows: int, steps: int = 200) -> float:
    """Milliseconds of one update of a 5-member HalfCheetah-sized model (17 observations,
    6 actions), after 20 steps of warm-up."""
    model = DynamicsModel(17, 6, DynamicsModelConfig(hidden_sizes=hidden))
    g = torch.Generator().manual_seed(0)
    batch = (torch.randn(5, rows, 17, generator=g), torch.randn(5, rows, 6, generator=g),
             torch.randn(5, rows, 17, generator=g), torch.randn(5, rows, generator=g),
             torch.ones(5, rows))
    for _ in range(20):
        model.update(*batch)
    start = time.perf_counter()
    for _ in range(steps):
        model.update(*batch)
    return (time.perf_counter() - start) / steps * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=100, help="HalfCheetah source episodes")
    parser.add_argument("--model-step", action="store_true",
                        help="only time one dynamics-model update per network shape")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.model_step:
        for hidden, rows in SHAPES:
            print(f"hidden {hidden}, {rows} rows per member: "
                  f"{model_step_ms(hidden, rows):.1f} ms per update")
        return
    work = Path(tempfile.mkdtemp(prefix="bench-model-"))
    cheetah = rollout_transitions("halfcheetah-v5", "halfcheetah-forward", "random",
                                  episodes=args.episodes, seed=0)
    source = write_dataset(cheetah, work / "halfcheetah-random")
    common = dict(source=[str(source)], robot="halfcheetah-gravity-0.5",
                  task="halfcheetah-forward", updates=args.updates, budget=1000,
                  start_updates=args.updates // 10, eval_every=args.updates, eval_episodes=2,
                  checkpoint_every=args.updates, threads=1)
    walls: dict[str, list[float]] = {mode: [] for mode in MODES}
    for r in range(args.rounds):
        for mode in MODES:
            wall, _ = timed_transfer(TransferConfig(compensation=mode, **common),
                                     work / f"{mode}-{r}")
            walls[mode].append(wall)
            print(f"round {r}: {mode}: {wall:.1f} s ({args.updates / wall:.1f} updates/s)",
                  flush=True)
    base = statistics.median(walls["classifier"])
    for mode in MODES:
        wall = statistics.median(walls[mode])
        print(f"median {mode}: {wall:.1f} s, {args.updates / wall:.1f} updates/s, "
              f"{wall / base:.2f}x the classifier mode")


if __name__ == "__main__":
    main()
