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

from rc_offline.agents.sac import EnsembleMLP, StackMember
from rc_offline.config import spec
from rc_offline.optim import FusedAdam

MIN_LOGVAR, MAX_LOGVAR = -10.0, 0.5  # soft bounds of the predicted log variance (MBPO's)


@dataclasses.dataclass
class DynamicsModelConfig:
    """The target dynamics model's shape and training."""

    members: int = spec("ensemble members", 5, min=2)
    hidden_sizes: tuple[int, ...] = spec("hidden layer widths (a step of three of 200 took "
                                         "20 ms on one core, two of 200 11 ms: "
                                         "docs/BENCHMARKS.md)", (200, 200),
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
    """Ensemble p(s' - s, r | s, a, domain); domain 1 is the target, 0 the source.

    For K seeds at once (the seed axis): the K seeds' ensembles are one stack of K x members
    networks (seed k's are members k * members ...), each seed with its own statistics;
    :meth:`update_seeds` takes one step for all, the loss the sum of the K seeds' losses, so
    each member's step is the one it would take alone. Methods take ``seed`` (default 0);
    :meth:`member` is one seed's view for a run.
    """

    def __init__(self, obs_dim: int, act_dim: int, config: DynamicsModelConfig,
                 device: torch.device | str = "cpu", seeds: int = 1, init: bool = True):
        self.obs_dim, self.act_dim, self.config, self.seeds = obs_dim, act_dim, config, seeds
        self.device = torch.device(device)
        # input: standardised s, the action through the source's or the target's weights,
        # the domain flag; output: mean and log variance of (standardised ds, r)
        in_dim = obs_dim + 2 * act_dim + 1
        self.out_dim = obs_dim + 1
        self.net = EnsembleMLP(in_dim, tuple(config.hidden_sizes), 2 * self.out_dim,
                               config.members * seeds).to(self.device)
        if init:
            for k in range(seeds):
                self.init_seed(k)
        self.optimizer = FusedAdam(self.net.sequential_params(), lr=config.lr,
                                   weight_decay=config.weight_decay)

        def rows(n: int, value: float) -> Tensor:
            return torch.full((seeds, n), value, device=self.device)

        self._stats = {"obs_mean": rows(obs_dim, 0.0), "obs_std": rows(obs_dim, 1.0),
                       "out_mean": rows(self.out_dim, 0.0), "out_std": rows(self.out_dim, 1.0)}
        self.steps = 0

    def init_seed(self, k: int) -> None:
        """Draw seed ``k``'s members from the global RNG, as ``nn.Linear`` layers are."""
        for m in range(self.config.members):
            self.net.init_linear(k * self.config.members + m)

    def member(self, k: int) -> DynamicsModelMember:
        return DynamicsModelMember(self, k)

    def _members(self, seed: int) -> slice:
        return slice(seed * self.config.members, (seed + 1) * self.config.members)

    def stats(self, seed: int = 0) -> dict[str, Tensor]:
        return {k: v[seed] for k, v in self._stats.items()}

    def set_stats(self, obs: Tensor, delta: Tensor, reward: Tensor, seed: int = 0) -> None:
        """Standardise inputs and outputs with these transitions' statistics (floored, so a
        dimension constant in the data, e.g. the reacher's goal, cannot blow up)."""
        out = torch.cat([delta, reward[:, None]], 1)
        for key, value in (("obs_mean", obs.mean(0)), ("obs_std", obs.std(0).clamp_min(1e-3)),
                           ("out_mean", out.mean(0)), ("out_std", out.std(0).clamp_min(1e-3))):
            self._stats[key][seed] = value

    def _inputs(self, obs: Tensor, action: Tensor, domain: Tensor, seed: int) -> Tensor:
        st = self.stats(seed)
        s = (obs - st["obs_mean"]) / st["obs_std"]
        d = domain[..., None]
        return torch.cat([s, action * (1 - d), action * d, d], -1)

    def _heads(self, x: Tensor, seed: int | None = None) -> tuple[Tensor, Tensor]:
        """Means and log variances of every member (``seed``: that seed's only)."""
        params = None
        if seed is not None and self.seeds > 1:
            part = self._members(seed)
            params = [p[part] for p in (*self.net.weights, *self.net.biases)]
        out = self.net(x, params)
        mean, raw = out[..., : self.out_dim], out[..., self.out_dim:]
        # soft bounds: gradients never vanish at the limits, as a hard clamp's would
        logvar = MAX_LOGVAR - torch.nn.functional.softplus(MAX_LOGVAR - raw)
        logvar = MIN_LOGVAR + torch.nn.functional.softplus(logvar - MIN_LOGVAR)
        return mean, logvar

    def update_seeds(self, payloads: list[tuple]) -> list[dict[str, Tensor]]:
        """One Gaussian-NLL step for every seed; ``payloads[k]`` = seed k's (obs, action,
        next_obs, reward, domain), each (members, B, ...): every member its own bootstrap
        draw. Returns each seed's mean squared error of the means (standardised)."""
        inputs, targets = [], []
        for k, (obs, action, next_obs, reward, domain) in enumerate(payloads):
            st = self.stats(k)
            inputs.append(self._inputs(obs, action, domain, k))
            target = torch.cat([next_obs - obs, reward[..., None]], -1)
            targets.append((target - st["out_mean"]) / st["out_std"])
        mean, logvar = self._heads(torch.cat(inputs))
        target = torch.cat(targets)
        per_seed = ((mean - target).square() * torch.exp(-logvar) + logvar).reshape(
            len(payloads), -1).mean(1)
        self.optimizer.minimize(per_seed.sum())
        self.steps += 1
        errors = (mean.detach() - target).square().reshape(len(payloads), -1).mean(1)
        return [{"model_loss": e} for e in errors]

    def update(self, obs: Tensor, action: Tensor, next_obs: Tensor, reward: Tensor,
               domain: Tensor) -> Tensor:
        """One step of a one-seed model (see :meth:`update_seeds`)."""
        if self.seeds != 1:
            raise RuntimeError("stacked seeds update together: use update_seeds")
        return self.update_seeds([(obs, action, next_obs, reward, domain)])[0]["model_loss"]

    @torch.no_grad()
    def predict(self, obs: Tensor, action: Tensor, generator: torch.Generator | None = None,
                domain: float = 1.0, sample: bool = True, seed: int = 0) -> ModelPrediction:
        """The next step of each row, from a random member each (``sample``: plus that
        member's Gaussian noise, as MBPO steps its model); ``sample=False`` gives the
        ensemble mean (for prediction errors)."""
        d = torch.full(obs.shape[:1], float(domain), device=obs.device)
        mean, logvar = self._heads(self._inputs(obs, action, d, seed), seed)  # (members, B, out)
        spread = mean[..., : self.obs_dim].std(0).norm(dim=-1)
        if sample:
            pick = torch.randint(0, mean.shape[0], (obs.shape[0],), generator=generator,
                                 device=obs.device)
            rows = torch.arange(obs.shape[0], device=obs.device)
            noise = torch.randn(mean.shape[1:], generator=generator, device=obs.device)
            out = mean[pick, rows] + noise * torch.exp(0.5 * logvar[pick, rows])
        else:
            out = mean.mean(0)
        st = self.stats(seed)
        out = out * st["out_std"] + st["out_mean"]
        return ModelPrediction(obs + out[:, : self.obs_dim], out[:, -1], spread)

    # -- checkpoints: a seed's is the one-seed layout ------------------------------------------
    def state_dict(self, seed: int = 0) -> dict[str, Tensor]:
        part = self._members(seed)
        out = {f"net.{k}": v[part].clone() for k, v in self.net.state_dict().items()}
        for i, entry in self.optimizer.state_dict().items():
            out[f"opt.{i}.step"] = entry["step"]
            out.update({f"opt.{i}.{k}": entry[k][part].clone() for k in ("exp_avg", "exp_avg_sq")})
        out.update({f"stats.{k}": v for k, v in self.stats(seed).items()})
        out["steps"] = torch.tensor(self.steps)
        return out

    def load_state_dict(self, state: dict[str, Tensor], seed: int = 0) -> None:
        part = self._members(seed)
        with torch.no_grad():
            for key, value in self.net.state_dict().items():
                value[part] = state[f"net.{key}"]
            for i, entry in self.optimizer.state_dict().items():
                entry["step"].copy_(state[f"opt.{i}.step"].reshape(()))
                for k in ("exp_avg", "exp_avg_sq"):
                    entry[k][part] = state[f"opt.{i}.{k}"]
            for key in self._stats:
                self._stats[key][seed] = state[f"stats.{key}"].to(self.device)
        self.steps = int(state["steps"])


class DynamicsModelMember(StackMember):
    """Seed ``k``'s view of a stacked :class:`DynamicsModel`: what a run uses."""

    @property
    def steps(self) -> int:
        return self.stack.steps

    def stats(self) -> dict[str, Tensor]:
        return self.stack.stats(self.k)

    def set_stats(self, obs: Tensor, delta: Tensor, reward: Tensor) -> None:
        self.stack.set_stats(obs, delta, reward, self.k)

    def predict(self, obs: Tensor, action: Tensor, generator: torch.Generator | None = None,
                domain: float = 1.0, sample: bool = True) -> ModelPrediction:
        return self.stack.predict(obs, action, generator, domain, sample, seed=self.k)


def prediction_errors(model: DynamicsModel | DynamicsModelMember, episodes: list[tuple[Tensor, Tensor, Tensor]],
                      horizon: int = 5, domain: float = 1.0) -> dict[str, float]:
    """Root mean squared error of the ensemble-mean prediction, one step and ``horizon``
    steps open loop (the model fed its own predictions and the recorded actions), in units
    of each observation dimension's spread, on held-out episodes (obs, action, next_obs)."""
    scale = model.stats()["obs_std"]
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
