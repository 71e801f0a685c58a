"""Writes ``classifier_reference.safetensors``: domain classifiers' state, losses and
delta_r_dynamics after a few updates, recorded with the single-seed classifiers of commit
40a42ac (before the seed axis), so tests can check the stacked classifiers at K = 1.

    .venv/bin/python tests/data/make_classifier_reference.py   # only meaningful on 40a42ac
"""

from pathlib import Path

import torch
from safetensors.torch import save_file

from rc_offline.compensation.classifiers import ClassifierConfig, DomainClassifiers


def domain_batch(gen: torch.Generator, n: int, shift: float) -> tuple[torch.Tensor, ...]:
    obs = torch.randn(n, 10, generator=gen) + shift
    return obs, torch.rand(n, 2, generator=gen) * 2 - 1, obs + 0.1 * torch.randn(
        n, 10, generator=gen) + shift


def main() -> None:
    torch.manual_seed(3)
    classifiers = DomainClassifiers(2, ClassifierConfig(noise_std=0.3, clip=5.0))
    gen = torch.Generator().manual_seed(4)
    classifiers.set_input_stats(*domain_batch(gen, 500, 0.0))
    losses = []
    for _ in range(5):
        out = classifiers.update(*domain_batch(gen, 96, 0.0), *domain_batch(gen, 64, 0.5))
        losses.append(torch.stack([out["loss"], out["acc_sa"], out["acc_sas"]]))
    probe = domain_batch(gen, 50, 0.25)
    out = {f"state.{k}": v for k, v in classifiers.state_dict().items()}
    out["losses"] = torch.stack(losses)
    out["delta"] = classifiers.delta_r_dynamics(*probe)
    out["rng_after"] = torch.randn(4)
    save_file(out, str(Path(__file__).with_name("classifier_reference.safetensors")))


if __name__ == "__main__":
    main()
