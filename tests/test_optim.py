"""FusedAdam: the fused Adam kernel stepped with explicit gradients, as torch.optim.Adam."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from rc_offline.optim import FusedAdam, clip_grad_norm_


def _params(seed: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(5, 3, generator=g).requires_grad_(),
            torch.randn(3, generator=g).requires_grad_(),
            torch.randn((), generator=g).requires_grad_()]


def _grads(step: int, like: list[torch.Tensor]) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(100 + step)
    return [torch.randn(p.shape, generator=g) * 10 ** (step % 3 - 1) for p in like]


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_fused_adam_is_bit_identical_to_torch_adam(weight_decay):
    ours, theirs = _params(0), _params(0)
    opt = FusedAdam(ours, lr=3e-3, weight_decay=weight_decay)
    ref = torch.optim.Adam(theirs, lr=3e-3, weight_decay=weight_decay, fused=True)
    for step in range(6):
        grads = _grads(step, ours)
        opt.step(grads)
        for p, g in zip(theirs, grads, strict=True):
            p.grad = g.clone()
        ref.step()
        for a, b in zip(ours, theirs, strict=True):
            assert torch.equal(a, b), step
    assert not torch.equal(ours[0], _params(0)[0])  # it did move


def test_torch_adam_state_loads_and_steps_identically():
    ours, theirs = _params(1), _params(1)
    ref = torch.optim.Adam(theirs, lr=1e-3, fused=True)
    for step in range(3):
        for p, g in zip(theirs, _grads(step, theirs), strict=True):
            p.grad = g
        ref.step()
    with torch.no_grad():
        for a, b in zip(ours, theirs, strict=True):
            a.copy_(b)
    opt = FusedAdam(ours, lr=1e-3)
    opt.load_state_dict(ref.state_dict()["state"])  # the layout SAC checkpoints hold
    assert float(opt.state_dict()[0]["step"]) == 3.0
    grads = _grads(7, ours)
    opt.step(grads)
    for p, g in zip(theirs, grads, strict=True):
        p.grad = g.clone()
    ref.step()
    for a, b in zip(ours, theirs, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("max_norm", [0.5, 1e6])
def test_clip_grad_norm_matches_torch(max_norm):
    params = _params(2)
    grads = _grads(2, params)
    for p, g in zip(params, grads, strict=True):
        p.grad = g.clone()
    nn.utils.clip_grad_norm_(params, max_norm)
    clip_grad_norm_(grads, max_norm)
    for p, g in zip(params, grads, strict=True):
        torch.testing.assert_close(g, p.grad, rtol=1e-6, atol=0)
    if max_norm < 1:  # it clipped: the total norm is the limit
        total = torch.linalg.vector_norm(torch.stack([g.norm() for g in grads]))
        assert abs(float(total) - max_norm) < 1e-5
