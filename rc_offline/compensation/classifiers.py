"""Dynamics compensation (DARC, Eysenbach et al. 2020): domain classifiers and delta_r_dynamics.

Two binary classifiers tell target transitions from source ones: ``q_sa`` sees (s, a) and
``q_sas`` sees (s, a, s'). Both output two logits (index 0 = source, 1 = target) and are
trained with cross-entropy on balanced batches, with Gaussian noise added to their inputs
during training only. The reward correction of a source transition is the log-odds

    delta_r_dynamics = [log q_sas(t|s,a,s') - log q_sas(s|s,a,s')]
                     - [log q_sa(t|s,a)     - log q_sa(s|s,a)],

computed from logit differences (log-softmax), never from probabilities pushed through a second
softmax (a known bug in public DARC code that floors the loss at about 0.313).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rc_offline.config import spec
from rc_offline.envs.tasks import ROBOT_STATE
from rc_offline.optim import FusedAdam

SOURCE, TARGET = 0, 1  # logit / label index of each domain


@dataclasses.dataclass
class ClassifierConfig:
    """Domain classifiers of dynamics compensation (SPEC §3)."""

    state_features: list[int] = spec("observation indices the classifiers see, for s and s' "
                                     "alike; default: robot state only (no goal features)",
                                     list(ROBOT_STATE))
    hidden_sizes: tuple[int, ...] = spec("hidden layer widths of q_sa and q_sas", (64, 64),
                                         min=1)
    lr: float = spec("Adam learning rate of both classifiers", 3e-4, min=0.0, strict_min=True)
    noise_std: float = spec("std of Gaussian noise added to classifier inputs during training "
                            "only (DARC used 1.0 on its benchmarks)", 0.1, min=0.0)
    clip: float | None = spec("clip delta_r_dynamics to [-clip, clip] (DARA uses 10); None "
                              "disables clipping", None, min=0.0, strict_min=True)
    min_target_transitions: int = spec("target transitions the classifiers must have seen "
                                       "before delta_r_dynamics is used (warm-up)", 200, min=0)
    batch_size: int = spec("transitions per domain in one classifier update (callers sample)",
                           128, min=1)


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(in_dim, h), nn.ReLU()]
        in_dim = h
    return nn.Sequential(*layers, nn.Linear(in_dim, out_dim))


class DomainClassifiers:
    """q_sa and q_sas, their training step and the dynamics reward correction."""

    def __init__(self, act_dim: int = 2, config: ClassifierConfig | None = None,
                 device: str | torch.device = "cpu"):
        self.config = cfg = config or ClassifierConfig()
        self.device = torch.device(device)
        self.features = torch.as_tensor(list(cfg.state_features), dtype=torch.long,
                                        device=self.device)
        n = len(cfg.state_features)
        hidden = tuple(cfg.hidden_sizes)
        self.q_sa = mlp(n + act_dim, hidden, 2).to(self.device)
        self.q_sas = mlp(2 * n + act_dim, hidden, 2).to(self.device)
        params = [*self.q_sa.parameters(), *self.q_sas.parameters()]
        self.optim = FusedAdam(params, lr=cfg.lr)
        self.num_target_transitions = 0  # how many distinct target transitions exist (callers)
        self.num_updates = 0
        # input standardisation (set_input_stats): noise_std is then in units of each
        # feature's spread, which is what makes DARC's noise level comparable across robots
        self.mean_sa = torch.zeros(n + act_dim, device=self.device)
        self.std_sa = torch.ones(n + act_dim, device=self.device)
        self.mean_sas = torch.zeros(2 * n + act_dim, device=self.device)
        self.std_sas = torch.ones(2 * n + act_dim, device=self.device)

    def set_input_stats(self, obs: Any, act: Any, next_obs: Any) -> None:
        """Standardise classifier inputs with the mean and std of these transitions."""
        for name in ("mean_sa", "mean_sas"):
            getattr(self, name).zero_()
        for name in ("std_sa", "std_sas"):
            getattr(self, name).fill_(1.0)
        x_sa, x_sas = self.inputs(obs, act, next_obs)
        self.mean_sa, self.std_sa = x_sa.mean(0), x_sa.std(0).nan_to_num(1.0).clamp_min(1e-3)
        self.mean_sas, self.std_sas = x_sas.mean(0), x_sas.std(0).nan_to_num(1.0).clamp_min(1e-3)

    # ------------------------------------------------------------------ warm-up
    def observe_target(self, n: int) -> None:
        """Record ``n`` new target transitions available to the classifiers."""
        self.num_target_transitions += int(n)

    @property
    def warmed_up(self) -> bool:
        """True once enough target transitions were seen for delta_r_dynamics to be used."""
        return self.num_target_transitions >= self.config.min_target_transitions

    # ------------------------------------------------------------------ networks
    def _tensor(self, x: Any) -> Tensor:
        return torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x,
                               dtype=torch.float32, device=self.device)

    def inputs(self, obs: Any, act: Any, next_obs: Any) -> tuple[Tensor, Tensor]:
        """Classifier inputs (s_f, a) and (s_f, a, s'_f) with the configured state features."""
        s = self._tensor(obs).index_select(-1, self.features)
        s2 = self._tensor(next_obs).index_select(-1, self.features)
        a = self._tensor(act)
        x_sa, x_sas = torch.cat([s, a], -1), torch.cat([s, a, s2], -1)
        return (x_sa - self.mean_sa) / self.std_sa, (x_sas - self.mean_sas) / self.std_sas

    def logits(self, obs: Any, act: Any, next_obs: Any) -> tuple[Tensor, Tensor]:
        """Noise-free logits (B, 2) of q_sa and q_sas."""
        x_sa, x_sas = self.inputs(obs, act, next_obs)
        return self.q_sa(x_sa), self.q_sas(x_sas)

    # ------------------------------------------------------------------ training
    def update(self, src_obs: Any, src_act: Any, src_next: Any, tgt_obs: Any, tgt_act: Any,
               tgt_next: Any) -> dict[str, Tensor]:
        """One cross-entropy step on a source batch and a target batch.

        Each domain's loss is averaged separately, then the two are averaged, so the classes
        weigh the same even when the batches differ in size. Returns 0-dim tensors: loss,
        loss_sa, loss_sas, acc_sa, acc_sas (accuracies on the noisy training inputs).
        """
        std = self.config.noise_std
        src_sa, src_sas = self.inputs(src_obs, src_act, src_next)
        tgt_sa, tgt_sas = self.inputs(tgt_obs, tgt_act, tgt_next)
        n_src, n_tgt = src_sa.shape[0], tgt_sa.shape[0]
        x_sa = torch.cat([src_sa, tgt_sa])
        x_sas = torch.cat([src_sas, tgt_sas])
        if std > 0:  # input noise regularises the classifiers; training only
            x_sa = x_sa + std * torch.randn_like(x_sa)
            x_sas = x_sas + std * torch.randn_like(x_sas)
        labels = torch.cat([torch.full((n_src,), SOURCE, device=self.device),
                            torch.full((n_tgt,), TARGET, device=self.device)])
        weight = torch.cat([torch.full((n_src,), 0.5 / n_src, device=self.device),
                            torch.full((n_tgt,), 0.5 / n_tgt, device=self.device)])
        out_sa, out_sas = self.q_sa(x_sa), self.q_sas(x_sas)
        # cross_entropy applies log-softmax to the logits: exactly one softmax
        loss_sa = (F.cross_entropy(out_sa, labels, reduction="none") * weight).sum()
        loss_sas = (F.cross_entropy(out_sas, labels, reduction="none") * weight).sum()
        loss = loss_sa + loss_sas
        self.optim.minimize(loss)
        self.num_updates += 1
        with torch.no_grad():
            acc_sa = ((out_sa.argmax(-1) == labels).float() * weight).sum()
            acc_sas = ((out_sas.argmax(-1) == labels).float() * weight).sum()
        return {"loss": loss.detach(), "loss_sa": loss_sa.detach(),
                "loss_sas": loss_sas.detach(), "acc_sa": acc_sa, "acc_sas": acc_sas}

    # ------------------------------------------------------------------ compensation
    @torch.no_grad()
    def delta_r_dynamics(self, obs: Any, act: Any, next_obs: Any, *,
                         with_metrics: bool = False) -> Tensor | tuple[Tensor, dict[str, Tensor]]:
        """Δr_dyn (B,) of transitions (s, a, s'); deterministic (no input noise).

        With ``with_metrics`` also returns {"clip_fraction", "delta_r_dyn_mean"} (0-dim).
        """
        out_sa, out_sas = self.logits(obs, act, next_obs)
        log_sa, log_sas = F.log_softmax(out_sa, -1), F.log_softmax(out_sas, -1)
        delta = ((log_sas[:, TARGET] - log_sas[:, SOURCE])
                 - (log_sa[:, TARGET] - log_sa[:, SOURCE]))
        clip = self.config.clip
        clip_fraction = torch.zeros((), device=self.device)
        if clip is not None:
            clip_fraction = (delta.abs() > clip).float().mean()
            delta = delta.clamp(-clip, clip)
        if not with_metrics:
            return delta
        return delta, {"clip_fraction": clip_fraction, "delta_r_dyn_mean": delta.mean()}

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Tensor]:
        out = {f"q_sa.{k}": v for k, v in self.q_sa.state_dict().items()}
        out |= {f"q_sas.{k}": v for k, v in self.q_sas.state_dict().items()}
        out["num_target_transitions"] = torch.tensor(self.num_target_transitions)
        out["num_updates"] = torch.tensor(self.num_updates)
        for name in ("mean_sa", "std_sa", "mean_sas", "std_sas"):
            out[f"input.{name}"] = getattr(self, name)
        out |= self.optim.flat_state("optim.")
        return {k: v.detach().cpu().contiguous().clone() for k, v in out.items()}

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        self.q_sa.load_state_dict({k[5:]: v for k, v in state.items() if k.startswith("q_sa.")})
        self.q_sas.load_state_dict({k[6:]: v for k, v in state.items()
                                    if k.startswith("q_sas.")})
        self.num_target_transitions = int(state["num_target_transitions"])
        self.num_updates = int(state.get("num_updates", torch.tensor(0)))
        for name in ("mean_sa", "std_sa", "mean_sas", "std_sas"):
            if f"input.{name}" in state:
                setattr(self, name, state[f"input.{name}"].to(self.device))
        self.optim.load_flat_state(state, "optim.")
