"""SAC: learning a bandit, exact plain-SAC recovery at theta = 0, checkpoints, BC term."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from rc_offline.agents.sac import SAC, Batch, SACConfig, TanhGaussianActor, metrics_to_floats
from rc_offline.compensation import alpha_scale

torch.set_num_threads(1)

SMALL = SACConfig(hidden_sizes=(64, 64))
KEYS = {"critic_loss", "actor_loss", "alpha", "alpha_loss", "q_mean", "entropy", "bc_loss"}


def random_batch(n: int = 64, obs_dim: int = 6, act_dim: int = 2, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(n, obs_dim, generator=g),
                 action=torch.rand(n, act_dim, generator=g) * 2 - 1,
                 reward=torch.randn(n, generator=g),
                 next_obs=torch.randn(n, obs_dim, generator=g),
                 done=(torch.rand(n, generator=g) < 0.1).float())


def params_of(agent: SAC) -> dict[str, torch.Tensor]:
    return agent.state_dict()


def test_bandit_deterministic_action_finds_optimum():
    """1-step bandit, reward -||a - a*||^2 from uniform random data: pi_mean -> a*."""
    torch.manual_seed(0)
    a_star = torch.tensor([0.5, -0.3])
    agent = SAC(3, 2, SACConfig(hidden_sizes=(64, 64), init_alpha=0.1, actor_lr=1e-3,
                                critic_lr=1e-3))
    g = torch.Generator().manual_seed(1)
    for _ in range(1500):
        obs = torch.randn(64, 3, generator=g)
        action = torch.rand(64, 2, generator=g) * 2 - 1
        reward = -(action - a_star).square().sum(-1)
        m = agent.update(Batch(obs, action, reward, obs, torch.ones(64)))  # done: no bootstrap
    act = agent.act(np.random.default_rng(0).normal(size=(32, 3)), deterministic=True)
    # tolerance: the entropy bonus of a tanh-Gaussian biases the mean slightly towards 0
    assert np.abs(act - a_star.numpy()).max() < 0.12, act.mean(0)
    floats = metrics_to_floats(m)
    assert set(floats) == KEYS and all(math.isfinite(v) for v in floats.values())
    assert floats["alpha"] < 0.1  # temperature was tuned (down) towards the target entropy


def test_alpha_scale_theta_zero_is_plain_sac_exactly():
    batches = [random_batch(seed=i) for i in range(5)]
    results = []
    for mode in ("none", "theta0", "theta1"):
        torch.manual_seed(0)
        agent = SAC(6, 2, SMALL)
        for b in batches * 4:  # 20 updates
            if mode != "none":
                delta_r = torch.randn(b.reward.shape, generator=torch.Generator().manual_seed(7))
                b = b._replace(alpha_scale=alpha_scale(delta_r, theta=0.0 if mode == "theta0"
                                                       else 1.0, scale=1.0))
            agent.update(b)
        results.append(params_of(agent))
    plain, theta0, theta1 = results
    assert plain.keys() == theta0.keys()
    for k in plain:
        assert torch.equal(plain[k], theta0[k]), k
    # and the scale is not silently ignored
    assert not torch.equal(plain["actor.head.weight"], theta1["actor.head.weight"])


def test_checkpoint_round_trip_reproduces_actions_and_training(tmp_path):
    torch.manual_seed(0)
    agent = SAC(6, 2, SMALL)
    for i in range(10):
        agent.update(random_batch(seed=i))
    save_file(agent.state_dict(), tmp_path / "sac.safetensors")
    hp = json.loads(json.dumps(agent.hparams()))  # JSON-able, as written next to a checkpoint
    clone = SAC.from_hparams(hp)
    clone.load_state_dict(load_file(tmp_path / "sac.safetensors"))
    obs = np.random.default_rng(0).normal(size=(16, 6)).astype(np.float32)
    assert np.array_equal(agent.act(obs, deterministic=True), clone.act(obs, deterministic=True))
    torch.manual_seed(3)
    a1 = agent.act(obs)
    torch.manual_seed(3)
    assert np.array_equal(a1, clone.act(obs))
    assert agent.act(obs[0], deterministic=True).shape == (2,)
    # optimiser moments and temperature came back too: one more identical update
    b = random_batch(seed=99)
    torch.manual_seed(5)
    agent.update(b)
    torch.manual_seed(5)
    clone.update(b)
    for k, v in agent.state_dict().items():
        assert torch.equal(v, clone.state_dict()[k]), k
    assert clone.num_updates == 11


def test_bc_term_pulls_policy_to_dataset_actions():
    def data_action(obs):
        return 0.7 * torch.tanh(obs[:, :2])

    g = torch.Generator().manual_seed(0)
    errors = {}
    for bc_weight in (0.0, 10.0):
        torch.manual_seed(0)
        agent = SAC(6, 2, SACConfig(hidden_sizes=(64, 64), bc_weight=bc_weight, actor_lr=1e-3))
        for _ in range(400):
            obs = torch.randn(128, 6, generator=g)
            b = Batch(obs, data_action(obs), torch.randn(128, generator=g),
                      torch.randn(128, 6, generator=g), torch.zeros(128))
            m = agent.update(b)
        test_obs = torch.randn(256, 6, generator=g)
        act = torch.as_tensor(agent.act(test_obs.numpy(), deterministic=True))
        errors[bc_weight] = (act - data_action(test_obs)).abs().mean().item()
        assert float(m["bc_loss"]) >= 0
    assert errors[10.0] < 0.08, errors
    assert errors[0.0] > 3 * errors[10.0], errors


def test_bc_mask_restricts_the_bc_loss_to_flagged_samples():
    torch.manual_seed(0)
    agent = SAC(6, 2, SACConfig(hidden_sizes=(64, 64), bc_weight=1.0))
    b = random_batch(n=32)
    mask = (torch.arange(32) < 8).float()
    with torch.no_grad():
        mean_action = agent.actor.mean_action(b.obs)
    expected = (mean_action - b.action).square().sum(-1)[:8].mean()
    m = agent.update(b._replace(bc_mask=mask))
    assert float(m["bc_loss"]) == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.parametrize("bc_weight", [0.0, 2.5])
def test_rows_outside_the_actor_mask_train_the_critics_only(bc_weight):
    """Changing the unmasked rows changes the critics' step, never the actor's or alpha's
    (the critic learns too slowly here to move, so the actor sees the same critic)."""
    config = SACConfig(hidden_sizes=(64, 64), bc_weight=bc_weight, critic_lr=1e-30)
    mask = (torch.arange(32) < 20).float()
    base = random_batch(n=32)._replace(actor_mask=mask, bc_mask=mask)
    other = random_batch(n=32, seed=1)
    changed = base._replace(obs=torch.where(mask[:, None] > 0, base.obs, other.obs),
                            action=torch.where(mask[:, None] > 0, base.action, other.action))
    after = []
    for batch in (base, changed):
        torch.manual_seed(0)
        agent = SAC(6, 2, config)
        agent.update(batch)
        after.append(params_of(agent))
    actor_keys = [k for k in after[0] if k.startswith(("actor.", "log_alpha"))]
    assert actor_keys and all(torch.equal(after[0][k], after[1][k]) for k in actor_keys)
    # without the mask, the same change does move the actor
    torch.manual_seed(0)
    free = SAC(6, 2, config)
    free.update(changed._replace(actor_mask=None))
    moved = params_of(free)
    assert not all(torch.equal(after[1][k], moved[k]) for k in actor_keys)


def test_tanh_gaussian_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    actor = TanhGaussianActor(6, 2, (32,))
    obs = torch.randn(64, 6)
    torch.manual_seed(1)
    action, log_prob, _ = actor(obs)
    mu, log_std = actor.net(obs)[0].chunk(2, -1)  # the only seed's raw heads
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mu, log_std.clamp(-5, 2).exp()),
        [torch.distributions.TanhTransform(cache_size=1)])
    torch.manual_seed(1)
    u = mu + log_std.clamp(-5, 2).exp() * torch.randn_like(mu)
    ref = dist.log_prob(torch.tanh(u)).sum(-1)
    keep = action.abs().max(-1).values < 0.999  # TanhTransform's inverse is lossy near +-1
    assert torch.allclose(log_prob[keep], ref[keep], atol=1e-3)


def test_truncation_bootstraps_termination_does_not():
    """Critic target: r + gamma (1 - done) (...): with done = 1, Q converges to r."""
    torch.manual_seed(0)
    agent = SAC(2, 1, SACConfig(hidden_sizes=(32, 32), learn_alpha=False, init_alpha=1e-4,
                                critic_lr=3e-3, gamma=0.5, tau=0.05))
    obs = torch.zeros(64, 2)
    for done, expected in ((1.0, 1.0), (0.0, 2.0)):  # r / (1 - gamma) when bootstrapping
        for _ in range(400):
            agent.update(Batch(obs, torch.zeros(64, 1), torch.ones(64), obs,
                               torch.full((64,), done)))
        q = agent.critic(obs[:1], torch.zeros(1, 1)).mean().item()
        assert q == pytest.approx(expected, abs=0.15), (done, q)


def test_observation_stats_standardise_inputs_and_survive_checkpoints(tmp_path):
    torch.manual_seed(0)
    scaled = SAC(6, 2, SMALL)
    plain = SAC.from_hparams(scaled.hparams())
    plain.load_state_dict(scaled.state_dict())  # same weights, identity scaling
    mean, std = torch.linspace(-1, 1, 6), torch.linspace(0.01, 5, 6)
    scaled.set_observation_stats(mean, std)
    obs = torch.randn(16, 6) * std + mean
    a_scaled = scaled.act(obs.numpy(), deterministic=True)
    assert np.allclose(a_scaled, plain.act(((obs - mean) / std).numpy(), deterministic=True),
                       atol=1e-6)
    assert not np.allclose(a_scaled, plain.act(obs.numpy(), deterministic=True), atol=1e-3)
    q_in = (obs - mean) / std
    act = torch.zeros(16, 2)
    assert torch.allclose(scaled.critic(obs, act), plain.critic(q_in, act), atol=1e-5)
    assert torch.allclose(scaled.critic_target(obs, act), plain.critic_target(q_in, act),
                          atol=1e-5)
    save_file(scaled.state_dict(), tmp_path / "sac.safetensors")
    clone = SAC.from_hparams(scaled.hparams())
    clone.load_state_dict(load_file(tmp_path / "sac.safetensors"))
    assert np.array_equal(clone.act(obs.numpy(), deterministic=True), a_scaled)
    # a checkpoint from before observation scaling loads as identity scaling
    old = {k: v for k, v in plain.state_dict().items() if ".scaler." not in k}
    clone.load_state_dict(old)
    assert np.array_equal(clone.act(obs.numpy(), deterministic=True),
                          plain.act(obs.numpy(), deterministic=True))


def test_advantage_weighted_bc_clones_the_actions_that_beat_the_policy():
    from rc_offline.agents.sac import advantage_weighted

    error = torch.tensor([1.0, 2.0, 3.0, 4.0])
    mask = torch.tensor([1.0, 1.0, 0.0, 1.0])
    # equal advantages: the plain mean over the masked samples
    assert advantage_weighted(error, torch.zeros(4), mask).item() == pytest.approx(7.0 / 3.0)
    # a sharp temperature picks the masked sample with the largest advantage
    logits = torch.tensor([0.0, 50.0, 100.0, -50.0])
    assert advantage_weighted(error, logits, mask).item() == pytest.approx(2.0)
    # nothing masked: no term (and no NaN)
    assert advantage_weighted(error, logits, torch.zeros(4)).item() == 0.0


FAULTS_PER_UPDATE = """
import ctypes, resource, sys, torch
from rc_offline.agents.allocator import keep_freed_memory
from rc_offline.agents.sac import SAC, Batch
torch.set_num_threads(1)
tuned = keep_freed_memory()
class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks",
                "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
mallinfo2 = ctypes.CDLL("libc.so.6").mallinfo2
mallinfo2.restype = MallInfo2
agent, g = SAC(10, 2, seeds=5), torch.Generator().manual_seed(0)
def batch():
    return Batch(torch.randn(5, 256, 10, generator=g), torch.rand(5, 256, 2, generator=g),
                 torch.randn(5, 256, generator=g), torch.randn(5, 256, 10, generator=g),
                 torch.zeros(5, 256))
for _ in range(20):  # the heap grows to its working size
    agent.update(batch())
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    agent.update(batch())
faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 20
mapped = mallinfo2().hblkhd
block = torch.empty(6 << 20)  # 24 MB: from mmap under glibc's defaults, else the heap
mapped = (mallinfo2().hblkhd - mapped) >> 20
del block
print(tuned, mapped, faults)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_learners_keep_freed_memory_instead_of_faulting_it_in():
    """Five stacked seeds free and reallocate 2.6 MB activations every update. With freed
    memory kept, blocks under 32 MB come from the heap and an update faults few fresh pages
    in (0-32 measured; 6100-7700 in this script under glibc's defaults);
    RC_OFFLINE_MALLOC=glibc leaves the defaults (a 24 MB block is mmapped). The defaults'
    count depends on the process's allocation history, so only the kept setting's is bound."""
    def measure(malloc: str) -> tuple[str, int, float]:
        env = {**os.environ, "RC_OFFLINE_MALLOC": malloc}
        out = subprocess.run([sys.executable, "-c", FAULTS_PER_UPDATE], check=True, env=env,
                             capture_output=True, text=True).stdout.split()
        return out[0], int(out[1]), float(out[2])

    tuned, mapped, faults = measure("")
    assert (tuned, mapped) == ("True", 0) and faults < 500, faults
    tuned, mapped, _ = measure("glibc")
    assert (tuned, mapped) == ("False", 24)
