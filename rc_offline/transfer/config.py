"""The transfer configuration: one flat dataclass, a docstring per field, every field a flag."""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import typing

from rc_offline.config import from_mapping, spec, to_mapping
from rc_offline.errors import RcOfflineError

DEFAULT_SOURCE = "datasets/arm1-euclid-mixed"


def parse_budget(text: str | int | float) -> int:
    """Target budgets as people write them: ``1k``, ``1000``, ``50k``, ``1e3``, ``2M``."""
    if isinstance(text, bool):
        raise RcOfflineError(f"budget {text!r} is not a number of steps (e.g. 1k, 1000, 1e3)")
    if isinstance(text, int | float):
        value = float(text)
    else:
        match = re.fullmatch(r"\s*([+-]?[0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmM]?)\s*", str(text))
        if not match:
            raise RcOfflineError(
                f"budget {text!r} is not a number of steps; write e.g. 1k, 1000, 50k or 1e3")
        value = float(match.group(1)) * {"": 1, "k": 1e3, "m": 1e6}[match.group(2).lower()]
    if not math.isfinite(value) or value != int(value):
        raise RcOfflineError(f"budget {text!r} must be a whole number of steps")
    if value < 0:
        raise RcOfflineError(f"budget {text!r} must be >= 0 target steps")
    return int(value)


@dataclasses.dataclass
class TransferConfig:
    """Everything a transfer run depends on besides its seed.

    The fields are flags in the titled groups of ``rc-offline transfer --help``
    (:data:`FLAG_GROUPS`, the common flags of each first): **data and source** (the source
    datasets, their cards, online source stepping), **target budget** (the target world, its
    step budget and how the steps are spent), **compensation** (Δr_dyn from classifiers or a
    dynamics model, Δr_task, goal relabelling), **learner** (the algorithm, a pretrained
    start, SAC's updates and regularisers), **evaluation and output** (evaluations,
    checkpoints) and **execution** (device, threads).
    """

    algorithm: str = spec("single (Alg. 1), cotrain (Alg. 2) or multi (Alg. 3)", "single",
                          choices=("single", "cotrain", "multi"))
    baseline: str = spec("none = compensated transfer; target = SAC on the target world only; "
                         "source = trained on source data uncompensated, zero-shot on target",
                         "none", choices=("none", "target", "source"))
    source: list[str] = spec("source dataset paths or repo ids (collected if the default is "
                             "missing)", [DEFAULT_SOURCE])
    source_online: bool = spec("also step the source world freely with the current policy "
                               "(the paper's Algorithm 1; rollouts logged as a LeRobot "
                               "dataset in the run directory)", False)
    source_envs: int = spec("source worlds stepped together in online mode", 8, min=1)
    source_steps_per_update: float = spec("online source transitions per SAC update", 1.0,
                                          min=0.0)
    source_robot: str = spec("robot card (name or YAML path) of a source dataset without "
                             "meta/rc_offline.json; empty: the dataset's own", "")
    source_task: str = spec("task card (name or YAML path) of a source dataset without "
                            "meta/rc_offline.json; empty: the dataset's own", "")
    init: str = spec("a pretrained learner to start from (rc-offline pretrain's folder, or a "
                     "pulled repo id): its actor, critics, temperature and observation "
                     "statistics are loaded and every update is spent on the target side; "
                     "empty: learn the source from scratch", "")
    select_steps: int = spec("do no harm: target steps (of the budget) each candidate policy "
                             "runs, deterministically from the same initial states, in "
                             "episodes of at most this many steps one after another until "
                             "they are spent: the starting policy before "
                             "the first update, the final one after the last; the run ends "
                             "with the better of the two over the episodes both completed "
                             "(0 = off). Needs --init", 0, min=0)
    select_margin: float = spec("do no harm: the starting policy is kept only where its mean "
                                "over the common selection episodes beats the final one's "
                                "by more than this many standard errors of their paired "
                                "differences (0 = by anything, as where the candidates "
                                "have one episode in common: it has no spread)", 0.0,
                                min=0.0)
    start_candidates: list[str] = spec("more pretrained learners (same network shape) whose "
                                       "policies are starting candidates too: before the "
                                       "first update each runs the select_steps episodes "
                                       "after --init's, and the run starts from the one that "
                                       "returned most (a set of starts, as in PEX). Needs "
                                       "--select-steps", [])
    robot: str = spec("target robot card", "arm2")
    task: str = spec("target task card", "manhattan")
    budget: int = spec("target environment steps the learner may take (0 only without "
                       "dynamics compensation: task compensation alone, or the source "
                       "baseline)", 1000, min=0)
    updates: int = spec("SAC gradient updates", 10_000, min=1)
    batch_size: int = spec("transitions per SAC update", 256, min=2)
    target_fraction: float = spec("share of each batch drawn from target transitions (once "
                                  "there are any; 0 = DARC, target data only trains the "
                                  "classifiers). V1, seed 0: 0 -> 91.4, 0.1 -> 91.2, "
                                  "0.25 -> 86.5", 0.1, min=0.0, max=1.0)
    start_updates: int = spec("updates on source data before the first target step", 1000,
                              min=0)
    dynamics_compensation: bool = spec("add delta_r_dynamics (DARC classifiers)", True)
    compensation: str = spec("how dynamics compensation works: classifier (DARC's "
                             "delta_r_dynamics on the source rewards), model (a target "
                             "dynamics model learned from both domains; its short rollouts "
                             "from source and target states join each batch, source "
                             "transitions keep their rewards), both, or inverse (source "
                             "actions relabelled with the target action that reproduces "
                             "their next state: an inverse dynamics model fitted on the "
                             "target steps, for gaps the classifiers cannot rank)",
                             "classifier", choices=("classifier", "model", "both", "inverse"))
    actor_rows: str = spec("batch rows the actor and temperature losses use: all, or source "
                           "(the source data's rows, where BC anchors the actor; target steps "
                           "and model rollouts then train the critics only). ODRL recipes, "
                           "3 seeds: HalfCheetah collapsed 93 -> 55 of 180 evaluations "
                           "(docs/RESULTS.md 'The field's shifts')", "all",
                           choices=("all", "source"))
    model_ensemble: int = spec("model mode: members of the dynamics-model ensemble", 5, min=2)
    model_horizon: int = spec("model mode: steps of each model rollout (MBPO/MOPO: 1-5)", 5,
                              min=1)
    model_fraction: float = spec("model mode: share of each batch drawn from model rollouts "
                                 "(taken from the source share)", 0.25, min=0.0, max=1.0)
    model_penalty: float = spec("model mode: reward penalty per unit of ensemble "
                                "disagreement (MOPO's lambda), disagreement in units of the "
                                "data's per-dimension change", 1.0, min=0.0)
    model_rollout_every: int = spec("model mode: updates between rollout rounds", 250, min=1)
    model_rollout_starts: int = spec("model mode: start states per rollout round, half from "
                                     "the source data, half from the target steps", 500, min=1)
    model_data: str = spec("model mode: what trains the model: both (source and target "
                           "steps, a per-domain action encoder over a shared state trunk) or "
                           "target (the target steps alone)", "both",
                           choices=("both", "target"))
    model_train_every: int = spec("model mode: updates per gradient step of the model (one "
                                  "step took 11 ms on one core: docs/BENCHMARKS.md)", 2, min=1)
    model_warmup: int = spec("model mode: target transitions seen before the first rollout",
                             200, min=1)
    inverse_warmup: int = spec("inverse mode: gradient steps of the inverse dynamics model "
                               "before source actions are relabelled", 500, min=1)
    inverse_max_disagreement: float = spec(
        "inverse mode: a source row keeps its recorded action where the model's members "
        "disagree by more than this (their std, in action units, averaged over dimensions)",
        0.1, min=0.0)
    task_compensation: bool = spec("add delta_r_task = r_tgt - r_src", True)
    w_dynamics: float = spec("weight of delta_r_dynamics", 1.0, min=0.0)
    w_task: float = spec("weight of delta_r_task", 1.0, min=0.0)
    dynamics_temperature: bool = spec("scale delta_r_dynamics by SAC's current alpha: it is "
                                      "a log-likelihood ratio in nats, like the entropy "
                                      "bonus, and DARC's objective r/alpha + delta_r - log pi "
                                      "at temperature alpha is r + alpha (delta_r - log pi). "
                                      "V5a, seed 0, 5000 updates: 87.6 vs 77.5 unscaled",
                                      True)
    goal_relabel: bool = spec("relabel source goals with target-task goals (task transfer)",
                              True)
    relabel_fraction: float = spec("share of source samples relabelled into the target "
                                   "goal region (the rest keep their recorded goal). "
                                   "Rotate, seed 0: V3 1.0 -> 87.1, 0.5 -> 87.5; V5a 1.0 "
                                   "-> 86.2, 0.5 -> 87.6; goal "
                                   "mode before observation scaling: 1.0 -> ~40, 0.5 -> 57.6",
                                   0.5, min=0.0, max=1.0)
    relabel_mode: str = spec("how a source transition gets its target-task goal: goal (only "
                             "the goal moves; the recorded action was for another goal, so "
                             "no BC) or rotate (the whole transition turns about the base "
                             "joint until its goal points into the target region: the "
                             "arm's dynamics do not depend on its base angle, so the action "
                             "stays right and BC applies). Seed 0, 5000 updates: V3 87.5 (success "
                             "0.96) vs goal 80.9 (0.22); V5a 87.6 (0.92) vs 84.6 (0.04)",
                             "rotate",
                             choices=("goal", "rotate"))
    source_rewards: bool = spec("the source data's rewards are used; false = reward-free "
                                "demonstrations: every source reward comes from the reward "
                                "model fitted on the target budget", True)
    target_reward_model: bool = spec("learn r_tgt from budgeted target transitions instead of "
                                     "the target card's formula", False)
    classifier_features: str = spec("classifier inputs: robot (joint state, no goal), "
                                    "invariant (robot state without the base angle, which "
                                    "the dynamics do not depend on) or all. V5a, seed "
                                    "0, 5000 updates: robot 87.6, invariant 83.0",
                                    "robot", choices=("robot", "invariant", "all"))
    classifier_noise: float = spec("std of Gaussian noise on the standardised classifier "
                                   "inputs, training only (DARC's 1.0; measured better than "
                                   "0.1 and 0.3 on V1)", 1.0, min=0.0)
    classifier_every: int = spec("SAC updates per classifier update", 1, min=1)
    classifier_warmup: int = spec("target transitions seen before delta_r_dynamics is used",
                                  200, min=0)
    delta_r_center: bool = spec("subtract the batch mean of delta_r_dynamics (a constant shift "
                                "leaves a fixed-horizon optimum unchanged but biases mixed "
                                "source/target batches towards target-visited states; measured "
                                "better on V1)", True)
    delta_r_clip: float = spec("clip delta_r_dynamics to +-this (0 = off, logged when on)",
                               0.0, min=0.0)
    reward_scale: float = spec("multiply every learning reward by this (SAC's reward scale: "
                               "with per-step rewards ~0.1 the entropy bonus otherwise "
                               "dominates)", 1.0, min=0.0, strict_min=True)
    init_alpha: float = spec("SAC's initial entropy coefficient (learned from there). "
                             "Reacher's rewards are ~0.1 per step, so alpha = 1 lets the "
                             "entropy bonus outweigh them for thousands of updates; V3 "
                             "(rotate), seed 0, 5000 updates: 1.0 -> 74.7, 0.1 -> 87.5, "
                             "0.01 -> 87.2", 0.1, min=0.0, strict_min=True)
    bc_weight: float = spec("behaviour-regularisation weight on fixed-dataset samples whose "
                            "recorded action fits their goal: all of them with rotate "
                            "relabelling, the unrelabelled ones with goal relabelling "
                            "(TD3+BC-style; 0 = off). Default from the "
                            "offline ablation on arm1/euclid, 5000 updates: 0 -> 80.6, "
                            "2.5 -> 98.2 (before observation scaling: 63.5 and 71.9)", 2.5, min=0.0)
    dynamics_oracle: bool = spec("diagnostic, not a method: replace delta_r_dynamics on "
                                 "fixed-dataset samples by -min(gap / 0.01 rad, 5), the true "
                                 "gap of each source transition replayed in the target "
                                 "simulator (tells a misleading estimator from a learner "
                                 "that cannot use a correct signal)", False)
    bc_feasibility: bool = spec("weight each source sample's BC term by min(1, "
                                "exp(delta_r_dynamics)), the classifiers' odds that the target "
                                "robot reproduces the recorded outcome, so BC stops pulling "
                                "towards actions that are infeasible in the target", False)
    awbc_beta: float = spec("advantage-weighted BC on source samples with relabelled goals: "
                            "temperature in units of mean |Q| (0 = off: those samples get "
                            "no behaviour term)", 0.0, min=0.0)
    actor_average: float = spec("Polyak rate of an average of the actor's weights, from "
                                "the start through every update; the run ends with the "
                                "averaged actor, which the do-no-harm rule then weighs "
                                "against the start (0 = the last actor, whose score swings "
                                "between updates with the critics' errors)", 0.0,
                                min=0.0, max=1.0)
    critic_layer_norm: bool = spec("LayerNorm on the critics' hidden layers (no learned "
                                   "scale); a run from --init takes its learner's own "
                                   "architecture instead", False)
    obs_normalization: bool = spec("standardise observations inside actor and critics with "
                                   "the mean and std of the source samples trained on (TD3+BC "
                                   "does the same); the target baseline, with no source, "
                                   "stays plain SAC", True)
    explore_theta: float = spec("compensation-driven exploration theta (0 = plain SAC)", 0.0,
                                min=0.0)
    beta: float = spec("Alg. 2: weight of a direction's own delta_r_dynamics when mixed with "
                       "the reverse direction's sign-flipped estimate every r_co updates: "
                       "r~ = r + beta dr + (1 - beta) dr~", 0.5, min=0.0, max=1.0)
    r_co: int = spec("Alg. 2: updates between mixed-compensation updates", 2, min=1)
    mix_alpha: float = spec("Alg. 3: share of task-compensated (vs dynamics-compensated) "
                            "neighbour samples in each batch", 0.5, min=0.0, max=1.0)
    eval_every: int = spec("updates between evaluations on the target world", 1000, min=1)
    stop_score: float | None = spec("end the run at the first evaluation whose normalised "
                                    "score reaches this, e.g. 33 for a D4RL-style 'medium' "
                                    "source policy (SAC stopped near a third of the expert); "
                                    "null runs every update. One seed per process", None)
    eval_episodes: int = spec("episodes per evaluation (fixed goals and initial states)", 50,
                              min=1)
    checkpoint_every: int = spec("updates between atomic checkpoints (for --resume)", 2000,
                                 min=1)
    device: str = spec("auto, cpu or cuda", "auto", choices=("auto", "cpu", "cuda"))
    threads: int = spec("torch CPU threads (1 is fastest for these small nets on 2 cores)", 1,
                        min=1)

    def validate(self) -> None:
        if not self.source and self.baseline != "target" and not self.source_online:
            raise ValueError("field 'source' is empty; name a dataset or use --baseline target")
        if self.budget == 0 and self.baseline == "target":
            raise ValueError("field 'budget' is 0: --baseline target learns from target steps "
                             "only; give a target budget, e.g. --budget 1k")
        if self.budget == 0 and self.baseline == "none" and self.dynamics_compensation:
            raise ValueError("field 'budget' is 0: the domain classifiers of dynamics "
                             "compensation need target steps; give a budget (e.g. --budget "
                             "1k) or run task compensation alone with "
                             "--no-dynamics-compensation")

        if self.select_steps and not self.init:
            raise ValueError("field 'select_steps': choosing between the starting policy and "
                             "the final one needs a starting policy; give --init LEARNER")
        if self.start_candidates and not self.select_steps:
            raise ValueError("field 'start_candidates': choosing a start needs the selection "
                             "episodes; give --select-steps S")
        runs = 2 + len(self.start_candidates)  # the starts and the final policy
        if self.select_steps and runs * self.select_steps >= self.budget:
            raise ValueError(f"field 'select_steps': {runs} candidates of {self.select_steps} "
                             f"steps leave nothing of the budget of {self.budget} to learn "
                             "from; use fewer, e.g. a quarter of the budget")
        if self.init and self.algorithm != "single":
            raise ValueError("field 'init': a pretrained start is built for Algorithm 1; use "
                             "--algorithm single or drop --init")
        if self.actor_rows != "all" and self.algorithm != "single":
            raise ValueError(f"field 'actor_rows': {self.actor_rows!r} is built for Algorithm "
                             "1; use --algorithm single or --actor-rows all")
        if self.compensation != "classifier" and self.algorithm != "single":
            raise ValueError(f"field 'compensation': {self.compensation!r} is built for "
                             "Algorithm 1; use --algorithm single or --compensation classifier")

    def resolved(self) -> dict:
        return to_mapping(self)

    @classmethod
    def from_dict(cls, data: dict, where: str = "<config>") -> TransferConfig:
        return from_mapping(cls, data, where)


# The titled flag groups of `rc-offline transfer --help`, in order, every field in one, the
# common flags of each group first (tests/test_transfer_basics.py checks the placing). A
# field not placed yet is shown under OTHER_FLAGS rather than refused.
FLAG_GROUPS: dict[str, tuple[str, ...]] = {
    "data and source": ("source", "source_robot", "source_task", "source_rewards",
                        "source_online", "source_envs", "source_steps_per_update"),
    "target budget": ("robot", "task", "budget", "target_fraction", "start_updates",
                      "select_steps", "select_margin", "start_candidates", "explore_theta"),
    "compensation": ("dynamics_compensation", "task_compensation", "compensation",
                     "w_dynamics", "w_task", "dynamics_temperature", "goal_relabel",
                     "relabel_mode", "relabel_fraction", "target_reward_model",
                     "classifier_features", "classifier_noise", "classifier_every",
                     "classifier_warmup", "delta_r_center", "delta_r_clip", "dynamics_oracle",
                     "model_ensemble", "model_horizon", "model_fraction", "model_penalty",
                     "model_rollout_every", "model_rollout_starts", "model_data",
                     "model_train_every", "model_warmup", "inverse_warmup",
                     "inverse_max_disagreement"),
    "learner": ("algorithm", "baseline", "init", "updates", "batch_size", "bc_weight",
                "init_alpha", "reward_scale", "obs_normalization", "actor_rows",
                "bc_feasibility", "awbc_beta", "actor_average", "critic_layer_norm", "beta",
                "r_co", "mix_alpha"),
    "evaluation and output": ("eval_every", "eval_episodes", "stop_score", "checkpoint_every"),
    "execution": ("device", "threads"),
}
OTHER_FLAGS = "other"


def flag_groups() -> dict[str, list[str]]:
    """:data:`FLAG_GROUPS` as TransferConfig has them: each group's fields in order, and the
    fields no group names under :data:`OTHER_FLAGS` (last, only if there are any)."""
    fields = [f.name for f in dataclasses.fields(TransferConfig)]
    groups = {title: [name for name in names if name in fields]
              for title, names in FLAG_GROUPS.items()}
    placed = {name for names in groups.values() for name in names}
    unplaced = [name for name in fields if name not in placed]
    return groups | ({OTHER_FLAGS: unplaced} if unplaced else {})


def add_config_flags(parser: argparse.ArgumentParser) -> dict[str, argparse._ArgumentGroup]:
    """One ``--flag`` per TransferConfig field, with the field's docstring as help, in the
    titled groups of :func:`flag_groups`; returns the groups by title, for the command's
    own flags."""
    hints = typing.get_type_hints(TransferConfig)
    fields = {f.name: f for f in dataclasses.fields(TransferConfig)}
    groups = {}
    for title, names in flag_groups().items():
        groups[title] = parser.add_argument_group(title)
        for name in names:
            _add_flag(groups[title], fields[name], hints[name])
    return groups


def _add_flag(group: argparse._ArgumentGroup, f: dataclasses.Field, hint: typing.Any) -> None:
    flag = "--" + f.name.replace("_", "-")
    doc = f.metadata.get("doc", "")
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if hint is bool:
        group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                           help=f"{doc} (default {default})")
    elif typing.get_origin(hint) is list:
        group.add_argument(flag, nargs="+", default=None, help=f"{doc} (default {default})")
    elif f.name == "budget":
        group.add_argument(flag, type=str, default=None,
                           help=f"{doc}: 1k, 1000, 50k, 1e3 (default {default})")
    else:
        optional = [t for t in typing.get_args(hint) if t is not type(None)]
        kind = {int: int, float: float, str: str}[optional[0] if optional else hint]
        group.add_argument(flag, type=kind, default=None, choices=f.metadata.get("choices"),
                           help=f"{doc} (default {default})")


def config_from_args(args: argparse.Namespace, base: dict | None = None) -> TransferConfig:
    """Flags override ``base`` (a recipe's or checkpoint's settings) which override defaults."""
    data = dict(base or {})
    for f in dataclasses.fields(TransferConfig):
        value = getattr(args, f.name, None)
        if value is not None:
            data[f.name] = parse_budget(value) if f.name == "budget" else value
    if "budget" in data:
        data["budget"] = parse_budget(data["budget"])
    return TransferConfig.from_dict(data, "command line")
