"""Soft Actor-Critic (MaxEnt RL): the one learner behind every rc-offline algorithm.

Readable top to bottom, CleanRL style: :class:`SACConfig` (one docstring per field),
:class:`Batch` (what an update consumes) and :class:`SAC` (networks, ``update``, ``act`` and
checkpoint state). Tensor code only: no file I/O, no environment stepping.

Pieces beyond textbook SAC, each off by default so plain SAC is recovered exactly:

- ``Batch.alpha_scale``: per-sample multiplier of the entropy coefficient, for
  compensation-driven exploration (SPEC §3): alpha(s, a) = alpha * (1 + theta |dr| / scale).
- ``SACConfig.bc_weight`` with ``Batch.bc_mask``: a TD3+BC-style behaviour-cloning term for
  learning from a fixed dataset (SPEC §4).
- :meth:`SAC.set_observation_stats`: observations standardised inside actor and critics with
  fixed statistics (TD3+BC does the same). Reacher's joint velocities spread ~50x wider than
  the fingertip-goal offset the reward depends on; unscaled, the offset barely moves the
  first layer. Identity until set.

Speed: the twin critics are one module with stacked weights (one batched matmul per layer
for both heads), the actor's pass through the critic uses detached critic weights (no critic
weight gradients are computed there), Adam is the fused kernel stepped with explicit
gradients (:mod:`rc_offline.optim`), and ``update`` returns 0-dim
tensors so a training loop never has to wait on the device each step (see
:func:`metrics_to_floats`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import NamedTuple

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
    grad_clip_norm: float | None = spec("clip actor and critic gradient norms to this value; "
                                        "None disables clipping", None, min=0.0,
                                        strict_min=True)

    def resolved_target_entropy(self, act_dim: int) -> float:
        return float(-act_dim if self.target_entropy is None else self.target_entropy)


class Batch(NamedTuple):
    """B transitions as tensors on the learner's device (float32)."""

    obs: Tensor  # (B, obs_dim)
    action: Tensor  # (B, act_dim), in [-1, 1]
    reward: Tensor  # (B,) reward used for learning (compensated for source samples)
    next_obs: Tensor  # (B, obs_dim): the real next observation, also at a time-limit truncation
    done: Tensor  # (B,) 1.0 where the MDP terminated; truncation is NOT termination (bootstrap)
    bc_mask: Tensor | None = None  # (B,) 1.0 on fixed-dataset samples the BC term applies to
    alpha_scale: Tensor | None = None  # (B,) per-sample multiplier of alpha; None = plain SAC
    awbc_mask: Tensor | None = None  # (B,) 1.0 where advantage-weighted BC applies


class EnsembleMLP(nn.Module):
    """``members`` independent MLPs with stacked weights: x (B, in) -> (members, B, out).

    Each layer is one ``baddbmm`` for all members; initialisation matches ``nn.Linear``.
    """

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, members: int):
        super().__init__()
        self.members = members
        sizes = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init
            self.weights.append(nn.Parameter(torch.empty(members, fan_in, fan_out)
                                             .uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(members, 1, fan_out)
                                            .uniform_(-bound, bound)))

    def forward(self, x: Tensor, params: list[Tensor] | None = None) -> Tensor:
        """``params`` (weights then biases) overrides the module's own, e.g. detached copies."""
        n = len(self.weights)
        ws, bs = (params[:n], params[n:]) if params is not None else (self.weights, self.biases)
        h = x.expand(self.members, *x.shape)
        for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
            h = torch.baddbmm(b, h, w)
            if i < n - 1:
                h = h.relu_()  # in place: one activation buffer less
        return h


class ObservationScaler(nn.Module):
    """(obs - mean) / std with fixed buffers (saved in checkpoints, never trained)."""

    def __init__(self, obs_dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("inv_std", torch.ones(obs_dim))

    def set(self, mean: Tensor, std: Tensor) -> None:
        with torch.no_grad():
            self.mean.copy_(mean)
            self.inv_std.copy_(1.0 / std)

    def forward(self, obs: Tensor) -> Tensor:
        return (obs - self.mean) * self.inv_std


class TwinCritic(nn.Module):
    """Q1 and Q2 in one stacked network: (obs, action) -> (2, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.scaler = ObservationScaler(obs_dim)
        self.net = EnsembleMLP(obs_dim + act_dim, hidden, 1, members=2)

    def forward(self, obs: Tensor, action: Tensor, params: list[Tensor] | None = None) -> Tensor:
        return self.net(torch.cat([self.scaler(obs), action], -1), params).squeeze(-1).float()


class TanhGaussianActor(nn.Module):
    """pi(a|s) = tanh(N(mu(s), sigma(s))), log sigma clamped to [LOG_STD_MIN, LOG_STD_MAX]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.scaler = ObservationScaler(obs_dim)
        layers, width = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU(inplace=True)]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(width, 2 * act_dim)  # mean and log std in one matmul

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Reparameterised sample: (action, log pi(action|obs), deterministic action)."""
        mu, log_std = self.head(self.trunk(self.scaler(obs))).float().chunk(2, -1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        eps = torch.randn_like(mu)
        u = mu + log_std.exp() * eps
        # log N(u; mu, sigma) with (u - mu) / sigma = eps, then the tanh change of variables:
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|
        log_prob = (-0.5 * eps.square() - log_std - _HALF_LOG_2PI
                    - 2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
        return torch.tanh(u), log_prob, torch.tanh(mu)

    def mean_action(self, obs: Tensor) -> Tensor:
        mu, _ = self.head(self.trunk(self.scaler(obs))).float().chunk(2, -1)
        return torch.tanh(mu)


def advantage_weighted(error: Tensor, logits: Tensor, mask: Tensor) -> Tensor:
    """sum_i w_i e_i / sum_i w_i over masked samples, w = exp(logits) (AWR/AWAC-style): the
    dataset actions that beat the policy's own are the ones cloned."""
    logits = logits.masked_fill(mask <= 0, float("-inf"))
    weights = torch.softmax(logits, 0).nan_to_num(0.0)  # no masked sample: all-NaN -> 0
    return (weights * error).sum()


def metrics_to_floats(metrics: dict[str, Tensor]) -> dict[str, float]:
    """0-dim metric tensors -> floats with a single device sync."""
    if not metrics:
        return {}
    values = torch.stack([v.detach().float().reshape(()) for v in metrics.values()]).tolist()
    return dict(zip(metrics, values, strict=True))


class SAC:
    """Twin-critic SAC with a learned temperature; actions live in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, config: SACConfig | None = None,
                 device: str | torch.device = "cpu"):
        self.config = cfg = config or SACConfig()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.device = torch.device(device)
        hidden = tuple(cfg.hidden_sizes)
        self.actor = TanhGaussianActor(obs_dim, act_dim, hidden).to(self.device)
        self.critic = TwinCritic(obs_dim, act_dim, hidden).to(self.device)
        self.critic_target = TwinCritic(obs_dim, act_dim, hidden).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(cfg.init_alpha), device=self.device,
                                      requires_grad=cfg.learn_alpha)
        self.target_entropy = cfg.resolved_target_entropy(act_dim)
        self.num_updates = 0
        # weights then biases: the order EnsembleMLP.forward(params=...) expects
        self._critic_params = [*self.critic.net.weights, *self.critic.net.biases]
        self._target_params = [*self.critic_target.net.weights, *self.critic_target.net.biases]
        self._actor_params = list(self.actor.parameters())
        self.actor_optim = FusedAdam(self._actor_params, cfg.actor_lr)
        self.critic_optim = FusedAdam(self._critic_params, cfg.critic_lr)
        self.alpha_optim = FusedAdam([self.log_alpha], cfg.alpha_lr)

    # ------------------------------------------------------------------ learning
    def _autocast(self):
        if not self.config.bf16_matmul:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def set_observation_stats(self, mean: Tensor, std: Tensor, min_std: float = 1e-2) -> None:
        """Standardise observations seen by actor and critics; std is floored at ``min_std``
        (1 cm or 0.01 rad) so a feature constant in the data cannot blow up elsewhere."""
        mean = torch.as_tensor(mean, dtype=torch.float32, device=self.device)
        std = torch.as_tensor(std, dtype=torch.float32, device=self.device).clamp_min(min_std)
        for module in (self.actor, self.critic, self.critic_target):
            module.scaler.set(mean, std)

    @property
    def alpha(self) -> Tensor:
        return self.log_alpha.detach().exp()

    def update(self, batch: Batch) -> dict[str, Tensor]:
        """One gradient step on critics, actor and temperature; returns 0-dim detached tensors.

        Keys: critic_loss, actor_loss, alpha, alpha_loss, q_mean, entropy, bc_loss.
        """
        cfg = self.config
        obs, action, reward, next_obs, done = (batch.obs, batch.action, batch.reward,
                                               batch.next_obs, batch.done)
        alpha = self.alpha  # value at the start of the step, used by every loss below
        # per-sample temperature (compensation-driven exploration); None keeps scalar alpha
        alpha_s = alpha if batch.alpha_scale is None else alpha * batch.alpha_scale

        # --- critics: soft Bellman target from the target critics
        with torch.no_grad(), self._autocast():
            next_action, next_log_prob, _ = self.actor(next_obs)
            next_q = self.critic_target(next_obs, next_action).min(0).values
            # done is termination only: time-limit truncations still bootstrap
            target_q = reward + cfg.gamma * (1.0 - done) * (next_q - alpha_s * next_log_prob)
        with self._autocast():
            q = self.critic(obs, action)  # (2, B)
        critic_loss = (q - target_q).square().mean(1).sum()
        self.critic_optim.minimize(critic_loss, cfg.grad_clip_norm)

        # --- actor: maximise min Q - alpha log pi through detached critic weights, so only
        # the action path is differentiated (no critic weight gradients are computed)
        with self._autocast():
            new_action, log_prob, mean_action = self.actor(obs)
            q_pi = self.critic(obs, new_action, [p.detach() for p in self._critic_params])
        q_pi = q_pi.min(0).values
        bc_err = (mean_action - action).square().sum(-1)
        if batch.bc_mask is None:
            bc_loss = bc_err.mean()
        else:
            bc_loss = (bc_err * batch.bc_mask).sum() / batch.bc_mask.sum().clamp_min(1.0)
        if cfg.bc_weight > 0.0:
            # TD3+BC: Q is scaled to O(1) so bc_weight means the same whatever the reward scale
            q_scale = q_pi.abs().mean().detach().clamp_min(1e-6)
            q_term = q_pi / q_scale
            actor_loss = (alpha_s * log_prob - q_term).mean() + cfg.bc_weight * bc_loss
            if cfg.awbc_beta > 0.0 and batch.awbc_mask is not None:
                advantage = (q.detach().min(0).values - q_pi.detach()) / q_scale
                actor_loss = actor_loss + cfg.bc_weight * advantage_weighted(
                    bc_err, advantage / cfg.awbc_beta, batch.awbc_mask)
        else:
            actor_loss = (alpha_s * log_prob - q_pi).mean()
        self.actor_optim.minimize(actor_loss, cfg.grad_clip_norm)

        # --- temperature: drive the policy entropy towards target_entropy
        log_prob = log_prob.detach()
        alpha_loss = -(self.log_alpha * (log_prob + self.target_entropy)).mean()
        if cfg.learn_alpha:
            self.alpha_optim.minimize(alpha_loss)

        # --- target critics: Polyak averaging (stacked weights: a handful of tensors)
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)
        self.num_updates += 1
        return {"critic_loss": critic_loss.detach(), "actor_loss": actor_loss.detach(),
                "alpha": alpha, "alpha_loss": alpha_loss.detach(), "q_mean": q.detach().mean(),
                "entropy": -log_prob.mean(), "bc_loss": bc_loss.detach()}

    # ------------------------------------------------------------------ acting
    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions for a batch of observations (or one observation), as float32 numpy."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        single = x.ndim == 1
        x = x.unsqueeze(0) if single else x
        a = self.actor.mean_action(x) if deterministic else self.actor(x)[0]
        a = a.cpu().numpy()
        return a[0] if single else a

    # ------------------------------------------------------------------ checkpoints
    def hparams(self) -> dict:
        """JSON-able description needed to rebuild this learner before ``load_state_dict``."""
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim,
                "config": to_mapping(self.config), "num_updates": self.num_updates}

    @classmethod
    def from_hparams(cls, hparams: dict, device: str | torch.device = "cpu") -> SAC:
        """A fresh learner shaped like the one that wrote ``hparams`` (then load its state)."""
        config = from_mapping(SACConfig, hparams["config"], "<checkpoint hparams>")
        return cls(hparams["obs_dim"], hparams["act_dim"], config, device=device)

    def state_dict(self) -> dict[str, Tensor]:
        """Flat name -> tensor map (networks, temperature, optimiser moments) for safetensors."""
        out: dict[str, Tensor] = {}
        for prefix, module in (("actor", self.actor), ("critic", self.critic),
                               ("critic_target", self.critic_target)):
            for k, v in module.state_dict().items():
                out[f"{prefix}.{k}"] = v
        out["log_alpha"] = self.log_alpha
        out["num_updates"] = torch.tensor(self.num_updates, dtype=torch.int64)
        for name, opt in self._optimizers().items():
            out |= opt.flat_state(f"optim.{name}.")
        # safetensors wants contiguous tensors that share no memory
        return {k: v.detach().cpu().contiguous().clone() for k, v in out.items()}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        for prefix, module in (("actor", self.actor), ("critic", self.critic),
                               ("critic_target", self.critic_target)):
            sub = {k[len(prefix) + 1:]: v for k, v in state.items() if k.startswith(prefix + ".")}
            # checkpoints written before observation scaling have none: identity
            sub.setdefault("scaler.mean", torch.zeros(self.obs_dim))
            sub.setdefault("scaler.inv_std", torch.ones(self.obs_dim))
            module.load_state_dict(sub)
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.num_updates = int(state["num_updates"])
        for name, opt in self._optimizers().items():
            opt.load_flat_state(state, f"optim.{name}.")

    def _optimizers(self) -> dict[str, FusedAdam]:
        return {"actor": self.actor_optim, "critic": self.critic_optim, "alpha": self.alpha_optim}
