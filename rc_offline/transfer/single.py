"""Algorithm 1, single transfer: one source (fixed dataset), one target world, one policy.

The budgeted target steps are spread evenly over the updates (the current policy acts); the
domain classifiers learn source-vs-target; source transitions are trained on with the
compensated reward r~ = r_src + w_dyn * delta_r_dynamics + w_task * delta_r_task; target
transitions keep their true reward. The same loop runs the baselines (``target``: no source
data; ``source``: no target steps and no compensation, evaluated zero-shot on the target).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import torch

from rc_offline.agents.sac import Batch, SACConfig
from rc_offline.cards import load_robot, load_task
from rc_offline.compensation.classifiers import ClassifierMember
from rc_offline.compensation.inverse import InverseDynamics, InverseDynamicsConfig
from rc_offline.envs.evaluation import ActorPolicy, evaluate, references
from rc_offline.envs.family import relabels_goals, target_reward
from rc_offline.envs.layout import WorldLayout, layout_of
from rc_offline.envs.tasks import (
    INVARIANT_STATE,
    ROBOT_STATE,
    relabel_transitions,
    sample_goals_torch,
)
from rc_offline.errors import RcOfflineError
from rc_offline.learners.folder import check_starts, load_learner_state
from rc_offline.transfer.budget import TargetWorld
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.exploration import ThetaController, pad_alpha_scale
from rc_offline.transfer.loop import Run, RunContext, open_run
from rc_offline.transfer.rundir import RunDirectory, unprefixed
from rc_offline.transfer.seeds import SeedMember, SeedSlot, StepRequests
from rc_offline.transfer.selection import DISCARDED, PolicySelection
from rc_offline.transfer.sources import SourceData, load_sources

# The reacher's feature sets; a world whose observation holds no goal and no base angle
# (locomotion) gives its classifiers every observation entry under each name.
REACHER_CLASSIFIER_FEATURES = {"robot": list(ROBOT_STATE), "invariant": list(INVARIANT_STATE)}


def classifier_features(name: str, layout: WorldLayout) -> list[int]:
    """Observation indices the domain classifiers see for ``--classifier-features NAME``."""
    if name == "all" or not layout.goal_conditioned:
        return list(range(layout.obs_dim))
    return REACHER_CLASSIFIER_FEATURES[name]


RANDOM_TARGET_STEPS = 100  # target-only SAC starts with random actions, as SB3 does
DIAGNOSTIC_TRANSITIONS = 2000  # source transitions replayed in the target for diagnostics


class TargetBuffer:
    """Preallocated tensors for the budgeted target transitions (at most ``budget``), in the
    order they were taken: episodes stay contiguous, so the buffer is also a dataset (a
    source policy's training, exported as ``medium-replay``)."""

    FIELDS = ("obs", "action", "reward", "next_obs", "done", "truncated", "signals")

    def __init__(self, capacity: int, layout: WorldLayout, device: torch.device):
        self.capacity, self.size = capacity, 0
        self.obs = torch.zeros(capacity, layout.obs_dim, device=device)
        self.action = torch.zeros(capacity, layout.act_dim, device=device)
        self.reward = torch.zeros(capacity, device=device)
        self.next_obs = torch.zeros(capacity, layout.obs_dim, device=device)
        self.done = torch.zeros(capacity, device=device)  # termination only
        self.truncated = torch.zeros(capacity, device=device)  # the time limit
        self.signals = torch.zeros(capacity, len(layout.signal_names), device=device)

    def add(self, obs, action, reward: float, next_obs, done: bool, truncated: bool = False,
            signals=None) -> None:
        i = self.size
        self.obs[i] = torch.as_tensor(obs, dtype=torch.float32)
        self.action[i] = torch.as_tensor(action, dtype=torch.float32)
        self.reward[i] = float(reward)
        self.next_obs[i] = torch.as_tensor(next_obs, dtype=torch.float32)
        self.done[i] = float(done)
        self.truncated[i] = float(truncated)
        if signals is not None:
            self.signals[i] = torch.as_tensor(signals, dtype=torch.float32)
        self.size += 1

    @classmethod
    def holding(cls, prior: SourceData | None, budget: int, layout: WorldLayout,
                device: torch.device) -> TargetBuffer:
        """Room for ``budget`` steps after ``prior`` (recorded target-world data, not
        budgeted; None: an empty buffer)."""
        n_prior = 0 if prior is None else len(prior)
        buffer = cls(max(n_prior + budget, 1), layout, device)
        if n_prior:
            buffer.load({f"target_buffer.{k}": getattr(prior, k)[:n_prior] for k in
                         ("obs", "action", "reward", "next_obs", "done")})
        return buffer

    def indices(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randint(0, self.size, (n,), generator=generator, device=self.obs.device)

    def tensors(self) -> dict[str, torch.Tensor]:
        return {f"target_buffer.{k}": getattr(self, k)[: self.size] for k in self.FIELDS}

    def load(self, tensors: dict[str, torch.Tensor]) -> None:
        """Restore from :meth:`tensors`; checkpoints from before truncation and signals were
        kept lack those two (zeros)."""
        self.size = int(tensors["target_buffer.obs"].shape[0])
        for k in self.FIELDS:
            if f"target_buffer.{k}" in tensors:
                getattr(self, k)[: self.size] = tensors[f"target_buffer.{k}"]


@dataclass
class Compensation:
    """Which compensation terms are in force for this (source, target) pair, and why."""

    dynamics: bool
    task: bool
    notes: list[str]


def active_compensation(config: TransferConfig, source: SourceData | None) -> Compensation:
    notes: list[str] = []
    if config.baseline != "none" or source is None:
        return Compensation(False, False, [f"baseline {config.baseline}: no compensation"])
    same_robot = source.robot == load_robot(config.robot)
    same_task = source.task == load_task(config.task) and config.source_rewards
    dynamics = config.dynamics_compensation and not same_robot
    task = config.task_compensation and not same_task
    if not config.source_rewards:
        if not config.task_compensation:
            raise RcOfflineError("--no-source-rewards needs task compensation (the reward "
                                 "model replaces the missing rewards); drop "
                                 "--no-task-compensation")
        notes.append("reward-free source: r_src comes from the reward model fitted on the "
                     "target budget")
    if config.dynamics_compensation and same_robot:
        notes.append("dynamics compensation off: source and target robots are the same card")
    if config.task_compensation and same_task:
        notes.append("task compensation off: source and target tasks are the same card")
    return Compensation(dynamics, task, notes)


def check_same_layout(source: SourceData, layout: WorldLayout, robot) -> None:
    """Source and target worlds must observe and act alike, or no transition transfers."""
    theirs = layout_of(source.robot, source.task)
    if (theirs.observation_names, theirs.action_names) != (layout.observation_names,
                                                          layout.action_names):
        raise RcOfflineError(
            f"--source {source.name}: its world observes {theirs.obs_dim} numbers and takes "
            f"{theirs.act_dim} actions, the target {robot.name!r} observes {layout.obs_dim} and "
            f"takes {layout.act_dim}; transfer between robots of one family (same observation "
            "and action layout)")


# -- parts every algorithm builds its learners from ---------------------------------------------
def start_updates(config: TransferConfig) -> int:
    """Updates on source data before the first target step (none for target-only SAC, and
    none from a pretrained start, which has learned the source already)."""
    if config.baseline == "target" or config.init:
        return 0
    return min(config.start_updates, config.updates // 5)


def target_steps_due(target: TargetWorld, updates: int, start: int, total_updates: int,
                     budget: int | None = None, spent_elsewhere: int = 0) -> int:
    """Target steps ``target`` takes before update ``updates``: its budget is spread evenly
    over the first 80% of the updates after ``start`` (several per update when the budget
    exceeds the updates, as in high-resource runs). ``budget``: the share of the budget
    spread so (default all of it); ``spent_elsewhere``: steps of the rest already taken."""
    budget = target.target_budget if budget is None else budget
    if budget <= 0 or updates < start or target.remaining <= 0:
        return 0
    span = max(1, int(0.8 * (total_updates - start)))
    done = updates - start + 1
    owed = min(budget, -(-budget * done // span))  # ceil
    return max(0, owed - (target.used - spent_elsewhere))


def dynamics_weight(config: TransferConfig, agent: SeedMember) -> torch.Tensor | float:
    """The weight of delta_r_dynamics in ``agent``'s rewards (``dynamics_temperature``)."""
    if config.dynamics_temperature:
        return config.w_dynamics * agent.alpha
    return config.w_dynamics


def relabel(ctx: RunContext, task, obs: torch.Tensor, next_obs: torch.Tensor | None,
            k: int) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Relabel the first ``k`` rows of ``obs`` (and ``next_obs``) in place with fresh goals
    of ``task`` (``relabel_mode``), the same for a transition's two observations."""
    if k:
        goals = sample_goals_torch(task, k, ctx.generator, ctx.device)
        rotate = ctx.config.relabel_mode == "rotate"
        new_obs, new_next = relabel_transitions(
            obs[:k], obs[:k] if next_obs is None else next_obs[:k], goals, rotate)
        obs[:k] = new_obs
        if next_obs is not None:
            next_obs[:k] = new_next
    return obs, next_obs


def observation_stats(ctx: RunContext, source: SourceData | None, relabel_task=None
                      ) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Mean and std of the source observations the learners train on (goals of
    ``relabel_task`` relabelled in the same share as in training); None without a source
    or with scaling off."""
    if source is None or not ctx.config.obs_normalization:
        return None
    n = min(len(source), 20_000)
    obs = source.obs[source.indices(n, ctx.generator)]
    if relabel_task is not None:
        obs = relabel(ctx, relabel_task, obs.clone(), None,
                      round(n * ctx.config.relabel_fraction))[0]
    return obs.mean(0), obs.std(0, unbiased=False)


def new_learner(ctx: RunContext, layout: WorldLayout, config: SACConfig,
                stats: tuple[torch.Tensor, torch.Tensor] | None) -> SeedMember:
    """A learner: its seed's member of a stacked SAC, drawn from the RNG now (as a
    single-seed SAC would be), with the run's observation statistics."""
    agent = ctx.seed_slot.learner(layout.obs_dim, layout.act_dim, config, ctx.device)
    if stats is not None:
        agent.set_observation_stats(*stats)
    return agent


def make_classifiers(ctx: RunContext, layout: WorldLayout, source: SourceData):
    """This seed's member of the group's stacked domain classifiers, their inputs
    standardised with ``source`` statistics (so noise_std is in units of spread)."""
    from rc_offline.compensation.classifiers import ClassifierConfig

    config = ctx.config
    features = classifier_features(config.classifier_features, layout)
    cfg = ClassifierConfig(state_features=features, noise_std=config.classifier_noise,
                           min_target_transitions=config.classifier_warmup,
                           clip=config.delta_r_clip or None)
    classifiers = ctx.seed_slot.classifiers(layout.act_dim, cfg, ctx.device)
    idx = source.indices(min(len(source), 20_000), ctx.generator)
    classifiers.set_input_stats(source.obs[idx], source.action[idx], source.next_obs[idx])
    return classifiers


def refuse_non_reacher(config: TransferConfig, layout: WorldLayout, robot) -> None:
    """Algorithms 2 and 3 relabel goals and share classifiers between reacher tasks."""
    if not layout.goal_conditioned:
        raise RcOfflineError(f"--algorithm {config.algorithm}: Algorithms 2 and 3 are built "
                             f"for reacher worlds; {robot.name!r} takes --algorithm single")


class TransferRun(Run):
    """One Algorithm-1 run, composed of its parts: the source data, the target world and
    its buffer, the learner, the compensators (domain classifiers, reward model, dynamics
    model) and the diagnostics. :class:`~.loop.RunLoop` drives it; Algorithm 2 holds one
    for its target learner."""

    def __init__(self, config: TransferConfig, seed: int, rundir: RunDirectory,
                 progress: bool = True, seeds: SeedSlot | None = None, *,
                 source: SourceData | None = None, prior: SourceData | None = None):
        """``source``: the source data (default: ``config.source`` loaded; none for
        target-only SAC); ``prior``: recorded data of the target world itself, in the
        target buffer before the first budgeted step (Algorithm 2's R2 data)."""
        self.ctx = open_run(config, seed, rundir, progress, seeds)
        self.robot, self.task = load_robot(config.robot), load_task(config.task)
        self.layout = layout_of(self.robot, self.task)
        # goals to relabel source transitions with exist in goal-reaching task families only
        self.relabels = config.goal_relabel and relabels_goals(self.task)
        if config.baseline == "target":
            self.source = None
        else:
            self.source = source if source is not None else load_sources(config, self.device)
        if self.source is not None:
            check_same_layout(self.source, self.layout, self.robot)
        self.comp = active_compensation(config, self.source)
        # a task gap on a world without goals (a cheetah running backward from data of it
        # running forward): no relabelling makes a recorded action fit the target task, so
        # the source rows get advantage-weighted BC (awbc_beta; none at 0), not BC, which
        # would clone the source task. HalfCheetah forward -> backward, 3 seeds, 1k target
        # steps: return -4654 with BC, -16 without (docs/RESULTS.md)
        self.source_actions_for_other_task = (self.source is not None and self.comp.task
                                              and not relabels_goals(self.task))
        # a pretrained start (--init): read and checked before any weight is drawn
        starts = (check_starts(config.init, config.start_candidates, self.robot, self.task)
                  if config.init else [None])
        self.init, self.start_candidates = starts[0], starts[1:]
        budget = 0 if config.baseline == "source" else config.budget
        self.target = TargetWorld(self.robot, self.task, budget, seed)
        self.target_buffer = TargetBuffer.holding(prior, budget, self.layout, self.device)
        # the statistics draw from the run's generator, the learner's weights from torch's
        self.observation_stats = observation_stats(
            self.ctx, self.source, self.task if self.comp.task and self.relabels else None)
        self.agent = new_learner(self.ctx, self.layout, self.sac_config(), self.observation_stats)
        self.init_state = self._start_from_init()
        self.selection = (PolicySelection(config.select_steps, self.layout.episode_steps, seed,
                                          config.select_margin)
                          if config.select_steps else None)
        self.discarded_actor: dict[str, torch.Tensor] | None = None  # turned down at the end
        self.classifiers = (make_classifiers(self.ctx, self.layout, self.source)
                            if self.comp.dynamics and config.compensation in ("classifier", "both")
                            else None)
        self.reward_model = self._make_reward_model() if self.comp.task and (
            config.target_reward_model or not config.source_rewards) else None
        self.model_rollouts = (self._make_model_rollouts()
                               if self.comp.dynamics and config.compensation in ("model", "both")
                               else None)
        # drawn from a generator of its own: the other parts' random streams stay as they are
        self.inverse = (InverseDynamics(self.layout.obs_dim, self.layout.act_dim,
                                        InverseDynamicsConfig(), seed, self.device)
                        if self.comp.dynamics and config.compensation == "inverse" else None)
        self._inverse_stats_size = 0
        if self.inverse is not None:  # after the common columns: other runs' CSVs unchanged
            self.extra_metric_columns = ("inverse_loss", "relabelled_fraction", "action_shift")
        self._check_source_signals()
        self.updates = 0
        self.start_updates = start_updates(config)
        self.explorer = ThetaController(config.explore_theta)
        self.wall_s = 0.0
        self.refs = references(self.robot, self.task, config.eval_episodes)
        self.online, self.source_every = self._make_online()
        self._reward_stats_size = 16
        self.feasibility = self._make_feasibility_check()
        self.oracle_delta = self._make_oracle_delta()
        self.saturation_warned = False

    def _check_source_signals(self) -> None:
        """Δr_task recomputes the target task's reward on source transitions; a world whose
        rewards need signals the observation leaves out needs them in the source data."""
        if (self.comp.task and self.reward_model is None and self.layout.signal_names
                and self.source.signals is None):
            raise RcOfflineError(
                f"--source {self.source.name}: the data holds no reward signals "
                f"(next.signals: {', '.join(self.layout.signal_names)}), which task "
                f"{self.task.name!r} computes its reward from; collect the source with "
                "rc-offline collect, or learn the target reward with --target-reward-model")

    def _make_online(self):
        """The free source simulator (online mode), stepped every ``source_every`` updates."""
        cfg = self.config
        if not cfg.source_online or self.source is None or cfg.source_steps_per_update <= 0:
            return None, 0
        from rc_offline.transfer.online import online_source

        n = cfg.source_envs
        every = max(1, round(n / cfg.source_steps_per_update))
        self.source.reserve(n * (cfg.updates // every + 1))
        goal_task = self.task if self.comp.task else self.source.task
        return online_source(self.source, goal_task, n, self.seed), every

    # -- set-up -----------------------------------------------------------------------------
    def sac_config(self) -> SACConfig:
        """The learner's settings: BC on the recorded goals, advantage-weighted BC on the
        relabelled ones (their actions were taken for another goal)."""
        cfg = self.config
        relabels = self.source is not None and self.comp.task and self.relabels
        bc_weight = cfg.bc_weight
        if self.source is None or (relabels and cfg.relabel_mode == "goal"
                                   and cfg.relabel_fraction >= 1.0 and cfg.awbc_beta == 0.0):
            bc_weight = 0.0
        awbc = (relabels and cfg.relabel_mode == "goal") or self.source_actions_for_other_task
        # from --init, the networks are shaped as the learner's (older ones had no LayerNorm)
        shape = {"critic_layer_norm": cfg.critic_layer_norm} if self.init is None else {
            "hidden_sizes": tuple(self.init.hparams["config"]["hidden_sizes"]),
            "critic_layer_norm": bool(self.init.hparams["config"].get("critic_layer_norm",
                                                                      False))}
        return SACConfig(batch_size=cfg.batch_size, bc_weight=bc_weight,
                         awbc_beta=cfg.awbc_beta if awbc else 0.0, init_alpha=cfg.init_alpha,
                         actor_average=cfg.actor_average, **shape)

    def _start_from_init(self, info=None, state=None) -> dict[str, torch.Tensor] | None:
        """Load the pretrained learner (--init, or ``info``; its tensors ``state`` where
        already read) into this run's learner: networks, temperature and observation
        statistics; fresh optimiser moments. Returns its tensors (the starting policy stays
        a candidate: :mod:`.selection`)."""
        info = info or self.init
        if info is None:
            return None
        state = load_learner_state(info) if state is None else state
        try:
            ours = {k: v for k, v in self.agent.state_dict().items()
                    if not k.startswith("actor_average.")}  # the average restarts here
            self.agent.load_state_dict({**ours, **state,
                                        "num_updates": torch.tensor(0, dtype=torch.int64)})
        except (RuntimeError, ValueError) as err:
            raise RcOfflineError(f"{info.path}: its tensors do not fit its config.json "
                                 f"({str(err).splitlines()[0][:100]}); the learner folder is "
                                 "damaged, pretrain it again") from None
        return state

    def _make_feasibility_check(self):
        """Source transitions replayed in the target simulator (their true dynamics gap), to
        score delta_r_dynamics against; drawn with their own generator, so the learner's
        random stream is the same with and without diagnostics."""
        if self.classifiers is None or self.config.algorithm != "single":
            return None
        from rc_offline.compensation.diagnostics import DIAG_SEED, feasibility_check

        generator = torch.Generator(device=self.device).manual_seed(DIAG_SEED)
        idx = self.source.indices(min(self.source.fixed_size, DIAGNOSTIC_TRANSITIONS), generator)
        return feasibility_check(self.robot, self.source.obs[idx], self.source.action[idx],
                                 self.source.next_obs[idx])

    def _make_oracle_delta(self) -> torch.Tensor | None:
        """``--dynamics-oracle``: delta_r_dynamics from the true gap of every fixed source
        transition replayed in the target simulator, -min(gap / FEASIBLE_GAP, 5), to tell
        an estimator that misleads from a learner that cannot use a correct signal. A
        turned (relabelled) transition has its unturned gap: the dynamics do not depend on
        the base angle."""
        if not self.config.dynamics_oracle or self.classifiers is None:
            return None
        from rc_offline.compensation.diagnostics import FEASIBLE_GAP, can_replay, feasibility_gap

        if not can_replay(self.robot):
            raise RcOfflineError(f"--dynamics-oracle: transitions of {self.robot.name!r} cannot "
                                 "be replayed from their observations yet; drop the flag")

        n = self.source.fixed_size
        gap = feasibility_gap(self.robot, self.source.obs[:n].cpu().numpy(),
                              self.source.action[:n].cpu().numpy(),
                              self.source.next_obs[:n].cpu().numpy())
        penalty = -torch.as_tensor(gap / FEASIBLE_GAP, dtype=torch.float32).clamp(max=5.0)
        return penalty.to(self.device)

    def _dynamics_check(self) -> dict[str, float]:
        """At each evaluation: how well delta_r_dynamics ranks the true gaps, the
        classifiers' noise-free accuracy on recent training data, and a one-line warning the
        first time they look saturated."""
        if self.feasibility is None or not self.classifiers.warmed_up:
            return {}
        from rc_offline.compensation.diagnostics import (
            calibration,
            is_saturated,
            saturation_warning,
        )

        check, tb = self.feasibility, self.target_buffer
        delta = self.classifiers.delta_r_dynamics(check.obs, check.action, check.next_obs)
        rank = check.rank(delta.cpu().numpy())
        recent = slice(max(0, tb.size - len(check.gap)), tb.size)
        accuracy = calibration(self.classifiers, (check.obs, check.action, check.next_obs),
                               (tb.obs[recent], tb.action[recent], tb.next_obs[recent])
                               ).accuracy_sas
        if is_saturated(accuracy, rank) and not self.saturation_warned:
            self.saturation_warned = True
            from tqdm.auto import tqdm

            tqdm.write(saturation_warning(accuracy, rank), file=sys.stderr)
        return {"dyn_rank_corr": rank, "acc_sas_clean": accuracy}

    def _final_dynamics_diagnostics(self) -> dict | None:
        """diagnostics.json / diagnostics.png in the run directory: feasibility ranking and
        held-out calibration (episodes of the final policy in both worlds, never buffered)."""
        if self.feasibility is None:
            return None
        from rc_offline.compensation.diagnostics import diagnose, policy_transitions
        from rc_offline.transfer.plots import plot_dynamics_diagnostics

        def act(obs):
            return self.agent.act(obs, deterministic=True)

        heldout_source = policy_transitions(act, self.source.robot, self.task)
        heldout_target = policy_transitions(act, self.robot, self.task)
        diag = diagnose(self.classifiers, self.feasibility, heldout_source, heldout_target)
        data = diag.as_dict()
        data["saturated_during_run"] = self.saturation_warned
        self.rundir.write_json("diagnostics.json", data)
        plot_dynamics_diagnostics(data, self.rundir.path / "diagnostics.png",
                                  f"{self.source.name} -> {self.robot.name}/{self.task.name}")
        return {**diag.summary(), "saturated_during_run": self.saturation_warned}

    def _make_model_rollouts(self):
        """The model mode's part: a target dynamics model and its rollouts
        (:mod:`.model_rollouts`), fed with this run's data and current policy."""
        from rc_offline.compensation.model import DynamicsModelConfig
        from rc_offline.envs.family import terminated
        from rc_offline.transfer.model_rollouts import ModelRollouts, RolloutInputs

        src = self.source

        def source_target_reward(idx: torch.Tensor) -> torch.Tensor:
            return self._source_target_reward(src.obs[idx], src.action[idx], src.next_obs[idx],
                                              idx, src.reward[idx])

        def source_states(n: int) -> torch.Tensor:
            obs = src.obs[src.indices(n, self.generator)].clone()
            if self.comp.task and self.relabels:  # start where the learner's source rows are
                obs = relabel(self.ctx, self.task, obs, None,
                              round(n * self.config.relabel_fraction))[0]
            return obs

        def act(obs: torch.Tensor) -> torch.Tensor:
            return torch.as_tensor(self.agent.act(obs.cpu().numpy()), device=self.device)

        exact = None
        if not self.layout.signal_names and self.reward_model is None:
            def exact(obs, action, next_obs):  # the reacher's reward needs only s'
                return target_reward(self.task, obs, action, next_obs)

        inputs = RolloutInputs(
            source=src, target_buffer=self.target_buffer,
            source_target_reward=source_target_reward, source_states=source_states, act=act,
            terminated=lambda next_obs: terminated(self.robot, self.task, next_obs),
            exact_reward=exact, generator=self.generator, device=self.device)
        cfg = self.config
        model = self.ctx.seed_slot.dynamics_model(
            self.layout.obs_dim, self.layout.act_dim,
            DynamicsModelConfig(members=cfg.model_ensemble, data=cfg.model_data), self.device)
        return ModelRollouts(cfg, model, inputs)

    def _source_target_reward(self, obs, action, next_obs, idx, reward) -> torch.Tensor:
        """r_tgt of source transitions: the target task's reward where task compensation is
        on (its formula, or the reward model), else the recorded source reward."""
        if not self.comp.task:
            return reward
        if self.reward_model is not None:
            return self.reward_model.predict(obs, action, next_obs)
        return self._task_formula(obs, action, next_obs, idx)

    def _task_formula(self, obs, action, next_obs, idx) -> torch.Tensor:
        """The target task's reward formula on source rows ``idx`` (their recorded reward
        signals where the world's reward needs them)."""
        signals = None if self.source.signals is None else self.source.signals[idx]
        return target_reward(self.task, obs, action, next_obs, signals)

    def _make_reward_model(self):
        from rc_offline.compensation.task import RewardModelConfig

        config = RewardModelConfig(features=list(range(self.layout.obs_dim)))
        return self.ctx.seed_slot.reward_model(self.layout.act_dim, config, self.device)

    # -- one update ---------------------------------------------------------------------------
    def _take_target_step(self) -> None:
        random_phase = (self.config.baseline == "target" and self.init is None
                        and self.target.used < RANDOM_TARGET_STEPS)
        if random_phase:
            action = torch.rand(self.layout.act_dim, generator=self.generator,
                                device=self.device).cpu().numpy() * 2 - 1
        else:
            obs = self.target.obs if self.target.obs is not None else None
            if obs is None:
                self.target._reset()
                obs = self.target.obs
            action = self.agent.act(obs, deterministic=False)
        obs, next_obs, reward, done, truncated = self.target.step(action)
        self._add_target_step(obs, action, reward, next_obs, done, truncated, self.target.signals)

    def _add_target_step(self, obs, action, reward, next_obs, done, truncated, signals) -> None:
        self.target_buffer.add(obs, action, reward, next_obs, done, truncated, signals)
        if self.classifiers is not None:
            self.classifiers.observe_target(1)

    def target_steps_due(self) -> int:
        """Target steps the run takes before this update (:func:`target_steps_due`); with
        policy selection, the budget less both candidates' steps."""
        if self.selection is None:
            return target_steps_due(self.target, self.updates, self.start_updates,
                                    self.config.updates)
        return target_steps_due(self.target, self.updates, self.start_updates,
                                self.config.updates,
                                budget=self.target.target_budget
                                - (2 + len(self.start_candidates)) * self.selection.steps,
                                spent_elsewhere=self.selection.steps_used)

    def _run_candidate(self) -> list[float]:
        """The current policy's returns on the selection episodes (:mod:`.selection`)."""
        return self.selection.run(lambda obs: self.agent.act(obs, deterministic=True),
                                  self.target, self._add_target_step)

    def _choose_start(self) -> None:
        """Each starting candidate (--init's, then --start-candidates') runs the selection
        episodes; the run starts from the one that returned most."""
        states, returns = [self.init_state], [self._run_candidate()]
        for info in self.start_candidates:
            states.append(self._start_from_init(info))
            returns.append(self._run_candidate())
        start = self.selection.choose_start(returns)
        if self.start_candidates:
            self.init_state = self._start_from_init(self._start_info(), states[start])

    def _start_info(self):
        """The learner the run started from."""
        return ([self.init, *self.start_candidates])[self.selection.start]

    def _select_final(self) -> None:
        """After the last update: the final policy's episodes, and the starting actor back
        if it returned more (do no harm)."""
        if self.selection.choose_final(self._run_candidate()) == "initial":
            state = self.agent.state_dict()
            # the learned actor the rule turned down stays in the checkpoint, so what the
            # rule bought can be measured (rundir.load_policy(run, discarded=True))
            self.discarded_actor = {k: v for k, v in state.items() if k.startswith("actor.")}
            state.update({k: v for k, v in self.init_state.items() if k.startswith("actor.")})
            self.agent.load_state_dict(state)

    def _source_batch(self, n: int) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        src = self.source
        idx = src.indices(n, self.generator)
        obs, action, next_obs = src.obs[idx], src.action[idx], src.next_obs[idx]
        reward, done = src.reward[idx], src.done[idx]
        if not self.config.source_rewards:  # reward-free demonstrations: r_src unknown (0)
            reward = torch.zeros_like(reward)
        stats: dict[str, torch.Tensor] = {}
        if self.inverse is not None and self.inverse.steps >= self.config.inverse_warmup:
            action, reward, stats = self._relabel_actions(obs, action, next_obs, reward, idx)
        # behaviour terms only on the fixed dataset (online rollouts are the policy's own
        # exploratory actions), BC where the recorded action was taken for the goal seen
        fixed = (idx < src.fixed_size).float()
        bc_mask = torch.zeros_like(fixed) if self.source_actions_for_other_task else fixed.clone()
        if self.comp.task:
            if self.relabels:
                k = round(n * self.config.relabel_fraction)  # the first k samples
                obs, next_obs = relabel(self.ctx, self.task, obs.clone(), next_obs.clone(), k)
                if self.config.relabel_mode == "goal":  # recorded actions were for other goals
                    bc_mask[:k] = 0.0
            r_tgt = self._source_target_reward(obs, action, next_obs, idx, reward)
            delta_task = r_tgt - reward
            reward = reward + self.config.w_task * delta_task
            stats["delta_r_task"] = delta_task.mean()
        delta_dyn = None
        awbc_mask = fixed - bc_mask
        if self.classifiers is not None and self.classifiers.warmed_up:
            delta_dyn, dyn_stats = self.classifiers.delta_r_dynamics(obs, action, next_obs,
                                                                     with_metrics=True)
            if self.oracle_delta is not None:  # diagnostic: the true gap instead
                delta_dyn = self.oracle_delta[idx.clamp(max=src.fixed_size - 1)] * fixed
            if self.config.bc_feasibility:
                # exp(delta_r_dyn) = p_target(s'|s,a) / p_source(s'|s,a): keep cloning the
                # actions whose outcome the target robot reproduces, not the infeasible ones
                bc_mask = bc_mask * delta_dyn.clamp(max=0.0).exp()
            if self.config.delta_r_center:
                delta_dyn = delta_dyn - delta_dyn.mean()
            reward = reward + dynamics_weight(self.config, self.agent) * delta_dyn
            stats["delta_r_dynamics"] = dyn_stats["delta_r_dyn_mean"]
            if self.config.delta_r_clip:
                stats["delta_r_clipped"] = dyn_stats["clip_fraction"]
        batch = {"obs": obs, "action": action, "reward": reward, "next_obs": next_obs,
                 "done": done, "bc_mask": bc_mask, "awbc_mask": awbc_mask}
        if self.explorer.active and delta_dyn is not None:
            batch["delta"] = delta_dyn
        return batch, stats

    def _relabel_actions(self, obs, action, next_obs, reward, idx):
        """Source actions replaced by the target action that reproduces their next state,
        where the inverse model's members agree; those rows' rewards recomputed with it
        (the control cost changes) where the reward formula can be evaluated."""
        relabelled, spread = self.inverse.predict(obs, next_obs)
        agree = spread <= self.config.inverse_max_disagreement
        new_action = torch.where(agree[:, None], relabelled, action)
        # the task's formula with the new action (with task compensation on, r_tgt is
        # computed from it in _source_batch anyway)
        if not self.comp.task and (self.source.signals is not None
                                   or not self.layout.signal_names):
            reward = torch.where(agree, self._task_formula(obs, new_action, next_obs, idx),
                                 reward)
        stats = {"relabelled_fraction": agree.float().mean(),
                 "action_shift": (new_action - action).abs().mean()}
        return new_action, reward, stats

    def _update_inverse(self) -> dict[str, torch.Tensor]:
        """One gradient step of the inverse dynamics model on the target steps; its input
        statistics are refreshed each time the target data doubles."""
        tb = self.target_buffer
        if self.inverse is None or tb.size < 32:
            return {}
        if tb.size >= 2 * self._inverse_stats_size:
            self.inverse.set_stats(tb.obs[: tb.size], tb.next_obs[: tb.size])
            self._inverse_stats_size = tb.size
        return self.inverse.update(tb.obs[: tb.size], tb.action[: tb.size],
                                   tb.next_obs[: tb.size])

    def _target_batch(self, n: int) -> dict[str, torch.Tensor]:
        tb = self.target_buffer
        idx = tb.indices(n, self.generator)
        return {"obs": tb.obs[idx], "action": tb.action[idx], "reward": tb.reward[idx],
                "next_obs": tb.next_obs[idx], "done": tb.done[idx],
                "bc_mask": torch.zeros(n, device=self.device),
                "awbc_mask": torch.zeros(n, device=self.device)}

    def _batch(self) -> tuple[Batch, dict[str, torch.Tensor]]:
        cfg, size = self.config, self.config.batch_size
        n_src = 0
        if self.source is None:
            parts, stats = [self._target_batch(size)], {}
        else:
            n_tgt = round(size * cfg.target_fraction) if self.target_buffer.size else 0
            rollouts = self.model_rollouts
            n_model = (round(size * cfg.model_fraction)
                       if rollouts is not None and rollouts.size else 0)
            n_model = min(n_model, size - n_tgt)
            parts, stats = [], {}
            n_src = size - n_tgt - n_model
            if n_src:
                src, stats = self._source_batch(n_src)
                parts.append(src)
            if n_tgt:
                parts.append(self._target_batch(n_tgt))
            if n_model:  # after the source rows: exploration's scale pads past them
                parts.append(rollouts.batch(n_model))
        keys = ("obs", "action", "reward", "next_obs", "done", "bc_mask", "awbc_mask")
        cat = {k: torch.cat([p[k] for p in parts]) for k in keys}
        if cfg.reward_scale != 1.0:
            cat["reward"] = cat["reward"] * cfg.reward_scale
        alpha_scale = self._alpha_scale(parts, size)
        return Batch(alpha_scale=alpha_scale, actor_mask=self._actor_mask(n_src, size),
                     **cat), stats

    def _actor_mask(self, n_source: int, size: int) -> torch.Tensor | None:
        """``actor_rows: source``: 1 on the first ``n_source`` rows (the source part), 0 on
        target steps and model rollouts, which then train the critics only; None: every
        row trains the actor."""
        if self.config.actor_rows == "all" or self.source is None or n_source == size:
            return None  # no source (target-only SAC) or only source rows: every row trains
        mask = torch.zeros(size, device=self.device)
        mask[:n_source] = 1.0
        return mask

    def _alpha_scale(self, parts: list[dict], size: int) -> torch.Tensor | None:
        """Compensation-driven exploration: alpha(s,a) = alpha (1 + theta |dr| / scale) on
        the dynamics-compensated source samples; None (plain SAC) while theta = 0."""
        if "delta" not in parts[0]:
            return None
        return pad_alpha_scale(self.explorer.alpha_scale(parts[0]["delta"]), size)

    def _update_classifiers(self) -> StepRequests:
        """The classifiers' step on balanced source and target batches: a request to the
        stacked classifiers (answered with the other seeds'), or done here when they are
        this run's own (Algorithms 2 and 3)."""
        if (self.classifiers is None or self.target_buffer.size == 0
                or self.updates % self.config.classifier_every):
            return {}
        half = self.config.batch_size // 2
        s = self.source.indices(half, self.generator)
        t = self.target_buffer.indices(half, self.generator)
        tb, src = self.target_buffer, self.source
        batch = (src.obs[s], src.action[s], src.next_obs[s], tb.obs[t], tb.action[t],
                 tb.next_obs[t])
        if isinstance(self.classifiers, ClassifierMember):
            out = yield self.classifiers, batch
        else:  # Algorithm 2's two directions, each a member of its own stack
            out = yield from self.classifiers.update_requests(*batch)
        return {"classifier_loss": out["loss"], "acc_sa": out["acc_sa"], "acc_sas": out["acc_sas"]}

    def _update_reward_model(self) -> StepRequests:
        """Fit r_tgt on the budgeted target transitions (for targets without a formula), a
        request to the stacked reward model; input statistics are refreshed each time the
        target data doubles."""
        tb = self.target_buffer
        if self.reward_model is None or tb.size < 32 or self.updates % 10:
            return {}
        if tb.size >= 2 * self._reward_stats_size:
            self.reward_model.set_input_stats(tb.obs[: tb.size], tb.action[: tb.size],
                                              tb.next_obs[: tb.size])
            self._reward_stats_size = tb.size
        idx = tb.indices(256, self.generator)
        return (yield self.reward_model, (tb.obs[idx], tb.action[idx], tb.next_obs[idx],
                                          tb.reward[idx]))

    def step_requests(self) -> StepRequests:
        """One update of Algorithm 1, as a generator: it yields ``(learner, batch)`` where
        the learner must take a gradient step and is sent that step's metrics, so the
        updates of K seeds can be one stacked update (:func:`.seeds.lockstep`)."""
        if self.selection is not None and self.selection.initial_return is None:
            self._choose_start()  # before anything moves
        for _ in range(self.target_steps_due()):
            self._take_target_step()
        if self.online is not None and self.updates % self.source_every == 0:
            self.online.step(lambda obs: self.agent.act(obs, deterministic=False))
        metrics = dict((yield from self._update_classifiers()))
        metrics.update((yield from self._update_reward_model()))
        metrics.update(self._update_inverse())
        if self.model_rollouts is not None:
            if self.updates % self.config.model_train_every == 0:
                metrics.update((yield from self.model_rollouts.train_step()))
            if self.model_rollouts.due(self.updates):
                metrics.update(self.model_rollouts.rollout())
        batch, stats = self._batch()
        metrics.update((yield self.agent, batch))
        metrics.update(stats)
        self.updates += 1
        if self.updates == self.config.updates:
            if self.config.actor_average:
                self.agent.use_actor_average()
            if self.selection is not None:
                self._select_final()
        return metrics

    # -- evaluation, checkpoints -------------------------------------------------------------
    def evaluate(self) -> dict[str, float]:
        result = evaluate(ActorPolicy(self.agent.act), self.robot, self.task,
                          self.config.eval_episodes)
        out = {"eval_return": result.mean_return, "eval_score": self.refs.score(result.mean_return),
               "eval_success": result.success_rate, "eval_final_distance": result.final_distance}
        if self.config.explore_theta > 0:  # theta adapts to whether exploration pays off
            out["theta"] = self.explorer.observe(result.mean_return)
        out.update(self._dynamics_check())
        return out

    def checkpoint_tensors(self) -> dict[str, torch.Tensor]:
        out = {f"agent.{k}": v for k, v in self.agent.state_dict().items()}
        if self.classifiers is not None:
            out.update({f"classifiers.{k}": v for k, v in self.classifiers.state_dict().items()})
        if self.reward_model is not None:
            out.update({f"reward_model.{k}": v for k, v in self.reward_model.state_dict().items()})
        out.update(self.target_buffer.tensors())
        if self.model_rollouts is not None:
            out.update(self.model_rollouts.tensors())
        if self.inverse is not None:
            out.update({f"inverse.{k}": v for k, v in self.inverse.state_dict().items()})
            out["inverse.stats_size"] = torch.tensor(self._inverse_stats_size)
        if self.online is not None:
            out.update(self.source.online_tensors())
        out["explore.target"] = self.explorer.state_tensor()
        if self.discarded_actor is not None:
            out.update({f"{DISCARDED}{k}": v for k, v in self.discarded_actor.items()})
        return out

    def checkpoint_meta(self) -> dict:
        meta = {"target": self.target.state(), "agent": self.agent.hparams()}
        if self.selection is not None:
            meta["selection"] = self.selection.state()
        return meta

    def load_checkpoint(self, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        self.agent.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("agent.")})
        if self.classifiers is not None:
            self.classifiers.load_state_dict(
                {k[12:]: v for k, v in tensors.items() if k.startswith("classifiers.")})
        if self.reward_model is not None:
            self.reward_model.load_state_dict(
                {k[13:]: v for k, v in tensors.items() if k.startswith("reward_model.")})
        if "target_buffer.obs" in tensors:
            self.target_buffer.load(tensors)
        if self.model_rollouts is not None:
            self.model_rollouts.load(tensors)
        if self.inverse is not None:
            self.inverse.load_state_dict({k[8:]: v for k, v in tensors.items()
                                          if k.startswith("inverse.")})
            self._inverse_stats_size = int(tensors["inverse.stats_size"])
        if self.online is not None:  # online episodes restart; the buffer is kept
            self.source.load_online(tensors)
        self.target.restore(meta["target"])
        if self.selection is not None:
            self.selection.restore(meta["selection"])
            if self.selection.start:  # the final policy's rival is the start chosen then
                self.init_state = load_learner_state(self._start_info())
        self.explorer.load_state_tensor(tensors["explore.target"])
        self.discarded_actor = unprefixed(tensors, DISCARDED) or None

    # -- the end of a run ---------------------------------------------------------------------
    def final_summary(self, latest: dict) -> dict:
        """After the last update: online rollouts, final diagnostics, the summary."""
        if self.online is not None:
            self._log_online_rollouts()
        summary = self.summary(latest)
        diagnostics = self._final_dynamics_diagnostics()
        if diagnostics is not None:
            summary["dynamics_diagnostics"] = diagnostics
        if self.model_rollouts is not None:
            summary["model_diagnostics"] = self._final_model_diagnostics()
        return summary

    def _final_model_diagnostics(self) -> dict:
        """model_diagnostics.json: the model's one- and multi-step errors on held-out target
        episodes of the final policy (sampled actions, a fixed seed of their own)."""
        from rc_offline.compensation.diagnostics import DIAG_SEED
        from rc_offline.transfer.model_rollouts import heldout_episodes

        state = torch.get_rng_state()  # the policy's sampled actions: leave no trace
        try:
            torch.manual_seed(DIAG_SEED)
            episodes = heldout_episodes(lambda obs: self.agent.act(obs), self.robot, self.task,
                                        DIAG_SEED, device=self.device)
        finally:
            torch.set_rng_state(state)
        data = self.model_rollouts.diagnostics(episodes)
        self.rundir.write_json("model_diagnostics.json", data)
        return data

    def _log_online_rollouts(self) -> None:
        from rc_offline import __version__
        from rc_offline.cards import card_dict

        meta = {"robot": card_dict(self.source.robot), "task": card_dict(self.source.task),
                "policy": "online-sac (current transfer policy)", "seed": self.seed,
                "rc_offline_version": __version__}
        self.online.write_dataset(self.rundir.path / "source_rollouts", meta)

    def summary(self, latest: dict) -> dict:
        out = summary_fields(
            self, latest, source_world=None if self.source is None else self.source.name,
            refs=self.refs, comp=self.comp, explorer=self.explorer,
            online_steps=0 if self.online is None else self.online.steps)
        if self.init is not None:
            out["init"] = {"learner": str(self.init.path), "source_world": self.init.source_world,
                           "dataset_fingerprint": self.init.config["dataset"]["fingerprint"],
                           "updates": self.init.config.get("updates")}
        if self.selection is not None:
            out["selection"] = self.selection.summary()
            if self.start_candidates:
                out["selection"]["start_learners"] = [
                    str(i.path) for i in (self.init, *self.start_candidates)]
                out["selection"]["start_learner"] = str(self._start_info().path)
        return out


def summary_fields(run: Run, latest: dict, *, source_world: str | None, refs, comp: Compensation,
                   explorer: ThetaController, online_steps: int = 0) -> dict:
    """The summary every run writes about its primary target world; ``latest`` is the last
    metrics row."""
    config = run.config
    return {
        "seed": run.seed, "algorithm": config.algorithm, "baseline": config.baseline,
        "target_world": f"{run.robot.name}/{run.task.name}", "source_world": source_world,
        "target_budget": run.target.target_budget, "target_steps_used": run.target.used,
        "source_online_steps": online_steps,
        "updates": run.updates, "final_return": latest.get("eval_return"),
        "final_score": latest.get("eval_score"), "final_success": latest.get("eval_success"),
        "expert_return": refs.expert, "floor_return": refs.floor,
        "compensation": {"dynamics": comp.dynamics, "task": comp.task,
                         "dynamics_mode": config.compensation if comp.dynamics else None,
                         "notes": comp.notes},
        "exploration": explorer.state_dict(),
        "wall_s": run.wall_s,
    }

