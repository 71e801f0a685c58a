"""Task compensation: Δr_task = r_tgt - r_src, goal relabelling, and a learned reward model.

When the target task card gives the reward formula the correction is exact
(:func:`delta_r_task`). When the target reward is only observed, a :class:`RewardModel` is fitted
on the budgeted target transitions and stands in for ``r_tgt``. Goals do not affect dynamics, so
source transitions may be seen with goals drawn from the target task (:func:`relabel_goals`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from torch import Tensor

from rc_offline.cards import TaskCard, load_task
from rc_offline.compensation.classifiers import mlp
from rc_offline.config import spec
from rc_offline.envs.tasks import OBS_DIM, relabel_goal, sample_goals, task_reward
from rc_offline.optim import FusedAdam


def delta_r_task(source_task: TaskCard | str, target_task: TaskCard | str, obs: Any, act: Any,
                 next_obs: Any) -> Any:
    """r_tgt(s, a, s') - r_src(s, a, s') from the task cards' formulas (numpy or torch)."""
    src, tgt = load_task(source_task), load_task(target_task)
    return task_reward(tgt, obs, act, next_obs) - task_reward(src, obs, act, next_obs)


def relabel_goals(obs: Any, next_obs: Any, target_task: TaskCard | str,
                  rng: np.random.Generator) -> tuple[Any, Any, np.ndarray]:
    """Source transitions seen with goals of the target task: one fresh goal per transition,
    the same for s and s' (goals do not move). Returns (obs, next_obs, goals).

    The source reward of the original transition refers to the old goal: after relabelling,
    recompute it with the source formula (``task_reward(source_task, ...)``) or use the target
    reward directly, so r_src + Δr_task = r_tgt holds on the relabelled transition.
    """
    goals = sample_goals(load_task(target_task), int(np.shape(obs)[0]), rng)
    g: Any = goals.astype(np.float32)
    if isinstance(obs, Tensor):
        g = torch.as_tensor(g, dtype=obs.dtype, device=obs.device)
    else:
        g = g.astype(np.asarray(obs).dtype)
    return relabel_goal(obs, g), relabel_goal(next_obs, g), goals


@dataclasses.dataclass
class RewardModelConfig:
    """Regressor r(s, a, s') fitted on target transitions when the reward has no formula."""

    features: list[int] = spec("observation indices used for s and s' (the reward depends on "
                               "the goal, so the default is the full observation)",
                               list(range(OBS_DIM)))
    hidden_sizes: tuple[int, ...] = spec("hidden layer widths", (128, 128), min=1)
    lr: float = spec("Adam learning rate", 1e-3, min=0.0, strict_min=True)
    batch_size: int = spec("transitions per gradient step", 256, min=1)
    weight_decay: float = spec("Adam weight decay (L2); small budgets overfit easily", 0.0,
                               min=0.0)


class RewardModel:
    """Small MLP regressor (s, a, s') -> r trained with mean squared error."""

    def __init__(self, act_dim: int = 2, config: RewardModelConfig | None = None,
                 device: str | torch.device = "cpu"):
        self.config = cfg = config or RewardModelConfig()
        self.device = torch.device(device)
        self.features = torch.as_tensor(list(cfg.features), dtype=torch.long, device=self.device)
        self.net = mlp(2 * len(cfg.features) + act_dim, tuple(cfg.hidden_sizes), 1).to(self.device)
        self.optim = FusedAdam(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.num_updates = 0
        in_dim = 2 * len(cfg.features) + act_dim
        # input standardisation (set_input_stats); identity until set
        self.input_mean = torch.zeros(in_dim, device=self.device)
        self.input_std = torch.ones(in_dim, device=self.device)
        self._stats_set = False

    def _tensor(self, x: Any) -> Tensor:
        return torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x,
                               dtype=torch.float32, device=self.device)

    def _inputs(self, obs: Any, act: Any, next_obs: Any) -> Tensor:
        s = self._tensor(obs).index_select(-1, self.features)
        s2 = self._tensor(next_obs).index_select(-1, self.features)
        x = torch.cat([s, self._tensor(act), s2], -1)
        return (x - self.input_mean) / self.input_std

    def set_input_stats(self, obs: Any, act: Any, next_obs: Any) -> None:
        """Standardise inputs with the mean and std of these transitions (e.g. the target
        budget so far). ``fit`` and the first ``update`` call it; call it again as data grows."""
        self.input_mean.zero_()
        self.input_std.fill_(1.0)
        x = self._inputs(obs, act, next_obs)
        self.input_mean, self.input_std = x.mean(0), x.std(0).nan_to_num(1.0).clamp_min(1e-6)
        self._stats_set = True

    def update(self, obs: Any, act: Any, next_obs: Any, reward: Any) -> dict[str, Tensor]:
        """One MSE step on a batch; returns {"reward_model_loss": 0-dim tensor}."""
        if not self._stats_set:
            self.set_input_stats(obs, act, next_obs)
        pred = self.net(self._inputs(obs, act, next_obs)).squeeze(-1)
        loss = (pred - self._tensor(reward).reshape(-1)).square().mean()
        self.optim.minimize(loss)
        self.num_updates += 1
        return {"reward_model_loss": loss.detach()}

    def fit(self, obs: Any, act: Any, next_obs: Any, reward: Any, steps: int,
            generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """``steps`` minibatch updates on the given transitions (e.g. the target budget)."""
        data = [self._tensor(x) for x in (obs, act, next_obs, reward)]
        n = data[0].shape[0]
        self.set_input_stats(*data[:3])  # standardise inputs with this data's statistics
        metrics: dict[str, Tensor] = {}
        for _ in range(steps):
            idx = torch.randint(n, (min(self.config.batch_size, n),), generator=generator)
            idx = idx.to(self.device)
            metrics = self.update(*(x[idx] for x in data))
        return metrics

    @torch.no_grad()
    def predict(self, obs: Any, act: Any, next_obs: Any) -> Tensor:
        """Predicted reward (B,)."""
        return self.net(self._inputs(obs, act, next_obs)).squeeze(-1)

    def state_dict(self) -> dict[str, Tensor]:
        out = dict(self.net.state_dict())
        out |= {"input_mean": self.input_mean, "input_std": self.input_std}
        return {k: v.detach().cpu().contiguous().clone() for k, v in out.items()}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        state = dict(state)
        self.input_mean = state.pop("input_mean").to(self.device)
        self.input_std = state.pop("input_std").to(self.device)
        self._stats_set = True
        self.net.load_state_dict(state)


def delta_r_task_learned(model: RewardModel, source_task: TaskCard | str, obs: Any, act: Any,
                         next_obs: Any) -> Tensor:
    """Δr_task with the target reward predicted by ``model`` and the source reward by formula."""
    r_src = task_reward(load_task(source_task), model._tensor(obs), model._tensor(act),
                        model._tensor(next_obs))
    return model.predict(obs, act, next_obs) - r_src
