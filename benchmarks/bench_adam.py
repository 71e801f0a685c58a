"""One Adam step on SAC's parameters: rc-offline's FusedAdam against torch.optim.Adam.

The parameter sets are the ones a 256x256 SAC update steps (twin critics stacked, actor,
temperature) and a DARC classifier pair (64x64); gradients are fixed random tensors. Peers,
side by side in one process, interleaved rounds, one thread: ``torch.optim.Adam(fused=True)``
(what SAC used before), ``torch.optim.Adam()`` (torch's CPU default, what the classifiers
used) and :class:`rc_offline.optim.FusedAdam` (same kernel, explicit gradients).

    .venv/bin/python benchmarks/bench_adam.py [--rounds 7] [--steps 500] [--sac-rounds 8]

A second table times whole SAC updates (256x256, batch 256, random replay data): the
learner as it is, against the same learner with its optimisers swapped back to
``torch.optim.Adam(fused=True)`` with ``backward``/``zero_grad`` (what it had before
``FusedAdam``), interleaved rounds of 100 updates.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.agents.sac import SAC, Batch, SACConfig  # noqa: E402
from rc_offline.optim import FusedAdam  # noqa: E402

SHAPES = {  # what one SAC update (and one classifier update) steps
    "critics": [(2, 12, 256), (2, 256, 256), (2, 256, 1), (2, 1, 256), (2, 1, 256), (2, 1, 1)],
    "actor": [(256, 10), (256,), (256, 256), (256,), (4, 256), (4,)],
    "temperature": [()],
    "classifiers": [(64, 8), (64,), (64, 64), (64,), (2, 64), (2,),  # q_sa: 6 state + 2 act
                    (64, 14), (64,), (64, 64), (64,), (2, 64), (2,)],  # q_sas
}


def parameter_sets(seed: int) -> dict[str, tuple[list[torch.Tensor], list[torch.Tensor]]]:
    g = torch.Generator().manual_seed(seed)
    out = {}
    for name, shapes in SHAPES.items():
        params = [torch.randn(s, generator=g).requires_grad_() for s in shapes]
        grads = [torch.randn(s, generator=g) * 1e-2 for s in shapes]
        out[name] = (params, grads)
    return out


def torch_stepper(fused: bool):
    sets = parameter_sets(0)
    opts = []
    for params, grads in sets.values():
        for p, g in zip(params, grads, strict=True):
            p.grad = g
        opts.append(torch.optim.Adam(params, lr=3e-4, fused=fused))

    def step() -> None:
        for opt in opts:
            opt.step()  # grads stay set: .grad is what torch's Adam reads
    return step


def ours_stepper():
    sets = parameter_sets(0)
    opts = [(FusedAdam(params, lr=3e-4), grads) for params, grads in sets.values()]

    def step() -> None:
        for opt, grads in opts:
            opt.step(grads)
    return step


class TorchAdam:
    """``FusedAdam.minimize`` done the ``torch.optim`` way: backward, step, zero_grad."""

    def __init__(self, params: list[torch.Tensor], lr: float):
        self.params = params
        self.optim = torch.optim.Adam(params, lr=lr, fused=True)

    def minimize(self, loss: torch.Tensor, max_norm: float | None = None) -> None:
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        if max_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.params, max_norm)
        self.optim.step()


def sac_stepper(torch_adam: bool):
    torch.manual_seed(0)
    agent = SAC(10, 2, SACConfig())
    if torch_adam:
        cfg = agent.config
        agent.actor_optim = TorchAdam(agent.actor_optim.params, cfg.actor_lr)
        agent.critic_optim = TorchAdam(agent.critic_optim.params, cfg.critic_lr)
        agent.alpha_optim = TorchAdam(agent.alpha_optim.params, cfg.alpha_lr)
    g = torch.Generator().manual_seed(0)
    n = 50_000
    buf = Batch(torch.randn(n, 10, generator=g), torch.rand(n, 2, generator=g) * 2 - 1,
                torch.randn(n, generator=g), torch.randn(n, 10, generator=g), torch.zeros(n))

    def step() -> None:
        i = torch.randint(n, (256,))
        agent.update(Batch(*(x[i] for x in buf[:5])))
    return step


def interleaved(steppers: dict, rounds: int, steps: int) -> dict[str, list[float]]:
    """Seconds per step of each stepper, one list per stepper, rounds alternating."""
    for step in steppers.values():
        for _ in range(20):
            step()
    times: dict[str, list[float]] = {k: [] for k in steppers}
    for _ in range(rounds):
        for name, step in steppers.items():
            start = time.perf_counter()
            for _ in range(steps):
                step()
            times[name].append((time.perf_counter() - start) / steps)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=500, help="steps (all four sets) per round")
    parser.add_argument("--sac-rounds", type=int, default=8, help="rounds of whole SAC updates")
    args = parser.parse_args()
    torch.set_num_threads(1)
    steppers = {"torch.optim.Adam(fused=True)": torch_stepper(True),
                "torch.optim.Adam() (CPU default)": torch_stepper(False),
                "rc-offline FusedAdam": ours_stepper()}
    times = interleaved(steppers, args.rounds, args.steps)
    ours = times["rc-offline FusedAdam"]
    print(f"\nAdam steps on one SAC update's and one classifier update's parameters "
          f"(4 optimisers, 1 thread; {args.rounds} interleaved rounds of {args.steps})\n")
    print("| optimiser | median ms per update | vs FusedAdam |")
    print("|---|---:|---:|")
    for name, t in times.items():
        ratio = statistics.median(a / b for a, b in zip(t, ours, strict=True))
        print(f"| {name} | {1e3 * statistics.median(t):.3f} | {ratio:.2f}x |")

    sac = interleaved({"torch.optim.Adam(fused=True)": sac_stepper(True),
                       "FusedAdam": sac_stepper(False)}, args.sac_rounds, 100)
    speedup = [a / b for a, b in zip(sac["torch.optim.Adam(fused=True)"], sac["FusedAdam"],
                                     strict=True)]
    print(f"\nWhole SAC updates ({args.sac_rounds} interleaved rounds of 100)\n")
    print("| SAC optimisers | median updates/s |")
    print("|---|---:|")
    for name, t in sac.items():
        print(f"| {name} | {1 / statistics.median(t):.1f} |")
    print(f"\nmedian per-round speed-up of FusedAdam: **{statistics.median(speedup):.2f}x** "
          f"({min(speedup):.2f}-{max(speedup):.2f})")
    print(f"\ncommand: `python benchmarks/bench_adam.py {' '.join(sys.argv[1:])}`".rstrip())


if __name__ == "__main__":
    main()
