"""Action relabelling: source transitions seen with the target action that reproduces them.

Δr_dyn re-weights source transitions by how likely the target makes their outcome. Where the
classifiers have nothing to rank (every source step about equally feasible, as on
HalfCheetah under ODRL's shifts: docs/RESULTS.md), it changes nothing, and no re-weighting
turns a source action into the one the target robot needs. The target robot can often still
*reach* the source's next state with another action: a lighter world asks for less torque, a
weaker or resized limb for more. An inverse dynamics model a = g(s, s'), fitted on the
budgeted target steps, gives that action, so a source transition (s, a, r, s') becomes
(s, g(s, s'), r', s'): a transition of the target robot wherever g is right. This is grounded
action transformation's idea (Hanna & Stone 2017) applied to a fixed dataset instead of a
simulator; r' is the reward recomputed with the new action (its control cost) where the
world's reward formula allows it.

The model is an ensemble of MLPs on standardised (s, s' - s) with a tanh output inside the
action box, trained by mean squared error, each member on its own bootstrap batches of the
target steps. The members disagree where the target data is thin: a row whose members'
actions spread by more than ``max_disagreement`` (their standard deviation, averaged over the
action's dimensions) keeps its recorded action.

The ensemble is the run's own (not a seed stack): its weights and batches come from a
generator seeded by the run's seed alone, so a run's bits do not depend on which seeds share
its process.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from torch import Tensor

from rc_offline.agents.sac import EnsembleMLP
from rc_offline.config import spec
from rc_offline.optim import FusedAdam

SEED_OFFSET = 7_919  # the ensemble's generator: the run's seed plus this (a stream of its own)


@dataclasses.dataclass
class InverseDynamicsConfig:
    """The inverse dynamics model's shape and training."""

    members: int = spec("ensemble members", 5, min=2)
    hidden_sizes: tuple[int, ...] = spec("hidden layer widths", (256, 256), min=1)
    lr: float = spec("Adam learning rate", 1e-3, min=0.0, strict_min=True)
    batch_size: int = spec("target steps per member per gradient step", 256, min=2)
    weight_decay: float = spec("Adam weight decay (L2): few target steps, a small net", 1e-4,
                               min=0.0)


class InverseDynamics:
    """Ensemble a = g(s, s') of one run, fitted on its target steps."""

    def __init__(self, obs_dim: int, act_dim: int, config: InverseDynamicsConfig, seed: int,
                 device: torch.device | str = "cpu"):
        self.config, self.device = config, torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(seed + SEED_OFFSET)
        self.net = EnsembleMLP(2 * obs_dim, tuple(config.hidden_sizes), act_dim,
                               config.members).to(self.device)
        self._init_weights()
        self.optimizer = FusedAdam(self.net.sequential_params(), lr=config.lr,
                                   weight_decay=config.weight_decay)
        self.mean = torch.zeros(2 * obs_dim, device=self.device)
        self.std = torch.ones(2 * obs_dim, device=self.device)
        self.steps = 0

    def _init_weights(self) -> None:
        """``nn.Linear``'s default ranges (uniform in +-1/sqrt(fan_in)), from the generator."""
        with torch.no_grad():
            for w, b in zip(self.net.weights, self.net.biases, strict=True):
                bound = 1.0 / math.sqrt(w.shape[1])
                w.uniform_(-bound, bound, generator=self.generator)
                b.uniform_(-bound, bound, generator=self.generator)

    def _features(self, obs: Tensor, next_obs: Tensor) -> Tensor:
        return (torch.cat([obs, next_obs - obs], -1) - self.mean) / self.std

    def set_stats(self, obs: Tensor, next_obs: Tensor) -> None:
        """Standardise inputs with these transitions' statistics (floored: a dimension that
        never moves in the data cannot blow up)."""
        x = torch.cat([obs, next_obs - obs], -1)
        self.mean, self.std = x.mean(0), x.std(0).clamp_min(1e-3)

    def update(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> dict[str, Tensor]:
        """One step on ``members`` bootstrap batches of the given transitions (N of them)."""
        n, size = obs.shape[0], self.config.batch_size
        idx = torch.randint(0, n, (self.config.members, size), generator=self.generator,
                            device=self.device)
        x = self._features(obs[idx], next_obs[idx])
        loss = (torch.tanh(self.net(x)) - action[idx]).square().mean()
        self.optimizer.minimize(loss)
        self.steps += 1
        return {"inverse_loss": loss.detach()}

    @torch.no_grad()
    def predict(self, obs: Tensor, next_obs: Tensor) -> tuple[Tensor, Tensor]:
        """The members' mean action for each (s, s') and their spread (the standard
        deviation over members, averaged over the action's dimensions)."""
        actions = torch.tanh(self.net(self._features(obs, next_obs)))
        return actions.mean(0), actions.std(0).mean(-1)

    def state_dict(self) -> dict[str, Tensor]:
        out = {f"net.{k}": v.clone() for k, v in self.net.state_dict().items()}
        for i, entry in self.optimizer.state_dict().items():
            out.update({f"opt.{i}.{k}": v.clone() for k, v in entry.items()})
        out.update({"stats.mean": self.mean, "stats.std": self.std,
                    "steps": torch.tensor(self.steps), "generator": self.generator.get_state()})
        return out

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        self.net.load_state_dict({k[4:]: v for k, v in state.items() if k.startswith("net.")})
        self.optimizer.load_state_dict({
            i: {k: state[f"opt.{i}.{k}"] for k in ("step", "exp_avg", "exp_avg_sq")}
            for i in range(len(self.optimizer.params))})
        self.mean = state["stats.mean"].to(self.device)
        self.std = state["stats.std"].to(self.device)
        self.steps = int(state["steps"])
        self.generator.set_state(state["generator"])
