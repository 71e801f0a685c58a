"""Soft Actor-Critic (MaxEnt RL): the one learner behind every rc-offline algorithm.

Readable top to bottom, CleanRL style: :class:`SACConfig` (one docstring per field),
:class:`Batch` (what an update consumes) and :class:`SAC` (networks, ``update``, ``act`` and
checkpoint state). Tensor code only: no file I/O, no environment stepping.

Pieces beyond textbook SAC, each off by default so plain SAC is recovered exactly:

- ``Batch.alpha_scale``: per-sample multiplier of the entropy coefficient, for
  compensation-driven exploration (SPEC §3): alpha(s, a) = alpha * (1 + theta |dr| / scale).
- ``SACConfig.bc_weight`` with ``Batch.bc_mask``: a TD3+BC-style behaviour-cloning term for
  learning from a fixed dataset (SPEC §4).
- ``Batch.actor_mask``: rows that train the critics only (the actor's and temperature's
  losses average over the masked rows), so transitions with no behaviour anchor (target
  steps, model rollouts) can inform Q without the actor chasing Q's errors on them.
- :meth:`SAC.set_observation_stats`: observations standardised inside actor and critics with
  fixed statistics (TD3+BC does the same). Reacher's joint velocities spread ~50x wider than
  the fingertip-goal offset the reward depends on; unscaled, the offset barely moves the
  first layer. Identity until set.

The seed axis: one :class:`SAC` holds K independent seeds. Every network keeps
its K copies as stacked parameters — the actor as K members, the twin critics as 2K (seed k's
heads are members 2k and 2k + 1) — so each layer is one ``baddbmm`` for all seeds; a (K, B,
...) batch gives each seed its own samples, and each loss is the sum of the seeds' own
losses, so seed k's gradients are exactly its own. K = 1 computes the same bits as a plain
single-seed SAC run on the same machine (``tests/reference_sac.py``, ``tests/test_seed_axis.py``).

Speed: the actor's pass through the critic uses detached critic weights (no critic weight
gradients are computed there), Adam is the fused kernel stepped with explicit gradients
(:mod:`rc_offline.optim`), and ``update`` returns detached tensors so a training loop never
has to wait on the device each step (see :func:`metrics_to_floats`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rc_offline.config import from_mapping, spec, to_mapping
from rc_offline.optim import FusedAdam

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # clamp of the actor's log standard deviation
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)


@dataclasses.dataclass
class SACConfig:
    """Hyper-parameters of SAC; defaults are the usual ones (Haarnoja et al. 2018, CleanRL)."""

    hidden_sizes: tuple[int, ...] = spec("hidden layer widths of actor and each critic",
                                         (256, 256), min=1)
    actor_lr: float = spec("Adam learning rate of the actor", 3e-4, min=0.0, strict_min=True)
    critic_lr: float = spec("Adam learning rate of the twin critics", 3e-4, min=0.0,
                            strict_min=True)
    alpha_lr: float = spec("Adam learning rate of log(alpha), the temperature", 3e-4, min=0.0,
                           strict_min=True)
    gamma: float = spec("discount factor", 0.99, min=0.0, max=1.0)
    tau: float = spec("Polyak rate of the target critics: target <- (1-tau) target + tau critic",
                      0.005, min=0.0, max=1.0)
    batch_size: int = spec("transitions per gradient update (used by callers that sample)", 256,
                           min=1)
    init_alpha: float = spec("initial entropy coefficient alpha", 1.0, min=0.0, strict_min=True)
    target_entropy: float | None = spec("entropy the temperature is tuned towards; None means "
                                        "-act_dim", None)
    learn_alpha: bool = spec("tune alpha towards target_entropy (False keeps init_alpha)", True)
    bc_weight: float = spec("weight of the behaviour-cloning term ||pi_mean(s) - a||^2 on "
                            "fixed-dataset samples (TD3+BC style; Q is then normalised by "
                            "mean |Q|); 0 disables it", 0.0, min=0.0)
    awbc_beta: float = spec("temperature of the advantage-weighted BC term on Batch.awbc_mask "
                            "samples (fixed-dataset actions not taken for the goal the learner "
                            "sees): weights exp(A / (beta mean|Q|)), self-normalised over the "
                            "batch, A = min Q(s, a) - min Q(s, pi(s)); 0 disables it", 0.0,
                            min=0.0)
    bf16_matmul: bool = spec("run network matmuls in bfloat16 autocast (fp32 weights, losses "
                             "and optimiser); faster on CPUs with AMX/AVX512-BF16 and on GPUs, "
                             "not bit-identical to fp32", False)
    actor_average: float = spec("Polyak rate of an average of the actor's weights over its "
                                "updates (avg <- (1-rate) avg + rate actor; the average "
                                "starts at the loaded actor); 0 keeps no average",
                                0.0, min=0.0, max=1.0)
    critic_layer_norm: bool = spec("normalise each hidden layer of the critics (LayerNorm "
                                   "without learned scale, as in RLPD and ReBRAC), which "
                                   "keeps their features on one scale wherever the actions "
                                   "come from", False)
    grad_clip_norm: float | None = spec("clip actor and critic gradient norms to this value; "
                                        "None disables clipping", None, min=0.0,
                                        strict_min=True)

    def resolved_target_entropy(self, act_dim: int) -> float:
        return float(-act_dim if self.target_entropy is None else self.target_entropy)


class Batch(NamedTuple):
    """B transitions as tensors on the learner's device (float32), for one seed (B, ...) or
    for K stacked seeds (K, B, ...): see :meth:`SAC.update`."""

    obs: Tensor  # (B, obs_dim)
    action: Tensor  # (B, act_dim), in [-1, 1]
    reward: Tensor  # (B,) reward used for learning (compensated for source samples)
    next_obs: Tensor  # (B, obs_dim): the real next observation, also at a time-limit truncation
    done: Tensor  # (B,) 1.0 where the MDP terminated; truncation is NOT termination (bootstrap)
    bc_mask: Tensor | None = None  # (B,) 1.0 on fixed-dataset samples the BC term applies to
    alpha_scale: Tensor | None = None  # (B,) per-sample multiplier of alpha; None = plain SAC
    awbc_mask: Tensor | None = None  # (B,) 1.0 where advantage-weighted BC applies
    actor_mask: Tensor | None = None  # (B,) 1.0 on the rows the actor and alpha losses use;
    # None = every row (rows outside it train the critics only)


def stack_batches(batches: Sequence[Batch]) -> Batch:
    """K single-seed batches -> one (K, B, ...) batch (optional fields all set or all None)."""
    fields = {}
    for name in Batch._fields:
        values = [getattr(b, name) for b in batches]
        if any(v is None for v in values):
            if not all(v is None for v in values):
                raise ValueError(f"Batch.{name} is set for some seeds and not for others")
            fields[name] = None
        else:
            fields[name] = values[0].unsqueeze(0) if len(values) == 1 else torch.stack(values)
    return Batch(**fields)


class EnsembleMLP(nn.Module):
    """``members`` independent MLPs with stacked weights: x -> (members, B, out).

    Each layer is one ``baddbmm`` for all members. x is (B, in) (every member sees it) or
    (members, B, in). Weights are stored (members, in, out), so their gradients come out of
    ``baddbmm``'s backward contiguous (no copy before the fused optimiser step).
    ``layer_norm`` normalises each hidden layer before its ReLU (no learned scale or shift,
    so the parameters and checkpoints are those of the plain MLP).
    """

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, members: int,
                 layer_norm: bool = False):
        super().__init__()
        self.members = members
        self.layer_norm = layer_norm
        self.sizes = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in self.layer_shapes():
            self.weights.append(nn.Parameter(torch.zeros(members, fan_in, fan_out)))
            self.biases.append(nn.Parameter(torch.zeros(members, 1, fan_out)))

    def layer_shapes(self) -> list[tuple[int, int]]:
        return list(zip(self.sizes[:-1], self.sizes[1:], strict=True))

    def forward(self, x: Tensor, params: list[Tensor] | None = None) -> Tensor:
        """``params`` (weights then biases) overrides the module's own, e.g. detached copies
        or one member's slices."""
        n = len(self.weights)
        ws, bs = (params[:n], params[n:]) if params is not None else (self.weights, self.biases)
        h = x.expand(ws[0].shape[0], *x.shape) if x.dim() == 2 else x
        for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
            h = torch.baddbmm(b, h, w)
            if i < n - 1:
                if self.layer_norm:
                    h = F.layer_norm(h, h.shape[-1:])
                h = h.relu_()  # in place: one activation buffer less
        return h

    def sequential_params(self) -> list[Tensor]:
        """The parameters in ``nn.Sequential``'s order (weight, bias per layer): the order
        whose indices optimiser moments in checkpoints have always had."""
        return [p for pair in zip(self.weights, self.biases, strict=True) for p in pair]

    def member_params(self, k: int) -> list[Tensor]:
        """Member ``k``'s weights then biases as (1, ...) slices (views)."""
        return [p[k:k + 1] for p in (*self.weights, *self.biases)]

    def init_linear(self, k: int) -> None:
        """Draw member ``k`` from the global RNG as ``nn.Linear`` layers built one after the
        other would be (weight in (out, in), then bias), so a one-member stack starts where
        an ``nn.Sequential`` of ``nn.Linear`` started."""
        with torch.no_grad():
            for w, b, (fan_in, fan_out) in zip(self.weights, self.biases, self.layer_shapes(),
                                               strict=True):
                linear_weight = torch.empty(fan_out, fan_in)
                nn.init.kaiming_uniform_(linear_weight, a=math.sqrt(5))
                w[k] = linear_weight.T
                bound = 1.0 / math.sqrt(fan_in)
                b[k].uniform_(-bound, bound)


def linear_layout(tensor: Tensor, bias: bool) -> Tensor:
    """A stacked (K, in, out) weight or (K, 1, out) bias, or its Adam moment, viewed as K
    ``nn.Linear`` tensors: (K, out, in) or (K, out). Checkpoints keep that layout."""
    return tensor[:, 0] if bias else tensor.transpose(1, 2)


SeedSlices = dict[str, tuple[Tensor, "int | slice"]]  # checkpoint name -> (stacked, index)


def sequential_slices(net: EnsembleMLP, prefix: str, seed: int) -> SeedSlices:
    """Seed ``seed``'s layers of ``net`` under ``nn.Sequential``'s names (Linear, ReLU, ...:
    ``{prefix}0.weight``, ``{prefix}0.bias``, ``{prefix}2.weight``, ...), ``nn.Linear``'s
    layout."""
    out: SeedSlices = {}
    for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        out[f"{prefix}{2 * i}.weight"] = (linear_layout(w, bias=False), seed)
        out[f"{prefix}{2 * i}.bias"] = (linear_layout(b, bias=True), seed)
    return out


def moment_slices(optim, prefix: str, seed: int) -> SeedSlices:
    """Seed ``seed``'s Adam moments of weight-then-bias parameters in ``nn.Linear``'s
    layout: ``{prefix}{i}.exp_avg`` and ``.exp_avg_sq``."""
    out: SeedSlices = {}
    for i, (m, v) in enumerate(zip(optim.exp_avg, optim.exp_avg_sq, strict=True)):
        out[f"{prefix}{i}.exp_avg"] = (linear_layout(m, bias=i % 2 == 1), seed)
        out[f"{prefix}{i}.exp_avg_sq"] = (linear_layout(v, bias=i % 2 == 1), seed)
    return out


def float_tensor(x: Any, device: torch.device) -> Tensor:
    """Numpy or torch data as a float32 tensor on ``device``."""
    return torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x,
                           dtype=torch.float32, device=device)


def read_seed(slices: SeedSlices) -> dict[str, Tensor]:
    """One seed's checkpoint tensors from its slices of the stacked ones."""
    return {name: tensor[index] for name, (tensor, index) in slices.items()}


def write_seed(slices: SeedSlices, state: dict[str, Tensor], optional: tuple[str, ...],
               what: str) -> None:
    """Copy one seed's checkpoint tensors into its slices; names starting with ``optional``
    may be missing (older checkpoints, moments of a never-stepped optimiser)."""
    with torch.no_grad():
        for name, (tensor, index) in slices.items():
            if name in state:
                tensor[index] = state[name].to(tensor)
            elif not name.startswith(optional):
                raise KeyError(f"{what} checkpoint has no {name!r}")


class ObservationScaler(nn.Module):
    """(obs - mean) / std with fixed per-member buffers (saved in checkpoints, never trained)."""

    def __init__(self, obs_dim: int, members: int = 1):
        super().__init__()
        self.register_buffer("mean", torch.zeros(members, 1, obs_dim))
        self.register_buffer("inv_std", torch.ones(members, 1, obs_dim))

    def set(self, mean: Tensor, std: Tensor, members: slice = slice(None)) -> None:
        with torch.no_grad():
            self.mean[members] = mean
            self.inv_std[members] = 1.0 / std

    def forward(self, obs: Tensor, members: slice = slice(None)) -> Tensor:
        """obs (K, B, obs_dim) against the members' statistics."""
        return (obs - self.mean[members]) * self.inv_std[members]


class TwinCritic(nn.Module):
    """Q1 and Q2 of each of K seeds in one stacked network: (obs, action) (K, B, .) ->
    (K, 2, B). Member 2k + j is head j of seed k, so a seed's two heads are contiguous."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], seeds: int = 1,
                 layer_norm: bool = False):
        super().__init__()
        self.seeds = seeds
        self.scaler = ObservationScaler(obs_dim, seeds)
        self.net = EnsembleMLP(obs_dim + act_dim, hidden, 1, members=2 * seeds,
                               layer_norm=layer_norm)

    def forward(self, obs: Tensor, action: Tensor, params: list[Tensor] | None = None) -> Tensor:
        """(K, B, .) inputs -> (K, 2, B); a single seed's (B, .) inputs -> (2, B)."""
        if obs.dim() == 2:
            return self(obs.unsqueeze(0), action.unsqueeze(0), params)[0]
        x = torch.cat([self.scaler(obs), action], -1)  # (K, B, in)
        k, b, d = x.shape
        x = x[:, None].expand(k, 2, b, d).reshape(2 * k, b, d)  # a view when K = 1
        return self.net(x, params).view(k, 2, b).float()

    def init_seed(self, k: int) -> None:
        """Draw seed ``k``'s two heads from the global RNG, as ``nn.Linear`` would."""
        with torch.no_grad():
            for w, b, (fan_in, fan_out) in zip(self.net.weights, self.net.biases,
                                               self.net.layer_shapes(), strict=True):
                bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init
                w[2 * k:2 * k + 2] = torch.empty(2, fan_in, fan_out).uniform_(-bound, bound)
                b[2 * k:2 * k + 2] = torch.empty(2, 1, fan_out).uniform_(-bound, bound)


class TanhGaussianActor(nn.Module):
    """pi(a|s) = tanh(N(mu(s), sigma(s))) of each of K seeds, log sigma clamped to
    [LOG_STD_MIN, LOG_STD_MAX]; the last layer gives mean and log std in one matmul."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], seeds: int = 1):
        super().__init__()
        self.seeds = seeds
        self.scaler = ObservationScaler(obs_dim, seeds)
        self.net = EnsembleMLP(obs_dim, hidden, 2 * act_dim, members=seeds)
        self._linear_cache: dict[int, list[tuple[Tensor, Tensor]]] = {}

    def init_seed(self, k: int) -> None:
        """Draw seed ``k``'s layers from the global RNG in ``nn.Linear``'s order and law."""
        self.net.init_linear(k)
        self.weights_changed()

    def _heads(self, obs: Tensor, member: int | None) -> tuple[Tensor, Tensor]:
        """Mean and log std of every seed for obs (K, B, obs_dim), or of seed ``member``
        (or the only one) for obs (B, obs_dim)."""
        if member is None and obs.dim() == 2:
            member = 0 if self.seeds == 1 else None
        if member is None:  # every seed, obs (K, B, obs_dim)
            out = self.net(self.scaler(obs))
        elif torch.is_grad_enabled():  # one seed, differentiable: its stacked slices
            sl = slice(member, member + 1)
            out = self.net(self.scaler(obs.unsqueeze(0), sl), self.net.member_params(member))[0]
        else:  # one seed, obs (B, obs_dim): acting
            h = self.scaler(obs.unsqueeze(0), slice(member, member + 1))[0]
            layers = self._linear_layers(member)
            for i, (w, b) in enumerate(layers):
                h = F.linear(h, w, b)
                if i < len(layers) - 1:
                    h = h.relu_()
            out = h
        mu, log_std = out.float().chunk(2, -1)
        return mu, log_std

    def _linear_layers(self, member: int) -> list[tuple[Tensor, Tensor]]:
        """Seed ``member``'s layers as ``nn.Linear`` holds them ((out, in) contiguous), so
        acting runs ``F.linear``'s kernels, bit for bit those of the single-seed actor
        (a batch-1 ``baddbmm`` rounds a single observation's action differently). Cached
        until :meth:`weights_changed`: an evaluation acts thousands of times between
        updates (the fused optimiser's in-place steps do not bump version counters)."""
        if member not in self._linear_cache:
            with torch.no_grad():
                self._linear_cache[member] = [
                    (w[member].T.contiguous(), b[member, 0].clone())
                    for w, b in zip(self.net.weights, self.net.biases, strict=True)]
        return self._linear_cache[member]

    def weights_changed(self) -> None:
        """Forget the acting copies of the weights (after a step, a load, an init)."""
        self._linear_cache.clear()

    def forward(self, obs: Tensor, noise: Tensor | None = None,
                member: int | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Reparameterised sample: (action, log pi(action|obs), deterministic action).
        ``noise`` is the standard normal draw (drawn from the global RNG when None)."""
        mu, log_std = self._heads(obs, member)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        eps = torch.randn_like(mu) if noise is None else noise
        u = mu + log_std.exp() * eps
        # log N(u; mu, sigma) with (u - mu) / sigma = eps, then the tanh change of variables:
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|
        log_prob = (-0.5 * eps.square() - log_std - _HALF_LOG_2PI
                    - 2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
        return torch.tanh(u), log_prob, torch.tanh(mu)

    def mean_action(self, obs: Tensor, member: int | None = None) -> Tensor:
        return torch.tanh(self._heads(obs, member)[0])


def advantage_weighted(error: Tensor, logits: Tensor, mask: Tensor) -> Tensor:
    """sum_i w_i e_i / sum_i w_i over masked samples of each seed (last axis), w = exp(logits)
    (AWR/AWAC-style): the dataset actions that beat the policy's own are the ones cloned."""
    logits = logits.masked_fill(mask <= 0, float("-inf"))
    weights = torch.softmax(logits, -1).nan_to_num(0.0)  # no masked sample: all-NaN -> 0
    return (weights * error).sum(-1)


def metrics_to_floats(metrics: dict[str, Tensor]) -> dict[str, float]:
    """0-dim metric tensors -> floats with a single device sync."""
    if not metrics:
        return {}
    values = torch.stack([v.detach().float().reshape(()) for v in metrics.values()]).tolist()
    return dict(zip(metrics, values, strict=True))


def _masked_mean(values: Tensor, mask: Tensor | None) -> Tensor:
    """Per-seed mean over the batch axis, of the masked samples when ``mask`` is given."""
    if mask is None:
        return values.mean(-1)
    return (values * mask).sum(-1) / mask.sum(-1).clamp_min(1.0)


class SAC:
    """Twin-critic SAC with a learned temperature for K independent seeds at once; actions
    live in [-1, 1]^act_dim.

    Every network holds K copies as stacked parameters and every loss is a sum of K per-seed
    losses, so seed k's gradients are exactly its own. ``generators`` (one per seed) give
    the policy noise of :meth:`update`; None draws from the global RNG (K = 1). K = 1 is
    this same code, bit for bit a plain single-seed SAC on the same machine.
    """

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig | None = None,
                 device: str | torch.device = "cpu", seeds: int = 1,
                 generators: Sequence[torch.Generator] | None = None, init: bool = True):
        self.config = cfg = config or SACConfig()
        self.obs_dim, self.act_dim, self.seeds = obs_dim, act_dim, seeds
        if generators is not None and len(generators) != seeds:
            raise ValueError(f"SAC: {len(generators)} generators for {seeds} seeds")
        self.generators = list(generators) if generators is not None else None
        self.device = torch.device(device)
        hidden = tuple(cfg.hidden_sizes)
        self.actor = TanhGaussianActor(obs_dim, act_dim, hidden, seeds).to(self.device)
        norm = cfg.critic_layer_norm
        self.critic = TwinCritic(obs_dim, act_dim, hidden, seeds, norm).to(self.device)
        self.critic_target = TwinCritic(obs_dim, act_dim, hidden, seeds, norm).to(self.device)
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.full((seeds,), math.log(cfg.init_alpha), device=self.device,
                                    requires_grad=cfg.learn_alpha)
        self.target_entropy = cfg.resolved_target_entropy(act_dim)
        self.num_updates = 0
        # weights then biases: the order EnsembleMLP.forward(params=...) expects
        self._critic_params = [*self.critic.net.weights, *self.critic.net.biases]
        self._target_params = [*self.critic_target.net.weights, *self.critic_target.net.biases]
        # layer by layer, weight then bias: nn.Linear's parameter order (checkpoint indices)
        self._actor_params = [p for pair in zip(self.actor.net.weights, self.actor.net.biases,
                                                strict=True) for p in pair]
        self.actor_optim = FusedAdam(self._actor_params, cfg.actor_lr)
        self.critic_optim = FusedAdam(self._critic_params, cfg.critic_lr)
        self.alpha_optim = FusedAdam([self.log_alpha], cfg.alpha_lr)
        # the averaged actor: a copy of the actor's stacked weights, in _actor_params' order
        self._actor_average = ([p.detach().clone() for p in self._actor_params]
                               if cfg.actor_average > 0.0 else None)
        if init:
            for k in range(seeds):
                self.init_seed(k)

    def member(self, k: int) -> SeedMember:
        return SeedMember(self, k)

    def init_seed(self, k: int) -> None:
        """Draw seed ``k``'s networks from the global RNG, in the single-seed learner's order
        (actor, critics, then the target critics' own draw, which a copy replaces)."""
        self.actor.init_seed(k)
        self.critic.init_seed(k)
        self.critic_target.init_seed(k)
        with torch.no_grad():
            for target, online in zip(self._target_params, self._critic_params, strict=True):
                target[2 * k:2 * k + 2] = online[2 * k:2 * k + 2]
        self.reset_actor_average(k)

    def reset_actor_average(self, k: int) -> None:
        """Seed ``k``'s averaged actor restarts at its current actor."""
        if self._actor_average is not None:
            with torch.no_grad():
                for avg, p in zip(self._actor_average, self._actor_params, strict=True):
                    avg[k] = p[k]

    def use_actor_average(self, k: int) -> None:
        """Seed ``k``'s actor becomes its averaged actor (the end of a run that averages:
        the last actor alone swings with the critics' latest errors)."""
        if self._actor_average is None:
            raise RuntimeError("SAC.use_actor_average: actor_average is 0, no average kept")
        with torch.no_grad():
            for avg, p in zip(self._actor_average, self._actor_params, strict=True):
                p[k] = avg[k]
        self.actor.weights_changed()

    # ------------------------------------------------------------------ learning
    def _autocast(self):
        if not self.config.bf16_matmul:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def set_observation_stats(self, mean: Tensor, std: Tensor, min_std: float = 1e-2,
                              seed: int | None = None) -> None:
        """Standardise observations seen by actor and critics (of seed ``seed``, default
        all); std is floored at ``min_std`` (1 cm or 0.01 rad) so a feature constant in the
        data cannot blow up elsewhere."""
        mean = torch.as_tensor(mean, dtype=torch.float32, device=self.device)
        std = torch.as_tensor(std, dtype=torch.float32, device=self.device).clamp_min(min_std)
        members = slice(None) if seed is None else slice(seed, seed + 1)
        for module in (self.actor, self.critic, self.critic_target):
            module.scaler.set(mean, std, members)

    @property
    def alpha(self) -> Tensor:
        """The temperature: 0-dim for one seed, (K,) for K."""
        alpha = self.log_alpha.detach().exp()
        return alpha[0] if self.seeds == 1 else alpha

    def _noise(self, batch_size: int) -> Tensor | None:
        """(K, B, act_dim) standard normal draws, seed k's from its own generator."""
        if self.generators is None:
            return None
        shape = (batch_size, self.act_dim)
        draws = [torch.randn(shape, generator=g, device=self.device) for g in self.generators]
        return draws[0].unsqueeze(0) if len(draws) == 1 else torch.stack(draws)

    def update(self, batch: Batch) -> dict[str, Tensor]:
        """One gradient step on critics, actor and temperature of every seed.

        ``batch`` is (K, B, ...) for K seeds; a (B, ...) batch is one seed's (K must be 1).
        Returns detached tensors, (K,) per key, or 0-dim for a (B, ...) batch. Keys:
        critic_loss, actor_loss, alpha, alpha_loss, q_mean, entropy, bc_loss.
        """
        if batch.obs.dim() == 2:
            if self.seeds != 1:
                raise ValueError(f"SAC.update: a single-seed batch for {self.seeds} seeds")
            return self.update_seeds([batch])[0]
        return self._update(batch)

    def update_seeds(self, batches: Sequence[Batch]) -> list[dict[str, Tensor]]:
        """One update of every seed, ``batches[k]`` seed k's (B, ...) batch; each seed's
        metrics (0-dim tensors)."""
        if len(batches) != self.seeds:
            raise ValueError(f"SAC.update_seeds: {len(batches)} batches for {self.seeds} seeds")
        metrics = self._update(stack_batches(batches))
        return [{name: value[k] for name, value in metrics.items()} for k in range(len(batches))]

    def _update(self, batch: Batch) -> dict[str, Tensor]:
        cfg = self.config
        obs, action, reward, next_obs, done = (batch.obs, batch.action, batch.reward,
                                               batch.next_obs, batch.done)
        size = obs.shape[1]
        alpha = self.log_alpha.detach().exp()[:, None]  # (K, 1), used by every loss below
        # per-sample temperature (compensation-driven exploration); None keeps scalar alpha
        alpha_s = alpha if batch.alpha_scale is None else alpha * batch.alpha_scale

        # --- critics: soft Bellman target from the target critics
        with torch.no_grad(), self._autocast():
            next_action, next_log_prob, _ = self.actor(next_obs, self._noise(size))
            next_q = self.critic_target(next_obs, next_action).min(1).values
            # done is termination only: time-limit truncations still bootstrap
            target_q = reward + cfg.gamma * (1.0 - done) * (next_q - alpha_s * next_log_prob)
        with self._autocast():
            q = self.critic(obs, action)  # (K, 2, B)
        critic_loss = (q - target_q[:, None]).square().mean(-1).sum(-1)  # (K,)
        self.critic_optim.minimize(critic_loss.sum(), cfg.grad_clip_norm, self.seeds)

        # --- actor: maximise min Q - alpha log pi through detached critic weights, so only
        # the action path is differentiated (no critic weight gradients are computed)
        with self._autocast():
            new_action, log_prob, mean_action = self.actor(obs, self._noise(size))
            q_pi = self.critic(obs, new_action, [p.detach() for p in self._critic_params])
        q_pi = q_pi.min(1).values  # (K, B)
        bc_err = (mean_action - action).square().sum(-1)
        bc_loss = _masked_mean(bc_err, batch.bc_mask)
        rows = batch.actor_mask
        if cfg.bc_weight > 0.0:
            # TD3+BC: Q is scaled to O(1) so bc_weight means the same whatever the reward scale
            q_scale = _masked_mean(q_pi.abs(), rows)[:, None].detach().clamp_min(1e-6)
            q_term = q_pi / q_scale
            actor_loss = (_masked_mean(alpha_s * log_prob - q_term, rows)
                          + cfg.bc_weight * bc_loss)
            if cfg.awbc_beta > 0.0 and batch.awbc_mask is not None:
                advantage = (q.detach().min(1).values - q_pi.detach()) / q_scale
                actor_loss = actor_loss + cfg.bc_weight * advantage_weighted(
                    bc_err, advantage / cfg.awbc_beta, batch.awbc_mask)
        else:
            actor_loss = _masked_mean(alpha_s * log_prob - q_pi, rows)
        self.actor_optim.minimize(actor_loss.sum(), cfg.grad_clip_norm, self.seeds)
        self.actor.weights_changed()
        if self._actor_average is not None:
            with torch.no_grad():
                torch._foreach_lerp_(self._actor_average, self._actor_params, cfg.actor_average)

        # --- temperature: drive the policy entropy towards target_entropy
        log_prob = log_prob.detach()
        alpha_loss = -_masked_mean(self.log_alpha[:, None] * (log_prob + self.target_entropy),
                                   rows)
        if cfg.learn_alpha:
            self.alpha_optim.minimize(alpha_loss.sum())

        # --- target critics: Polyak averaging (stacked weights: a handful of tensors)
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)
        self.num_updates += 1
        return {"critic_loss": critic_loss.detach(), "actor_loss": actor_loss.detach(),
                "alpha": alpha[:, 0], "alpha_loss": alpha_loss.detach(),
                "q_mean": q.detach().mean((1, 2)), "entropy": -log_prob.mean(-1),
                "bc_loss": bc_loss.detach()}

    # ------------------------------------------------------------------ acting
    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = False, seed: int = 0) -> np.ndarray:
        """Seed ``seed``'s actions for a batch of observations (or one), as float32 numpy;
        a stochastic action's noise comes from the global RNG."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        single = x.ndim == 1
        x = x.unsqueeze(0) if single else x
        if deterministic:
            a = self.actor.mean_action(x, member=seed)
        else:
            a = self.actor(x, member=seed)[0]
        a = a.cpu().numpy()
        return a[0] if single else a

    # ------------------------------------------------------------------ checkpoints
    def hparams(self) -> dict:
        """JSON-able description needed to rebuild one seed's learner (``load_state_dict``)."""
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim,
                "config": to_mapping(self.config), "num_updates": self.num_updates}

    @classmethod
    def from_hparams(cls, hparams: dict, device: str | torch.device = "cpu") -> SAC:
        """A fresh learner shaped like the one that wrote ``hparams`` (then load its state)."""
        config = from_mapping(SACConfig, hparams["config"], "<checkpoint hparams>")
        return cls(hparams["obs_dim"], hparams["act_dim"], config, device=device)

    def _seed_slices(self, seed: int) -> SeedSlices:
        """Checkpoint name -> (stacked tensor, seed's index) in the single-seed layout that
        checkpoints have always had (``nn.Linear`` names and layout for the actor)."""
        one, two = seed, slice(2 * seed, 2 * seed + 2)
        out: SeedSlices = {}
        hidden = len(self.actor.net.weights) - 1
        for i, (w, b) in enumerate(zip(self.actor.net.weights, self.actor.net.biases,
                                       strict=True)):
            name = f"actor.trunk.{2 * i}" if i < hidden else "actor.head"
            out[f"{name}.weight"] = (linear_layout(w, bias=False), one)
            out[f"{name}.bias"] = (linear_layout(b, bias=True), one)
        for prefix, module in (("critic", self.critic), ("critic_target", self.critic_target)):
            for i, w in enumerate(module.net.weights):
                out[f"{prefix}.net.weights.{i}"] = (w, two)
            for i, b in enumerate(module.net.biases):
                out[f"{prefix}.net.biases.{i}"] = (b, two)
        for prefix, module in (("actor", self.actor), ("critic", self.critic),
                               ("critic_target", self.critic_target)):
            out[f"{prefix}.scaler.mean"] = (module.scaler.mean[:, 0], one)
            out[f"{prefix}.scaler.inv_std"] = (module.scaler.inv_std[:, 0], one)
        out["log_alpha"] = (self.log_alpha, one)
        if self._actor_average is not None:  # the actor's names and layout, W then b
            names = [n for n in out if n.startswith(("actor.trunk.", "actor.head."))]
            for i, (name, avg) in enumerate(zip(names, self._actor_average, strict=True)):
                out[f"actor_average.{name[6:]}"] = (linear_layout(avg, bias=i % 2 == 1), one)
        for name, opt in self._optimizers().items():
            index = two if name == "critic" else one
            for i, (m, v) in enumerate(zip(opt.exp_avg, opt.exp_avg_sq, strict=True)):
                if name == "actor":  # in nn.Linear's layout, as the actor's own (W, b, ...)
                    m, v = linear_layout(m, bias=i % 2 == 1), linear_layout(v, bias=i % 2 == 1)
                out[f"optim.{name}.{i}.exp_avg"] = (m, index)
                out[f"optim.{name}.{i}.exp_avg_sq"] = (v, index)
        return out

    def state_dict(self, seed: int = 0) -> dict[str, Tensor]:
        """Seed ``seed``'s flat name -> tensor map (networks, temperature, optimiser moments)
        for safetensors, in the single-seed layout."""
        out = read_seed(self._seed_slices(seed))
        out["num_updates"] = torch.tensor(self.num_updates, dtype=torch.int64)
        for name, opt in self._optimizers().items():
            out |= opt.step_state(f"optim.{name}.")
        # safetensors wants contiguous tensors that share no memory
        return {k: v.detach().cpu().contiguous().clone() for k, v in out.items()}

    def load_state_dict(self, state: dict[str, Tensor], seed: int = 0) -> None:
        """Load a single-seed state (``state_dict``'s layout) into seed ``seed``."""
        state = dict(state)
        # checkpoints written before observation scaling have none: identity
        for prefix in ("actor", "critic", "critic_target"):
            state.setdefault(f"{prefix}.scaler.mean", torch.zeros(self.obs_dim))
            state.setdefault(f"{prefix}.scaler.inv_std", torch.ones(self.obs_dim))
        write_seed(self._seed_slices(seed), state, ("optim.", "actor_average."), "SAC")
        for name, opt in self._optimizers().items():
            opt.load_step_state(state, f"optim.{name}.")
        self.num_updates = int(state["num_updates"])
        self.actor.weights_changed()
        if not any(k.startswith("actor_average.") for k in state):
            self.reset_actor_average(seed)  # a learner without one: average from its actor

    def _optimizers(self) -> dict[str, FusedAdam]:
        return {"actor": self.actor_optim, "critic": self.critic_optim, "alpha": self.alpha_optim}


class StackMember:
    """Seed ``k``'s view of a stack of K seeds' networks (SAC, the domain classifiers): the
    single-seed interface a run uses, its checkpoint in the single-seed layout."""

    def __init__(self, stack, k: int):
        self.stack, self.k = stack, k

    @property
    def config(self):
        return self.stack.config

    @property
    def device(self) -> torch.device:
        return self.stack.device

    @property
    def num_updates(self) -> int:
        return self.stack.num_updates

    def _alone(self) -> None:
        if self.stack.seeds != 1:
            raise RuntimeError("stacked seeds update together: drive the runs with "
                               "rc_offline.transfer.seeds.lockstep")

    def state_dict(self) -> dict[str, Tensor]:
        return self.stack.state_dict(self.k)

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        self.stack.load_state_dict(state, self.k)


class SeedMember(StackMember):
    """Seed ``k``'s view of a stacked :class:`SAC`: what a run uses of a single-seed SAC."""

    @property
    def alpha(self) -> Tensor:
        return self.stack.log_alpha.detach()[self.k].exp()

    # the stacked modules, for tests and tools that look inside (seed k is index k, or
    # 2k and 2k + 1 for the critics' heads)
    @property
    def actor(self) -> TanhGaussianActor:
        return self.stack.actor

    @property
    def critic(self) -> TwinCritic:
        return self.stack.critic

    @property
    def log_alpha(self) -> Tensor:
        return self.stack.log_alpha

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        return self.stack.act(obs, deterministic, seed=self.k)

    def use_actor_average(self) -> None:
        self.stack.use_actor_average(self.k)

    def update(self, batch: Batch) -> dict[str, Tensor]:
        """One update of a learner with this seed alone; stacked seeds update together."""
        self._alone()
        return self.stack.update(batch)

    def set_observation_stats(self, mean: Tensor, std: Tensor) -> None:
        self.stack.set_observation_stats(mean, std, seed=self.k)

    def hparams(self) -> dict:
        return self.stack.hparams()
