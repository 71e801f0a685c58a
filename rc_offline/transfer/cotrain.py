"""Algorithm 2, co-training (Transfer_1): a source learner and a target learner teach each other.

Robot R1 knows task T1 (the source dataset ``config.source[0]``); robot R2 knows task T2 (its
own data: the budgeted target steps, plus ``config.source[1]`` when given, a dataset of the
target world). Two learners:

- pi_target learns the target world (``config.robot`` / ``config.task``) exactly as in
  Algorithm 1 (:class:`~rc_offline.transfer.single.TransferRun`, whose loop, budget,
  checkpoints and metrics this class reuses): source transitions with the compensated reward,
  target transitions with their true reward, every target step through ``TargetWorld``.
- pi_source keeps learning its own world from D_source (true reward) and, once there are
  target transitions, from those transitions compensated *towards the source* world
  (r~ = r_tgt + Δr_task(T2->T1) + Δr_dyn(R2->R1)): "training is conducted based on the reward
  compensation learned from the target to update the source policy" (paper §3.4).

pi_target starts as an exact copy of pi_source. Each direction has its own compensation
parameters: theta_st (classifiers source-vs-target) and theta_ts (classifiers target-vs-source).
Every ``r_co`` updates the dynamics compensation of each direction is mixed with the other
direction's estimate on the same transition, sign flipped:

    r~ = r + beta * Δr + (1 - beta) * Δr~,   Δr~ = -Δr_reverse(s, a, s')

and otherwise r~ = r + Δr. Task compensation from the task cards is exact and antisymmetric
(Δr_task(T2->T1) = -Δr_task(T1->T2)), so mixing it would change nothing; the mixing is applied
to the learned (dynamics) term, as in the paper's formula.
"""

from __future__ import annotations

import dataclasses

import torch

from rc_offline.agents.sac import Batch, SACConfig
from rc_offline.cards import load_robot, load_task
from rc_offline.envs.evaluation import ActorPolicy, evaluate, references
from rc_offline.envs.layout import layout_of
from rc_offline.envs.tasks import (
    relabel_transitions,
    sample_goals_torch,
    task_reward,
)
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.exploration import ThetaController, pad_alpha_scale
from rc_offline.transfer.loop import Run, resolve_device
from rc_offline.transfer.rundir import RunDirectory
from rc_offline.transfer.seeds import SeedSlot, StepRequests
from rc_offline.transfer.single import (
    TransferRun,
    dynamics_weight,
    make_classifiers,
    new_learner,
    refuse_non_reacher,
)
from rc_offline.transfer.sources import SourceData, load_sources

DEFAULT_BETA = 0.5  # weight of a direction's own Δr when mixing (config.beta when it exists)
DEFAULT_R_CO = 2  # updates between mixed-compensation updates (config.r_co when it exists)


def mix_compensation(delta: torch.Tensor, delta_reverse: torch.Tensor,
                     weight: float) -> torch.Tensor:
    """weight * Δr + (1 - weight) * Δr~ with Δr~ = -Δr_reverse (same transitions)."""
    return weight * delta + (1.0 - weight) * (-delta_reverse)


def setting(config: TransferConfig, name: str, default):
    """A co-training setting from the config when the field exists, else its default."""
    return getattr(config, name, default)


def load_one_source(config: TransferConfig, path: str, device: torch.device) -> SourceData:
    """One dataset as SourceData (``load_sources`` takes all of ``config.source`` at once)."""
    return load_sources(dataclasses.replace(config, source=[path]), device)


def refuse_unsupported(config: TransferConfig, algorithm: str) -> None:
    if config.baseline != "none":
        raise RcOfflineError(f"--algorithm {algorithm} --baseline {config.baseline}: baselines "
                             "are Algorithm-1 runs; use --algorithm single for them")
    if config.source_online:
        raise RcOfflineError(f"--algorithm {algorithm}: --source-online is not supported yet "
                             "(sources are fixed datasets)")


class CoTrainedDynamics:
    """theta_st and theta_ts dynamics classifiers behind the DomainClassifiers interface that
    Algorithm 1's batch code calls (``delta_r_dynamics`` is the source->target direction).

    ``forward`` tells source (label 0) from target (label 1); ``reverse`` is trained on the same
    batches with the domains swapped, so it estimates the target->source compensation. While
    ``mixing`` is on, each direction's Δr is mixed with the other's, sign flipped.
    """

    def __init__(self, forward, reverse, beta: float):
        self.forward, self.reverse, self.beta = forward, reverse, float(beta)
        self.mixing = False
        self.last_reverse: dict[str, torch.Tensor] = {}

    @property
    def config(self):
        return self.forward.config

    @property
    def warmed_up(self) -> bool:
        return self.forward.warmed_up and self.reverse.warmed_up

    def observe_target(self, n: int) -> None:
        self.forward.observe_target(n)
        self.reverse.observe_target(n)

    def update_requests(self, src_obs, src_act, src_next, tgt_obs, tgt_act,
                        tgt_next) -> StepRequests:
        """One step of both directions as requests (:func:`.seeds.lockstep`): the forward
        classifiers on the batches, the reverse ones with the domains swapped."""
        out = yield self.forward, (src_obs, src_act, src_next, tgt_obs, tgt_act, tgt_next)
        self.last_reverse = yield self.reverse, (tgt_obs, tgt_act, tgt_next,
                                                 src_obs, src_act, src_next)
        return out

    def update(self, *batch) -> dict[str, torch.Tensor]:
        """One step of both directions, each classifier on its own (no other seeds)."""
        steps = self.update_requests(*batch)
        request = next(steps)
        while True:
            learner, payload = request
            try:
                request = steps.send(learner.update(*payload))
            except StopIteration as stop:
                return stop.value

    def delta_r_dynamics(self, obs, act, next_obs, *, with_metrics: bool = False):
        """Compensation of source transitions for the target learner (theta_st, mixed)."""
        return self._delta(self.forward, self.reverse, obs, act, next_obs, with_metrics)

    def delta_r_reverse(self, obs, act, next_obs, *, with_metrics: bool = False):
        """Compensation of target transitions for the source learner (theta_ts, mixed)."""
        return self._delta(self.reverse, self.forward, obs, act, next_obs, with_metrics)

    def _delta(self, own, other, obs, act, next_obs, with_metrics: bool):
        delta, stats = own.delta_r_dynamics(obs, act, next_obs, with_metrics=True)
        if self.mixing:
            delta = mix_compensation(delta, other.delta_r_dynamics(obs, act, next_obs),
                                     self.beta)
            stats = {**stats, "delta_r_dyn_mean": delta.mean()}
        return (delta, stats) if with_metrics else delta

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {**{f"forward.{k}": v for k, v in self.forward.state_dict().items()},
                **{f"reverse.{k}": v for k, v in self.reverse.state_dict().items()}}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for name in ("forward", "reverse"):
            n = len(name) + 1
            getattr(self, name).load_state_dict(
                {k[n:]: v for k, v in state.items() if k.startswith(name + ".")})


def _of_single(name: str) -> property:
    """An attribute of Algorithm 2's Algorithm-1 part, read and written through."""
    return property(lambda self: getattr(self.single, name),
                    lambda self, value: setattr(self.single, name, value))


class CoTrainRun(Run):
    """One Algorithm-2 run: Algorithm 1's run for pi_target (``self.single``, with R1's
    dataset as its source and R2's own data in its target buffer) composed with pi_source,
    its batches of target transitions compensated towards the source world, and the
    two-direction classifiers."""

    extra_metric_columns = ("source_eval_return", "source_eval_score", "source_eval_success",
                     "source_theta", "mixed", "delta_r_dynamics_reverse",
                     "delta_r_task_reverse", "classifier_loss_reverse", "source_critic_loss",
                     "source_actor_loss", "source_alpha", "source_q_mean")

    def __init__(self, config: TransferConfig, seed: int, rundir: RunDirectory,
                 progress: bool = True, seeds: SeedSlot | None = None):
        refuse_unsupported(config, "cotrain")
        if not config.source:
            raise RcOfflineError("--algorithm cotrain needs a source dataset (--source)")
        if len(config.source) > 2:
            raise RcOfflineError("--algorithm cotrain takes at most two datasets: R1's source "
                                 "world and R2's own (target-world) data")
        self.beta = float(setting(config, "beta", DEFAULT_BETA))
        self.r_co = int(setting(config, "r_co", DEFAULT_R_CO))
        if not 0.0 <= self.beta <= 1.0 or self.r_co < 1:
            raise RcOfflineError(f"cotrain: need 0 <= beta <= 1 and r_co >= 1, got beta "
                                 f"{self.beta}, r_co {self.r_co}")
        device = resolve_device(config.device)
        robot, task = load_robot(config.robot), load_task(config.task)
        refuse_non_reacher(config, layout_of(robot, task), robot)
        prior = self._load_prior(config, robot, task, device)
        # pi_target: Algorithm 1 with R1's dataset as the source (target world, budget,
        # buffer, theta_st classifiers, reward model, schedule, references)
        self.single = TransferRun(config, seed, rundir, progress, seeds,
                                  source=load_one_source(config, config.source[0], device),
                                  prior=prior)
        one = self.single
        self.ctx, self.source, self.comp = one.ctx, one.source, one.comp
        self.robot, self.task, self.agent, self.target = one.robot, one.task, one.agent, one.target
        self.n_prior = 0 if prior is None else len(prior)
        sac_config = SACConfig(batch_size=config.batch_size, bc_weight=config.bc_weight,
                               init_alpha=config.init_alpha,
                               critic_layer_norm=config.critic_layer_norm)
        self.source_agent = new_learner(self.ctx, one.layout, sac_config, one.observation_stats)
        self.agent.load_state_dict(self.source_agent.state_dict())  # pi_target = pi_source
        if one.classifiers is not None:  # theta_st and theta_ts: Algorithm 1 steps both
            one.classifiers = CoTrainedDynamics(
                one.classifiers, make_classifiers(self.ctx, one.layout, self.source), self.beta)
            one.classifiers.observe_target(self.n_prior)
        self.classifiers = one.classifiers
        self.source_explorer = ThetaController(config.explore_theta)
        self.source_refs = references(self.source.robot, self.source.task,
                                      config.eval_episodes)
        self.mixing = False

    # the Algorithm-1 part counts the updates and the wall time, and holds the target buffer
    updates = _of_single("updates")
    wall_s = _of_single("wall_s")
    target_buffer = _of_single("target_buffer")

    @staticmethod
    def _load_prior(config: TransferConfig, robot, task, device) -> SourceData | None:
        if len(config.source) < 2:
            return None
        prior = load_one_source(config, config.source[1], device)
        if prior.robot != robot or prior.task != task:
            raise RcOfflineError(
                f"--algorithm cotrain: the second dataset is R2's own data and must come from "
                f"the target world {robot.name}/{task.name}, not {prior.name}; for "
                "two source worlds use --algorithm multi")
        return prior

    # -- pi_source's batch: own data + target transitions compensated towards the source ---
    def _reverse_batch(self, n: int) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        tb, src = self.target_buffer, self.source
        idx = tb.indices(n, self.generator)
        obs, action, next_obs = tb.obs[idx], tb.action[idx], tb.next_obs[idx]
        reward, done = tb.reward[idx], tb.done[idx]
        stats: dict[str, torch.Tensor] = {}
        if self.comp.task:
            if self.config.goal_relabel:
                goals = sample_goals_torch(src.task, n, self.generator, self.device)
                obs, next_obs = relabel_transitions(obs, next_obs, goals,
                                                    self.config.relabel_mode == "rotate")
            delta_task = task_reward(src.task, obs, action, next_obs) - reward
            reward = reward + self.config.w_task * delta_task
            stats["delta_r_task_reverse"] = delta_task.mean()
        part = {"obs": obs, "action": action, "next_obs": next_obs, "done": done,
                "bc_mask": torch.zeros(n, device=self.device)}
        if self.classifiers is not None and self.classifiers.warmed_up:
            delta_dyn = self.classifiers.delta_r_reverse(obs, action, next_obs)
            reward = reward + dynamics_weight(self.config, self.source_agent) * delta_dyn
            stats["delta_r_dynamics_reverse"] = delta_dyn.mean()
            part["delta"] = delta_dyn
        part["reward"] = reward
        return part, stats

    def _source_learner_batch(self) -> tuple[Batch, dict[str, torch.Tensor]]:
        size, src = self.config.batch_size, self.source
        n_rev = round(size * self.config.target_fraction) if self.target_buffer.size else 0
        parts, stats = [], {}
        if n_rev:
            part, stats = self._reverse_batch(n_rev)
            parts.append(part)
        idx = src.indices(size - n_rev, self.generator)
        parts.append({"obs": src.obs[idx], "action": src.action[idx], "reward": src.reward[idx],
                      "next_obs": src.next_obs[idx], "done": src.done[idx],
                      "bc_mask": torch.ones(size - n_rev, device=self.device)})
        keys = ("obs", "action", "reward", "next_obs", "done", "bc_mask")
        cat = {k: torch.cat([p[k] for p in parts]) for k in keys}
        scale = None
        if "delta" in parts[0]:
            scale = pad_alpha_scale(self.source_explorer.alpha_scale(parts[0]["delta"]), size)
        return Batch(alpha_scale=scale, **cat), stats

    # -- one iteration of Algorithm 2 -------------------------------------------------------
    def step_requests(self) -> StepRequests:
        self.mixing = self.updates % self.r_co == 0
        if self.classifiers is not None:
            self.classifiers.mixing = self.mixing
            self.classifiers.last_reverse = {}
        # target step, theta_st + theta_ts, pi_target update
        metrics = yield from self.single.step_requests()
        if self.classifiers is not None and self.classifiers.last_reverse:
            metrics["classifier_loss_reverse"] = self.classifiers.last_reverse["loss"]
        batch, stats = self._source_learner_batch()
        learned = yield self.source_agent, batch
        metrics.update({f"source_{k}": learned[k] for k in
                        ("critic_loss", "actor_loss", "alpha", "q_mean")})
        metrics.update(stats)
        metrics["mixed"] = torch.tensor(float(self.mixing))
        return metrics

    # -- evaluation, checkpoints, summary ---------------------------------------------------
    def evaluate(self) -> dict[str, float]:
        out = self.single.evaluate()
        res = evaluate(ActorPolicy(self.source_agent.act), self.source.robot, self.source.task,
                       self.config.eval_episodes)
        out.update({"source_eval_return": res.mean_return,
                    "source_eval_score": self.source_refs.score(res.mean_return),
                    "source_eval_success": res.success_rate})
        out["source_theta"] = self.source_explorer.observe(res.mean_return)
        return out

    def checkpoint_tensors(self) -> dict[str, torch.Tensor]:
        out = self.single.checkpoint_tensors()
        out.update({f"source_agent.{k}": v for k, v in self.source_agent.state_dict().items()})
        out["explore.source"] = self.source_explorer.state_tensor()
        return out

    def checkpoint_meta(self) -> dict:
        return self.single.checkpoint_meta()

    def load_checkpoint(self, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        self.single.load_checkpoint(tensors, meta)
        n = len("source_agent.")
        self.source_agent.load_state_dict(
            {k[n:]: v for k, v in tensors.items() if k.startswith("source_agent.")})
        self.source_explorer.load_state_tensor(tensors["explore.source"])

    def final_summary(self, latest: dict) -> dict:
        out = self.single.final_summary(latest)
        out.update({
            "target_prior_transitions": self.n_prior,
            "source_learner": {"world": self.source.name,
                               "final_return": latest.get("source_eval_return"),
                               "final_score": latest.get("source_eval_score"),
                               "final_success": latest.get("source_eval_success"),
                               "expert_return": self.source_refs.expert,
                               "floor_return": self.source_refs.floor},
            "cotrain": {"beta": self.beta, "r_co": self.r_co},
            "exploration": {"target": self.single.explorer.state_dict(),
                            "source": self.source_explorer.state_dict()},
        })
        return out


__all__ = ["CoTrainRun", "CoTrainedDynamics", "mix_compensation"]
