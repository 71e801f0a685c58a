"""Compensation-driven exploration: theta = 0 is plain SAC exactly; theta's adaptation rule."""

from __future__ import annotations

import json
import math

import pytest
import torch

from rc_offline.agents.sac import SAC, Batch, SACConfig
from rc_offline.transfer.exploration import ThetaController, pad_alpha_scale

torch.set_num_threads(1)

SMALL = SACConfig(hidden_sizes=(32, 32))


def batches(n: int = 6, size: int = 32) -> list[tuple[Batch, torch.Tensor]]:
    g = torch.Generator().manual_seed(0)
    out = []
    for _ in range(n):
        b = Batch(obs=torch.randn(size, 10, generator=g),
                  action=torch.rand(size, 2, generator=g) * 2 - 1,
                  reward=torch.randn(size, generator=g), next_obs=torch.randn(size, 10, generator=g),
                  done=torch.zeros(size))
        out.append((b, torch.randn(size, generator=g)))  # a fixed Δr per batch
    return out


def train(controller: ThetaController | None, data, zero_delta: bool = False) -> dict:
    torch.manual_seed(0)
    agent = SAC(10, 2, SMALL)
    for batch, delta in data:
        scale = None
        if controller is not None:
            scale = controller.alpha_scale(torch.zeros_like(delta) if zero_delta else delta)
        agent.update(batch._replace(alpha_scale=scale))
    return agent.state_dict()


def test_theta_zero_is_plain_sac_bit_for_bit():
    data = batches()
    controller = ThetaController(0.0)
    assert controller.alpha_scale(data[0][1]) is None  # SAC's plain path, not a ones tensor
    for ret in (-10.0, -5.0, -1.0):  # improving returns must not wake theta up
        assert controller.observe(ret) == 0.0
    plain, explored = train(None, data), train(controller, data)
    assert plain.keys() == explored.keys()
    assert all(torch.equal(plain[k], explored[k]) for k in plain)
    # and theta > 0 really changes the update (the test above could not pass vacuously)
    active = train(ThetaController(2.0), data)
    assert not torch.equal(plain["actor.head.weight"], active["actor.head.weight"])


def test_unit_alpha_scale_matches_plain_sac():
    """A multiplier of exactly 1 (Δr = 0) gives the same parameters as the scalar path."""
    data = batches(3)
    plain, ones = train(None, data), train(ThetaController(1.0), data, zero_delta=True)
    assert all(torch.allclose(plain[k], ones[k], atol=0, rtol=0) for k in plain)


def test_alpha_scale_formula_and_running_scale():
    c = ThetaController(2.0, scale_momentum=0.5)
    delta = torch.tensor([1.0, -2.0, 3.0])
    out = c.alpha_scale(delta)
    scale = 0.5 * 1.0 + 0.5 * 2.0  # running mean of |Δr| after one batch of mean 2
    assert c.scale == pytest.approx(scale)
    torch.testing.assert_close(out, 1 + 2.0 * torch.tensor([1.0, 2.0, 3.0]) / scale)
    padded = pad_alpha_scale(out, 5)
    torch.testing.assert_close(padded[3:], torch.ones(2))
    torch.testing.assert_close(padded[:3], out)
    assert pad_alpha_scale(None, 5) is None


def test_theta_adaptation_rule():
    c = ThetaController(1.0, up=2.0, down=0.5, theta_max=3.0)
    assert c.observe(-10.0) == 1.0  # first observation: reference only
    assert c.observe(-8.0) == 2.0  # improved: x up
    assert c.observe(-9.0) == 1.0  # worse: x down
    assert c.observe(-9.0) == 0.5  # equal is not an improvement
    assert c.observe(math.nan) == 0.5 and c.last_return == -9.0  # ignored
    for r in (-5.0, -4.0, -3.0, -2.0):
        c.observe(r)
    assert c.theta == 3.0  # bounded by theta_max
    assert (c.increases, c.decreases) == (5, 2)
    assert ThetaController(5.0, theta_max=3.0).theta == 3.0
    frozen = ThetaController(1.0, adapt=False)
    frozen.observe(-10.0)
    assert frozen.observe(-1.0) == 1.0
    with pytest.raises(ValueError):
        ThetaController(-1.0)


def test_state_round_trips():
    c = ThetaController(1.5)
    c.alpha_scale(torch.tensor([0.3, -0.7]))
    c.observe(-4.0)
    c.observe(-3.0)
    d = ThetaController(0.0)
    d.load_state_dict(json.loads(json.dumps(c.state_dict())))
    assert d.state_dict() == c.state_dict()
    e = ThetaController(0.0)
    e.load_state_tensor(c.state_tensor())
    assert e.state_dict() == pytest.approx(c.state_dict())
    fresh = ThetaController(1.0)
    f = ThetaController(0.0)
    f.load_state_tensor(fresh.state_tensor())
    assert f.last_return is None and f.theta == 1.0
