"""Writes ``sac_reference.safetensors``: a small SAC's state after a few updates, recorded with
the single-seed learner of commit 40a42ac (before the seed axis), so tests can check that the
stacked learner at K = 1 reproduces it.

    .venv/bin/python tests/data/make_sac_reference.py   # only meaningful on 40a42ac
"""

from pathlib import Path

import torch
from safetensors.torch import save_file

from rc_offline.agents.sac import SAC, Batch, SACConfig


def reference_batch(gen: torch.Generator, n: int = 64) -> Batch:
    return Batch(obs=torch.randn(n, 10, generator=gen), action=torch.rand(n, 2, generator=gen) * 2 - 1,
                 reward=torch.randn(n, generator=gen), next_obs=torch.randn(n, 10, generator=gen),
                 done=(torch.rand(n, generator=gen) < 0.1).float(),
                 bc_mask=(torch.rand(n, generator=gen) < 0.7).float(),
                 alpha_scale=1.0 + torch.rand(n, generator=gen),
                 awbc_mask=(torch.rand(n, generator=gen) < 0.2).float())


def main() -> None:
    out = {}
    for name, cfg in {"plain": SACConfig(hidden_sizes=(32, 32)),
                      "bc": SACConfig(hidden_sizes=(32, 32), bc_weight=2.5, awbc_beta=1.0)}.items():
        torch.manual_seed(7)
        agent = SAC(10, 2, cfg)
        gen = torch.Generator().manual_seed(1)
        losses = []
        for _ in range(5):
            m = agent.update(reference_batch(gen))
            losses.append(torch.stack([m["critic_loss"], m["actor_loss"], m["alpha_loss"]]))
        out |= {f"{name}.{k}": v for k, v in agent.state_dict().items()}
        out[f"{name}.losses"] = torch.stack(losses)
        out[f"{name}.rng_after"] = torch.randn(4)  # the global stream after the updates
    save_file(out, str(Path(__file__).with_name("sac_reference.safetensors")))


if __name__ == "__main__":
    main()
