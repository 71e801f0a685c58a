"""Algorithm 3, multiple transfer (Transfer_2): two source worlds teach two target worlds.

The four worlds form a 2x2 grid M_ij = (R_i, T_j): sources M11 = (R1, T1) and M22 = (R2, T2)
are fixed datasets (``config.source[0]`` and ``[1]``); targets M12 = (R1, T2) and
M21 = (R2, T1) are low-resource worlds, each with its own exact budget of ``config.budget``
steps through its own :class:`~rc_offline.transfer.budget.TargetWorld`. Four policies, four
buffers. Every world learns from its own data (true reward) and from its two grid neighbours:

- the neighbour with the same robot and the other task, by *task compensation*
  (Δr_task = r_own_task - r_neighbour_task, goals relabelled to the own task);
- the neighbour with the same task and the other robot, by *dynamics compensation*.

So M12 learns from M11 (task) and M22 (dynamics), M21 from M22 (task) and M11 (dynamics), and
the sources are co-trained on the targets' budgeted transitions the same way (paper lines
19-28). Compensation of the same type is shared: one set of domain classifiers tells R1 from
R2 for both R1<->R2 transfers (Δr_{R2->R1} = -Δr_{R1->R2}: the log-odds form is antisymmetric
in the labels), trained on all R1 data (D11 + D12) against all R2 data (D22 + D21); one task
compensation object serves both T1<->T2 transfers. ``mix_alpha`` mixes the two compensated
estimates of a world's objective: of the neighbour part of each batch a share alpha is
task-compensated and 1 - alpha dynamics-compensated (the SAC loss is a mean over the batch, so
this is alpha * L_task + (1 - alpha) * L_dyn).

The primary target (``config.robot`` / ``config.task``, which must be M12 or M21) fills the
standard metrics columns; every world's evaluation gets its own columns and summary entry.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from rc_offline.agents.sac import Batch, SACConfig
from rc_offline.cards import RobotCard, TaskCard, load_robot, load_task
from rc_offline.envs.evaluation import ActorPolicy, References, evaluate, references
from rc_offline.envs.family import relabels_goals
from rc_offline.envs.layout import layout_of
from rc_offline.envs.tasks import (
    relabel_transitions,
    sample_goals_torch,
    task_reward,
)
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.budget import TargetWorld
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.cotrain import (
    load_one_source,
    refuse_unsupported,
    setting,
)
from rc_offline.transfer.exploration import ThetaController, pad_alpha_scale
from rc_offline.transfer.loop import Run, open_run
from rc_offline.transfer.rundir import RunDirectory
from rc_offline.transfer.seeds import SeedMember, SeedSlot, StepRequests
from rc_offline.transfer.single import (
    Compensation,
    TargetBuffer,
    active_compensation,
    check_same_layout,
    dynamics_weight,
    make_classifiers,
    new_learner,
    observation_stats,
    refuse_non_reacher,
    start_updates,
    summary_fields,
    target_steps_due,
)
from rc_offline.transfer.sources import SourceData

DEFAULT_MIX_ALPHA = 0.5  # share of task-compensated samples in a batch's neighbour part
WORLDS = ("M11", "M12", "M21", "M22")
_FIELDS = ("obs", "action", "reward", "next_obs", "done")


def neighbour_counts(n: int, alpha: float, task_available: bool,
                     dynamics_available: bool) -> tuple[int, int]:
    """(task, dynamics) sample counts of a batch's neighbour part of ``n`` samples."""
    if task_available and dynamics_available:
        n_task = round(alpha * n)
        return n_task, n - n_task
    if task_available:
        return n, 0
    return (0, n) if dynamics_available else (0, 0)


def pool_size(pool: SourceData | TargetBuffer) -> int:
    return len(pool) if isinstance(pool, SourceData) else pool.size


class SharedDynamics:
    """One set of domain classifiers for every R1<->R2 transfer (label 0 = R1, 1 = R2)."""

    def __init__(self, classifiers, robot_1: RobotCard, robot_2: RobotCard):
        self.classifiers, self.robot_1, self.robot_2 = classifiers, robot_1, robot_2

    def delta(self, from_robot: RobotCard, to_robot: RobotCard, obs, act, next_obs):
        """Δr_dyn of transitions of ``from_robot`` used to learn for ``to_robot``."""
        if from_robot == to_robot:
            raise ValueError("dynamics compensation between a robot and itself")
        delta = self.classifiers.delta_r_dynamics(obs, act, next_obs)
        return delta if to_robot == self.robot_2 else -delta


class SharedTaskCompensation:
    """Task compensation for every T1<->T2 transfer: the stored reward of a transition of
    one task is replaced by the other task's reward (card formula, optionally after goal
    relabelling with goals of the other task)."""

    def __init__(self, task_1: TaskCard, task_2: TaskCard, goal_relabel: bool,
                 rotate: bool = False):
        self.task_1, self.task_2, self.goal_relabel = task_1, task_2, goal_relabel
        self.rotate = rotate  # relabel_mode "rotate": turn the transition, not just its goal

    def apply(self, to_task: TaskCard, obs, act, next_obs, reward, generator):
        """(obs, next_obs, Δr_task) of transitions seen as ``to_task`` transitions."""
        if to_task not in (self.task_1, self.task_2):
            raise ValueError(f"task {to_task.name} is not one of this transfer's tasks")
        if self.goal_relabel:
            goals = sample_goals_torch(to_task, obs.shape[0], generator, obs.device)
            obs, next_obs = relabel_transitions(obs, next_obs, goals, self.rotate)
        return obs, next_obs, task_reward(to_task, obs, act, next_obs) - reward


@dataclasses.dataclass
class GridWorld:
    """One cell M_ij of the grid: its learner, its data and (for targets) its budget."""

    name: str
    robot: RobotCard
    task: TaskCard
    agent: SeedMember
    pool: SourceData | TargetBuffer
    refs: References
    explorer: ThetaController
    target: TargetWorld | None = None  # None for the two source (dataset) worlds
    task_neighbour: str = ""  # same robot, other task
    dynamics_neighbour: str = ""  # same task, other robot

    @property
    def is_target(self) -> bool:
        return self.target is not None

    @property
    def world(self) -> str:
        return f"{self.robot.name}/{self.task.name}"


@dataclasses.dataclass(frozen=True)
class Transfer:
    """A directed transfer neighbour -> world and the (shared) compensation it uses."""

    source: str
    target: str
    kind: str  # "task" or "dynamics"
    compensation: SharedDynamics | SharedTaskCompensation


class MultiTransferRun(Run):
    """One Algorithm-3 run, composed of its four grid worlds (learner, data, budget), the
    shared R1<->R2 classifiers and the shared T1<->T2 task compensation."""

    extra_metric_columns = tuple(f"{w.lower()}_{k}" for w in WORLDS for k in
                          ("eval_return", "eval_score", "eval_success", "theta")) + (
        "m12_target_steps", "m21_target_steps")

    def __init__(self, config: TransferConfig, seed: int, rundir: RunDirectory,
                 progress: bool = True, seeds: SeedSlot | None = None):
        refuse_unsupported(config, "multi")
        if len(config.source) != 2:
            raise RcOfflineError("--algorithm multi takes two source datasets: M11 = (R1, T1) "
                                 "and M22 = (R2, T2)")
        if config.target_reward_model:
            raise RcOfflineError("--algorithm multi: --target-reward-model is not supported "
                                 "(both tasks' rewards come from their cards)")
        self.mix_alpha = float(setting(config, "mix_alpha", DEFAULT_MIX_ALPHA))
        if not 0.0 <= self.mix_alpha <= 1.0:
            raise RcOfflineError(f"multi: mix_alpha must be in [0, 1], got {self.mix_alpha}")
        self.ctx = open_run(config, seed, rundir, progress, seeds)
        self.robot, self.task = load_robot(config.robot), load_task(config.task)
        self.layout = layout_of(self.robot, self.task)
        refuse_non_reacher(config, self.layout, self.robot)
        d11 = load_one_source(config, config.source[0], self.device)
        check_same_layout(d11, self.layout, self.robot)
        # the primary target's world, budget, buffer and learner; every learner scales its
        # observations with M11's statistics (goals relabelled as for the primary target)
        self.target = TargetWorld(self.robot, self.task, config.budget, seed)
        self.target_buffer = TargetBuffer(max(config.budget, 1), self.layout, self.device)
        sac_config = SACConfig(batch_size=config.batch_size, bc_weight=config.bc_weight,
                               init_alpha=config.init_alpha,
                               critic_layer_norm=config.critic_layer_norm)
        relabels = (active_compensation(config, d11).task and config.goal_relabel
                    and relabels_goals(self.task))
        stats = observation_stats(self.ctx, d11, self.task if relabels else None)
        self.agent = new_learner(self.ctx, self.layout, sac_config, stats)
        self.updates, self.wall_s = 0, 0.0
        self.start_updates = start_updates(config)
        self._build_grid(d11, sac_config, stats)
        self.world_metrics: dict[str, dict[str, torch.Tensor]] = {}

    def _build_grid(self, d11: SourceData, sac_config: SACConfig,
                    stats: tuple[torch.Tensor, torch.Tensor] | None) -> None:
        """The four worlds, their neighbours and the shared compensation of each transfer."""
        config, seed = self.config, self.seed
        d22 = load_one_source(config, config.source[1], self.device)
        r1, t1, r2, t2 = d11.robot, d11.task, d22.robot, d22.task
        if r1 == r2 or t1 == t2:
            raise RcOfflineError(f"--algorithm multi: the two sources {d11.name} and {d22.name} "
                                 "must differ in both robot and task")
        cells = {"M12": (r1, t2), "M21": (r2, t1)}
        primary = [n for n, (r, t) in cells.items() if (r, t) == (self.robot, self.task)]
        if not primary:
            raise RcOfflineError(
                f"--algorithm multi: the target {self.robot.name}/{self.task.name} must be "
                f"{r1.name}/{t2.name} (M12) or {r2.name}/{t1.name} (M21)")
        self.primary = primary[0]
        self.comp = Compensation(True, True, ["multi: shared R1<->R2 classifiers, shared "
                                              "T1<->T2 task compensation"])
        self.dynamics = SharedDynamics(make_classifiers(self.ctx, self.layout, d11), r1, r2)
        self.task_comp = SharedTaskCompensation(t1, t2, config.goal_relabel,
                                                config.relabel_mode == "rotate")
        secondary = "M21" if self.primary == "M12" else "M12"
        sec_robot, sec_task = cells[secondary]
        sec_seed = int(np.random.SeedSequence([seed, 21]).generate_state(1)[0])

        def cell(name, robot, task, agent, pool, target=None) -> GridWorld:
            return GridWorld(name, robot, task, agent, pool,
                             references(robot, task, config.eval_episodes),
                             ThetaController(config.explore_theta), target)

        def new_agent() -> SeedMember:
            return new_learner(self.ctx, self.layout, sac_config, stats)

        self.worlds: dict[str, GridWorld] = {
            "M11": cell("M11", r1, t1, new_agent(), d11),
            "M22": cell("M22", r2, t2, new_agent(), d22),
            self.primary: cell(self.primary, self.robot, self.task, self.agent,
                               self.target_buffer, self.target),
            secondary: cell(secondary, sec_robot, sec_task, new_agent(),
                            TargetBuffer(max(config.budget, 1), self.layout, self.device),
                            TargetWorld(sec_robot, sec_task, config.budget, sec_seed)),
        }
        self.transfers: dict[tuple[str, str], Transfer] = {}
        for name, w in self.worlds.items():
            i, j = name[1], name[2]
            other = {"1": "2", "2": "1"}
            w.task_neighbour, w.dynamics_neighbour = f"M{i}{other[j]}", f"M{other[i]}{j}"
            self.transfers[(w.task_neighbour, name)] = Transfer(
                w.task_neighbour, name, "task", self.task_comp)
            self.transfers[(w.dynamics_neighbour, name)] = Transfer(
                w.dynamics_neighbour, name, "dynamics", self.dynamics)

    # -- target steps and the shared classifiers --------------------------------------------
    def _take_world_step(self, world: GridWorld) -> None:
        if world.target.obs is None:
            world.target._reset()
        action = world.agent.act(world.target.obs, deterministic=False)
        obs, next_obs, reward, done, _ = world.target.step(action)
        world.pool.add(obs, action, reward, next_obs, done)
        self.dynamics.classifiers.observe_target(1)

    def _robot_sample(self, dataset: GridWorld, buffer: GridWorld, n: int):
        """n transitions of one robot: half from its dataset, half from its target buffer."""
        n_buf = n // 2 if buffer.pool.size else 0
        parts = []
        for w, k in ((dataset, n - n_buf), (buffer, n_buf)):
            if k:
                idx = w.pool.indices(k, self.generator)
                parts.append([w.pool.obs[idx], w.pool.action[idx], w.pool.next_obs[idx]])
        return [torch.cat(cols) for cols in zip(*parts, strict=True)]

    def _update_dynamics(self) -> StepRequests:
        """The shared classifiers' step (R1 against R2): a request to their stack."""
        if self.updates % self.config.classifier_every:
            return {}
        half = self.config.batch_size // 2
        w = self.worlds
        r1 = self._robot_sample(w["M11"], w["M12"], half)
        r2 = self._robot_sample(w["M22"], w["M21"], half)
        out = yield self.dynamics.classifiers, (*r1, *r2)
        return {"classifier_loss": out["loss"], "acc_sa": out["acc_sa"], "acc_sas": out["acc_sas"]}

    # -- one world's batch --------------------------------------------------------------------
    def _part(self, pool, n: int) -> dict[str, torch.Tensor]:
        idx = pool.indices(n, self.generator)
        part = {k: getattr(pool, k)[idx] for k in _FIELDS}
        part["bc_mask"] = torch.full((n,), float(isinstance(pool, SourceData)),
                                     device=self.device)
        return part

    def _world_batch(self, world: GridWorld) -> tuple[Batch, dict[str, torch.Tensor]]:
        cfg, size = self.config, self.config.batch_size
        task_nb, dyn_nb = self.worlds[world.task_neighbour], self.worlds[world.dynamics_neighbour]
        task_ok, dyn_ok = pool_size(task_nb.pool) > 0, pool_size(dyn_nb.pool) > 0
        if world.is_target:  # own (budgeted) data is the small share
            n_own = round(size * cfg.target_fraction) if pool_size(world.pool) else 0
        else:  # a source's neighbours are the targets' budgeted transitions
            n_own = size - (round(size * cfg.target_fraction) if task_ok or dyn_ok else 0)
        n_task, n_dyn = neighbour_counts(size - n_own, self.mix_alpha, task_ok, dyn_ok)
        n_own = size - n_task - n_dyn
        parts, stats = [], {}
        if n_dyn:  # first: its Δr drives the per-sample temperature
            part = self._part(dyn_nb.pool, n_dyn)
            if self.dynamics.classifiers.warmed_up:
                delta = self.dynamics.delta(dyn_nb.robot, world.robot, part["obs"],
                                            part["action"], part["next_obs"])
                part["reward"] = part["reward"] + dynamics_weight(cfg, world.agent) * delta
                part["delta"] = delta
                stats["delta_r_dynamics"] = delta.mean()
            parts.append(part)
        if n_task:
            part = self._part(task_nb.pool, n_task)
            part["obs"], part["next_obs"], delta = self.task_comp.apply(
                world.task, part["obs"], part["action"], part["next_obs"], part["reward"],
                self.generator)
            part["reward"] = part["reward"] + cfg.w_task * delta
            if self.task_comp.goal_relabel and not self.task_comp.rotate:
                part["bc_mask"] = torch.zeros_like(part["bc_mask"])  # actions were for other goals
            stats["delta_r_task"] = delta.mean()
            parts.append(part)
        if n_own:
            parts.append(self._part(world.pool, n_own))
        keys = (*_FIELDS, "bc_mask")
        cat = {k: torch.cat([p[k] for p in parts]) for k in keys}
        scale = None
        if "delta" in parts[0]:
            scale = pad_alpha_scale(world.explorer.alpha_scale(parts[0]["delta"]), size)
        return Batch(alpha_scale=scale, **cat), stats

    # -- one iteration of Algorithm 3 ---------------------------------------------------------
    def step_requests(self) -> StepRequests:
        for name in ("M12", "M21"):
            target = self.worlds[name].target
            for _ in range(target_steps_due(target, self.updates, self.start_updates,
                                            self.config.updates)):
                self._take_world_step(self.worlds[name])
        metrics = dict((yield from self._update_dynamics()))
        for name, world in self.worlds.items():
            batch, stats = self._world_batch(world)
            learned = yield world.agent, batch
            self.world_metrics[name] = {**learned, **stats}
        metrics.update(self.world_metrics[self.primary])
        self.updates += 1
        return metrics

    # -- evaluation, checkpoints, summary -----------------------------------------------------
    def evaluate(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, w in self.worlds.items():
            res = evaluate(ActorPolicy(w.agent.act), w.robot, w.task, self.config.eval_episodes)
            p = name.lower()
            out.update({f"{p}_eval_return": res.mean_return,
                        f"{p}_eval_score": w.refs.score(res.mean_return),
                        f"{p}_eval_success": res.success_rate,
                        f"{p}_theta": w.explorer.observe(res.mean_return)})
            if name == self.primary:
                out.update({"eval_return": res.mean_return,
                            "eval_score": w.refs.score(res.mean_return),
                            "eval_success": res.success_rate,
                            "eval_final_distance": res.final_distance})
        out.update({f"{n.lower()}_target_steps": self.worlds[n].target.used
                    for n in ("M12", "M21")})
        return out

    def checkpoint_tensors(self) -> dict[str, torch.Tensor]:
        out = {f"agent.{k}": v for k, v in self.agent.state_dict().items()}  # the primary's
        out.update(self.target_buffer.tensors())
        out.update({f"dynamics.{k}": v for k, v in self.dynamics.classifiers.state_dict().items()})
        for name, w in self.worlds.items():
            out[f"world.{name}.explore"] = w.explorer.state_tensor()
            if name == self.primary:
                continue
            out.update({f"world.{name}.agent.{k}": v for k, v in w.agent.state_dict().items()})
            if w.is_target:
                out.update({f"world.{name}.{k}": v for k, v in w.pool.tensors().items()})
                state = json.dumps(w.target.state()).encode()  # JSON, as bytes: no pickle
                out[f"world.{name}.target_state"] = torch.tensor(list(state), dtype=torch.uint8)
        return out

    def checkpoint_meta(self) -> dict:
        return {"target": self.target.state(), "agent": self.agent.hparams()}

    def load_checkpoint(self, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        def sub(prefix: str) -> dict[str, torch.Tensor]:
            return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}

        self.agent.load_state_dict(sub("agent."))
        if "target_buffer.obs" in tensors:
            self.target_buffer.load(tensors)
        self.target.restore(meta["target"])
        self.dynamics.classifiers.load_state_dict(sub("dynamics."))
        for name, w in self.worlds.items():
            w.explorer.load_state_tensor(tensors[f"world.{name}.explore"])
            if name == self.primary:
                continue
            w.agent.load_state_dict(sub(f"world.{name}.agent."))
            if w.is_target:
                buffer = sub(f"world.{name}.")
                if "target_buffer.obs" in buffer:
                    w.pool.load(buffer)
                state = bytes(tensors[f"world.{name}.target_state"].tolist()).decode()
                w.target.restore(json.loads(state))

    def final_summary(self, latest: dict) -> dict:
        primary = self.worlds[self.primary]
        out = summary_fields(self, latest, source_world=None, refs=primary.refs,
                             comp=self.comp, explorer=primary.explorer)

        def entry(name: str) -> dict:
            w, p = self.worlds[name], name.lower()
            e = {"world": w.world, "final_return": latest.get(f"{p}_eval_return"),
                 "final_score": latest.get(f"{p}_eval_score"),
                 "final_success": latest.get(f"{p}_eval_success"),
                 "expert_return": w.refs.expert, "floor_return": w.refs.floor,
                 "learns_from": {"task": w.task_neighbour, "dynamics": w.dynamics_neighbour},
                 "exploration": w.explorer.state_dict()}
            if w.is_target:
                e.update({"target_budget": w.target.target_budget,
                          "target_steps_used": w.target.used})
            return e

        out.update({"primary_target": self.primary, "mix_alpha": self.mix_alpha,
                    "source_world": f"{self.worlds['M11'].world} + {self.worlds['M22'].world}",
                    "targets": {n: entry(n) for n in ("M12", "M21")},
                    "sources": {n: entry(n) for n in ("M11", "M22")}})
        return out


__all__ = ["MultiTransferRun", "SharedDynamics", "SharedTaskCompensation", "neighbour_counts"]
