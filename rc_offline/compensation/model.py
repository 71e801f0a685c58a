"""Model-based dynamics compensation: a target dynamics model learned from both domains.

The classifier penalty Δr_dyn can only re-weight what the source data already holds: where
the target's good behaviour lies outside the region the source visited with low gap (an
obstacle to go around, a worn gearbox that reproduces none of the source's motions), no
re-weighting of source transitions can show it. A model of the *target* dynamics can: its
short rollouts from source and target states, under the current policy, are target-like
transitions the data never held (MBPO, MOPO; MOBODY for the off-dynamics setting).

The model here is an ensemble of Gaussian MLPs predicting the standardised change of the
observation and the target task's reward. It trains on both domains at once: the state
enters one trunk shared by the domains, the action through a linear encoder of its own per
domain (the first layer's action weights differ by domain, plus a domain bias). The
plentiful source data teaches the trunk how states evolve, the few target steps the
target's response to actions, as MOBODY's per-domain action encoders over a shared state
representation do. ``data="target"`` trains on the target steps alone (the ablation).
A rollout's reward is penalised by the ensemble's disagreement (MOPO's uncertainty penalty).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from rc_offline.agents.sac import EnsembleMLP
from rc_offline.config import spec
from rc_offline.optim import FusedAdam

MIN_LOGVAR, MAX_LOGVAR = -10.0, 0.5  # soft bounds of the predicted log variance (MBPO's)


@dataclasses.dataclass
class DynamicsModelConfig:
    """The target dynamics model's shape and training."""

    members: int = spec("ensemble members", 5, min=2)
    hidden_sizes: tuple[int, ...] = spec("hidden layer widths (MBPO's four of 200 cost 15 ms "
                                         "a step on one core, two of 200 9 ms)", (200, 200),
                                         min=1)
    lr: float = spec("Adam learning rate", 1e-3, min=0.0, strict_min=True)
    batch_size: int = spec("transitions per member per gradient step", 256, min=2)
    weight_decay: float = spec("Adam weight decay (L2)", 1e-5, min=0.0)
    data: str = spec("both (source and target, per-domain action encoders) or target",
                     "both", choices=("both", "target"))


@dataclasses.dataclass
class ModelPrediction:
    """One model step for a batch: the sampled next observation, the predicted reward, and
    the ensemble's disagreement (std of the members' mean change, L2 over dimensions, in
    units of the data's per-dimension change)."""

    next_obs: Tensor
    reward: Tensor
    disagreement: Tensor


class DynamicsModel:
    """Ensemble p(s' - s, r | s, a, domain); domain 1 is the target, 0 the source."""

    def __init__(self, obs_dim: int, act_dim: int, config: DynamicsModelConfig,
                 device: torch.device | str = "cpu"):
        self.obs_dim, self.act_dim, self.config = obs_dim, act_dim, config
        self.device = torch.device(device)
        # input: standardised s, the action through the source's or the target's weights,
        # the domain flag; output: mean and log variance of (standardised ds, r)
        in_dim = obs_dim + 2 * act_dim + 1
        self.out_dim = obs_dim + 1
        self.net = EnsembleMLP(in_dim, tuple(config.hidden_sizes), 2 * self.out_dim,
                               config.members).to(self.device)
        for k in range(config.members):  # nn.Linear's initialisation, from the global RNG
            self.net.init_linear(k)
        self.optimizer = FusedAdam(self.net.sequential_params(), lr=config.lr,
                                   weight_decay=config.weight_decay)
        zeros = torch.zeros(self.out_dim, device=self.device)
        self.stats = {"obs_mean": torch.zeros(obs_dim, device=self.device),
                      "obs_std": torch.ones(obs_dim, device=self.device),
                      "out_mean": zeros.clone(), "out_std": torch.ones_like(zeros)}
        self.steps = 0

    def set_stats(self, obs: Tensor, delta: Tensor, reward: Tensor) -> None:
        """Standardise inputs and outputs with these transitions' statistics (floored, so a
        dimension constant in the data, e.g. the reacher's goal, cannot blow up)."""
        out = torch.cat([delta, reward[:, None]], 1)
        self.stats = {"obs_mean": obs.mean(0), "obs_std": obs.std(0).clamp_min(1e-3),
                      "out_mean": out.mean(0), "out_std": out.std(0).clamp_min(1e-3)}

    def _inputs(self, obs: Tensor, action: Tensor, domain: Tensor) -> Tensor:
        s = (obs - self.stats["obs_mean"]) / self.stats["obs_std"]
        d = domain[..., None]
        return torch.cat([s, action * (1 - d), action * d, d], -1)

    def _heads(self, x: Tensor) -> tuple[Tensor, Tensor]:
        out = self.net(x)
        mean, raw = out[..., : self.out_dim], out[..., self.out_dim:]
        # soft bounds: gradients never vanish at the limits, as a hard clamp's would
        logvar = MAX_LOGVAR - torch.nn.functional.softplus(MAX_LOGVAR - raw)
        logvar = MIN_LOGVAR + torch.nn.functional.softplus(logvar - MIN_LOGVAR)
        return mean, logvar

    def update(self, obs: Tensor, action: Tensor, next_obs: Tensor, reward: Tensor,
               domain: Tensor) -> Tensor:
        """One Gaussian-NLL step; the inputs are (members, B, ...): each member its own
        bootstrap sample. Returns the mean squared error of the means (standardised)."""
        x = self._inputs(obs, action, domain)
        target = torch.cat([next_obs - obs, reward[..., None]], -1)
        target = (target - self.stats["out_mean"]) / self.stats["out_std"]
        mean, logvar = self._heads(x)
        nll = ((mean - target).square() * torch.exp(-logvar) + logvar).mean()
        self.optimizer.minimize(nll)
        self.steps += 1
        return (mean.detach() - target).square().mean()

    @torch.no_grad()
    def predict(self, obs: Tensor, action: Tensor, generator: torch.Generator | None = None,
                domain: float = 1.0, sample: bool = True) -> ModelPrediction:
        """The next step of each row, from a random member each (``sample``: plus that
        member's Gaussian noise, as MBPO steps its model); ``sample=False`` gives the
        ensemble mean (for prediction errors)."""
        d = torch.full(obs.shape[:1], float(domain), device=obs.device)
        mean, logvar = self._heads(self._inputs(obs, action, d))  # (members, B, out)
        spread = mean[..., : self.obs_dim].std(0).norm(dim=-1)
        if sample:
            pick = torch.randint(0, mean.shape[0], (obs.shape[0],), generator=generator,
                                 device=obs.device)
            rows = torch.arange(obs.shape[0], device=obs.device)
            noise = torch.randn(mean.shape[1:], generator=generator, device=obs.device)
            out = mean[pick, rows] + noise * torch.exp(0.5 * logvar[pick, rows])
        else:
            out = mean.mean(0)
        out = out * self.stats["out_std"] + self.stats["out_mean"]
        return ModelPrediction(obs + out[:, : self.obs_dim], out[:, -1], spread)

    # -- checkpoints ------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Tensor]:
        out = {f"net.{k}": v for k, v in self.net.state_dict().items()}
        for i, entry in self.optimizer.state_dict().items():
            out.update({f"opt.{i}.{k}": v for k, v in entry.items()})
        out.update({f"stats.{k}": v for k, v in self.stats.items()})
        out["steps"] = torch.tensor(self.steps)
        return out

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        self.net.load_state_dict({k[4:]: v for k, v in state.items() if k.startswith("net.")})
        moments: dict[int, dict[str, Tensor]] = {}
        for key, value in state.items():
            if key.startswith("opt."):
                _, i, name = key.split(".")
                moments.setdefault(int(i), {})[name] = value
        self.optimizer.load_state_dict(moments)
        self.stats = {k[6:]: v.to(self.device) for k, v in state.items()
                      if k.startswith("stats.")}
        self.steps = int(state["steps"])


def prediction_errors(model: DynamicsModel, episodes: list[tuple[Tensor, Tensor, Tensor]],
                      horizon: int = 5, domain: float = 1.0) -> dict[str, float]:
    """Root mean squared error of the ensemble-mean prediction, one step and ``horizon``
    steps open loop (the model fed its own predictions and the recorded actions), in units
    of each observation dimension's spread, on held-out episodes (obs, action, next_obs)."""
    scale = model.stats["obs_std"]
    one, multi = [], []
    for obs, action, next_obs in episodes:
        pred = model.predict(obs, action, domain=domain, sample=False).next_obs
        one.append(((pred - next_obs) / scale).square().mean(1))
        n = len(obs) - horizon + 1
        if n <= 0:
            continue
        state = obs[:n]
        for h in range(horizon):
            state = model.predict(state, action[h:h + n], domain=domain, sample=False).next_obs
        multi.append(((state - next_obs[horizon - 1:horizon - 1 + n]) / scale).square().mean(1))
    rmse = {"model_error_1": torch.cat(one).mean().sqrt().item()}
    rmse[f"model_error_{horizon}"] = (torch.cat(multi).mean().sqrt().item() if multi
                                      else float("nan"))
    return rmse
