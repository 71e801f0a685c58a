"""The model mode of dynamics compensation, as one part of a transfer run.

:class:`ModelRollouts` owns the target dynamics model (:mod:`rc_offline.compensation.model`),
trains it one step per update on the run's source data and target steps, rolls it out
every ``model_rollout_every`` updates from source and target states under the current
policy, and serves the rollouts' transitions as a share of each learner batch. The run
hands it what it needs as plain values and functions (:class:`RolloutInputs`), so the part
knows nothing of how the run is built.

A predicted observation outside the bounds of every observation seen so far (widened by a
tenth of their range) is not kept: its rollout is cut there and the cut is counted
(``model_cut_fraction``), so a model that drifts cannot feed the learner states no robot
reaches.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from rc_offline.compensation.model import DynamicsModelMember, prediction_errors
from rc_offline.transfer.config import TransferConfig

MIN_TARGET_FOR_TRAINING = 32  # target steps before the model trains on them
BOUNDS_MARGIN = 0.1  # of each dimension's observed range
RETAINED_ROUNDS = 4  # rollout rounds the buffer holds (MBPO keeps a few epochs' worth)
STATS_SAMPLE = 20_000
HELDOUT_EPISODES = 3


@dataclass
class RolloutInputs:
    """What the model part reads from its run."""

    source: object  # SourceData: obs, action, next_obs, indices(n, generator)
    target_buffer: object  # TargetBuffer: obs, action, next_obs, reward, size, indices()
    source_target_reward: Callable[[Tensor], Tensor]  # r_tgt of the source rows idx
    source_states: Callable[[int], Tensor]  # n start states from the source (goals as trained)
    act: Callable[[Tensor], Tensor]  # the current policy, sampled
    terminated: Callable[[Tensor], Tensor]  # next_obs -> episode ended
    exact_reward: Callable[[Tensor, Tensor, Tensor], Tensor] | None  # r_tgt(s, a, s') if known
    generator: torch.Generator
    device: torch.device


class ModelRollouts:
    """Target dynamics model, its rollout buffer and its share of the learner's batches."""

    def __init__(self, config: TransferConfig, model: DynamicsModelMember,
                 inputs: RolloutInputs):
        """``model``: this run's seed's member of a stacked dynamics model (the seed axis)."""
        self.config, self.inputs, self.model = config, inputs, model
        obs_dim, act_dim = model.stack.obs_dim, model.stack.act_dim
        src, n = inputs.source, min(len(inputs.source), STATS_SAMPLE)
        idx = src.indices(n, inputs.generator)
        self.model.set_stats(src.obs[idx], src.next_obs[idx] - src.obs[idx],
                             inputs.source_target_reward(idx))
        self.source_low = src.obs[idx].min(0).values
        self.source_high = src.obs[idx].max(0).values
        capacity = config.model_rollout_starts * config.model_horizon * RETAINED_ROUNDS
        dev = inputs.device
        self.buffer = {"obs": torch.zeros(capacity, obs_dim, device=dev),
                       "action": torch.zeros(capacity, act_dim, device=dev),
                       "reward": torch.zeros(capacity, device=dev),
                       "next_obs": torch.zeros(capacity, obs_dim, device=dev),
                       "done": torch.zeros(capacity, device=dev)}
        self.capacity, self.size, self.next = capacity, 0, 0
        self.counts = {"predicted": 0, "cut": 0}  # over the whole run

    # -- training ---------------------------------------------------------------------------
    def train_step(self):
        """One gradient step of every member, each on its own draw: half source, half target
        steps (data=both; the source alone until there are target steps), or target only.
        A request to the stacked model, as a generator (:func:`.seeds.lockstep`); returns
        the step's metrics."""
        tb, src, gen = self.inputs.target_buffer, self.inputs.source, self.inputs.generator
        members, batch = self.model.config.members, self.model.config.batch_size
        have_target = tb.size >= MIN_TARGET_FOR_TRAINING
        if self.config.model_data == "target":
            if not have_target:
                return {}
            n_target = batch
        else:
            n_target = batch // 2 if have_target else 0
        parts = []
        if batch - n_target:
            idx = src.indices(members * (batch - n_target), gen)
            parts.append((src.obs[idx], src.action[idx], src.next_obs[idx],
                          self.inputs.source_target_reward(idx), torch.zeros(len(idx))))
        if n_target:
            idx = tb.indices(members * n_target, gen)
            parts.append((tb.obs[idx], tb.action[idx], tb.next_obs[idx], tb.reward[idx],
                          torch.ones(len(idx))))
        obs, action, next_obs, reward, domain = (
            torch.cat([p[i] for p in parts]).to(self.inputs.device) for i in range(5))
        # member-major: member m trains on rows m, m + members, ... (each an iid draw)
        shaped = [t.reshape(batch, members, *t.shape[1:]).transpose(0, 1)
                  for t in (obs, action, next_obs, reward, domain)]
        return (yield self.model, tuple(shaped))

    # -- rollouts ---------------------------------------------------------------------------
    def due(self, updates: int) -> bool:
        return (self.inputs.target_buffer.size >= self.config.model_warmup
                and updates % self.config.model_rollout_every == 0)

    def bounds(self) -> tuple[Tensor, Tensor]:
        """Every observation seen so far (a source sample and the target steps), widened."""
        tb = self.inputs.target_buffer
        low, high = self.source_low, self.source_high
        if tb.size:
            seen = torch.cat([tb.obs[: tb.size], tb.next_obs[: tb.size]])
            low, high = torch.minimum(low, seen.min(0).values), torch.maximum(high, seen.max(0).values)
        margin = BOUNDS_MARGIN * (high - low)
        return low - margin, high + margin

    def rollout(self) -> dict[str, Tensor]:
        """One round: ``model_rollout_starts`` states (half source, half target) stepped
        ``model_horizon`` times under the current policy; returns the round's metrics."""
        cfg, inp = self.config, self.inputs
        tb, n = inp.target_buffer, cfg.model_rollout_starts
        n_source = n // 2
        obs = torch.cat([inp.source_states(n_source),
                         tb.obs[tb.indices(n - n_source, inp.generator)]])
        low, high = self.bounds()
        predicted = cut = 0
        penalties = []
        for _ in range(cfg.model_horizon):
            action = inp.act(obs)
            step = self.model.predict(obs, action, inp.generator)
            inside = ((step.next_obs >= low) & (step.next_obs <= high)).all(1)
            predicted += len(obs)
            cut += int((~inside).sum())
            reward = (step.reward if inp.exact_reward is None
                      else inp.exact_reward(obs, action, step.next_obs))
            penalty = cfg.model_penalty * step.disagreement
            penalties.append(penalty[inside])
            done = inp.terminated(step.next_obs).float()
            self._add(obs[inside], action[inside], (reward - penalty)[inside],
                      step.next_obs[inside], done[inside])
            alive = inside & (done < 0.5)
            obs = step.next_obs[alive]
            if not len(obs):
                break
        self.counts["predicted"] += predicted
        self.counts["cut"] += cut
        kept = torch.cat(penalties)
        return {"model_cut_fraction": torch.tensor(cut / max(predicted, 1)),
                "model_penalty": kept.mean() if len(kept) else torch.tensor(float("nan"))}

    def _add(self, obs: Tensor, action: Tensor, reward: Tensor, next_obs: Tensor,
             done: Tensor) -> None:
        """Into the ring buffer: the oldest rollouts go first."""
        rows = torch.arange(self.next, self.next + len(obs)) % self.capacity
        for key, value in (("obs", obs), ("action", action), ("reward", reward),
                           ("next_obs", next_obs), ("done", done)):
            self.buffer[key][rows] = value
        self.next = (self.next + len(obs)) % self.capacity
        self.size = min(self.capacity, self.size + len(obs))

    def batch(self, n: int) -> dict[str, Tensor]:
        """``n`` rollout transitions, with no behaviour terms (the policy's own actions)."""
        idx = torch.randint(0, self.size, (n,), generator=self.inputs.generator,
                            device=self.inputs.device)
        zeros = torch.zeros(n, device=self.inputs.device)
        return {**{k: v[idx] for k, v in self.buffer.items()}, "bc_mask": zeros,
                "awbc_mask": zeros.clone()}

    # -- diagnostics, checkpoints -----------------------------------------------------------
    def diagnostics(self, episodes: list[tuple[Tensor, Tensor, Tensor]]) -> dict:
        """Prediction errors on held-out target episodes (never buffered), for the target
        domain and, for comparison, as if they were source steps; the share of predicted
        steps cut at the bounds over the run."""
        errors = prediction_errors(self.model, episodes, self.config.model_horizon)
        as_source = prediction_errors(self.model, episodes, self.config.model_horizon,
                                      domain=0.0)
        return {**errors, **{f"{k}_as_source": v for k, v in as_source.items()},
                "model_cut_fraction": self.counts["cut"] / max(self.counts["predicted"], 1),
                "model_predicted_steps": self.counts["predicted"],
                "model_train_steps": self.model.steps}

    def tensors(self) -> dict[str, Tensor]:
        out = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        out.update({f"model_buffer.{k}": v[: self.size] for k, v in self.buffer.items()})
        out["model_buffer.position"] = torch.tensor([self.next, self.size, self.counts["predicted"],
                                                     self.counts["cut"]])
        return out

    def load(self, tensors: dict[str, Tensor]) -> None:
        self.model.load_state_dict({k[6:]: v for k, v in tensors.items()
                                    if k.startswith("model.")})
        self.next, self.size, predicted, cut = (int(x) for x in tensors["model_buffer.position"])
        self.counts = {"predicted": predicted, "cut": cut}
        for key, value in self.buffer.items():
            value[: self.size] = tensors[f"model_buffer.{key}"]


def heldout_episodes(act: Callable[[np.ndarray], np.ndarray], robot, task, seed: int,
                     episodes: int = HELDOUT_EPISODES,
                     device: torch.device | str = "cpu") -> list[tuple[Tensor, Tensor, Tensor]]:
    """(obs, action, next_obs) of each of ``episodes`` target episodes of ``act``: like
    evaluation episodes, never buffered and never counted against the budget."""
    from rc_offline.envs.family import make_world

    out = []
    for e in range(episodes):
        env = make_world(robot, task)
        obs, _ = env.reset(seed=seed + e)
        rows = []
        while True:
            action = np.asarray(act(obs), np.float32)
            next_obs, _, terminated, truncated, _ = env.step(action)
            rows.append((obs, action, next_obs))
            obs = next_obs
            if terminated or truncated:
                break
        out.append(tuple(torch.as_tensor(np.stack(part), dtype=torch.float32, device=device)
                         for part in zip(*rows, strict=True)))
    return out  # type: ignore[return-value]
