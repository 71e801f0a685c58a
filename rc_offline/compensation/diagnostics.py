"""Diagnostics of dynamics compensation: is delta_r_dynamics telling the truth?

Two checks a user needs before trusting Δr_dyn:

- **Ground-truth feasibility.** A source transition (s, a, s') is replayed in the *target*
  simulator from s with a; the distance between the target's s' and the recorded one is the
  transition's true dynamics gap. Δr_dyn should rank source transitions by that gap: the
  rank correlation of Δr_dyn with minus the gap is reported, with the histograms of Δr_dyn on
  feasible and infeasible transitions.
- **Held-out calibration.** The classifiers are scored on transitions they never trained on:
  episodes of the final policy (with exploration noise) in the target and in the source
  world. Like evaluation episodes they never enter a buffer and never count against the
  budget. Accuracy and a reliability curve of q_sas(target | s, a, s') are reported.

Classifiers that separate the domains almost perfectly while Δr_dyn no longer ranks
transitions by their gap are *saturated*: the run warns once and says so in its summary.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np
import torch

from rc_offline.cards import RobotCard, TaskCard, card_family
from rc_offline.envs.mjcf import build_model
from rc_offline.envs.policies import base_angle
from rc_offline.envs.tasks import GOAL, joint_state
from rc_offline.envs.world import BatchedWorlds, observe

FEASIBLE_GAP = 0.01  # rad: below this the target reproduces the recorded next state
SATURATED_ACCURACY = 0.98
SATURATED_RANK = 0.2
# the classifiers call a source transition feasible when they put the target's odds of its
# outcome at half the source's or more: exp(delta_r_dynamics) >= 0.5
CALLED_FEASIBLE = math.log(0.5)
DIAG_SEED = 8_000_000  # diagnostic episodes: disjoint from evaluation and collection seeds


def replay_next_obs(robot: RobotCard, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The next observation ``robot``'s world gives from each observed state with its action.
    A locomotion robot: :func:`replay_locomotion`.

    The joint state is recovered from the observation (angles from cos/sin, velocities as
    observed); the goal only moves the goal joints, which do not interact with the arm.
    """
    if card_family(robot) == "locomotion":
        return replay_locomotion(robot, obs, action)
    model = build_model(robot)
    data = mujoco.MjData(model)
    tip, target = model.body("fingertip").id, model.body("target").id
    base = model.joint("joint0").id
    q0_range = tuple(model.jnt_range[base]) if model.jnt_limited[base] else None
    obs, action = np.asarray(obs, np.float64), np.asarray(action, np.float64)
    q, qd = joint_state(obs)
    q[:, 0] = base_angle(q[:, 0], q0_range)
    out = np.empty_like(obs)
    for i in range(len(obs)):
        mujoco.mj_resetData(model, data)
        data.qpos[:2], data.qpos[2:] = q[i], obs[i, GOAL]
        data.qvel[:2] = qd[i]
        data.ctrl[:] = action[i]
        mujoco.mj_step(model, data, nstep=robot.frame_skip)
        out[i] = observe(data, tip, target)
    return out


def replay_locomotion(robot, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """A locomotion world's next observation from each observed state: the observation
    holds qpos without x (and y for Ant) and qvel; the floor is flat and level, so the step
    does not depend on where along it the robot stands, and x = y = 0 is as good as any.
    Hopper and Walker2d observe qvel clipped to +-10 and Ant its contact forces (derived,
    not state): a state beyond the clip replays from the clipped velocity."""
    from rc_offline.base_models import BASE_DYNAMICS
    from rc_offline.envs.locomotion.model import build_locomotion_model
    from rc_offline.envs.locomotion.world import observe as observe_locomotion

    model, dyn = build_locomotion_model(robot), BASE_DYNAMICS[robot.base]
    data = mujoco.MjData(model)
    obs, action = np.asarray(obs, np.float64), np.asarray(action, np.float64)
    nq_seen = model.nq - dyn.skip_qpos
    qpos, qvel = np.zeros((len(obs), model.nq)), np.zeros((len(obs), model.nv))
    contact = np.zeros((len(obs), model.nbody, 6)) if dyn.contact_forces else None
    for i in range(len(obs)):
        mujoco.mj_resetData(model, data)
        data.qpos[dyn.skip_qpos:] = obs[i, :nq_seen]
        data.qvel[:] = obs[i, nq_seen:nq_seen + model.nv]
        data.ctrl[:] = action[i]
        mujoco.mj_step(model, data, nstep=dyn.frame_skip)
        qpos[i], qvel[i] = data.qpos, data.qvel
        if contact is not None:
            mujoco.mj_rnePostConstraint(model, data)
            contact[i] = np.clip(data.cfrc_ext, *dyn.contact_force_range)
    return observe_locomotion(dyn, qpos, qvel, contact)


def dynamics_gap(robot: RobotCard, next_obs: np.ndarray, replayed: np.ndarray) -> np.ndarray:
    """How far two next states lie apart, in rad: the joint-angle difference plus the
    velocity difference as the angle it turns in one control step. A locomotion robot's:
    the observed positions (m and rad) plus the velocities times its control step, alike."""
    if card_family(robot) == "locomotion":
        from rc_offline.base_models import BASE_DYNAMICS
        from rc_offline.envs.locomotion.model import build_locomotion_model

        model, dyn = build_locomotion_model(robot), BASE_DYNAMICS[robot.base]
        n = model.nq - dyn.skip_qpos
        diff = np.asarray(next_obs, np.float64) - np.asarray(replayed, np.float64)
        dt = model.opt.timestep * dyn.frame_skip
        return (np.linalg.norm(diff[:, :n], axis=1)
                + dt * np.linalg.norm(diff[:, n:n + model.nv], axis=1))
    (qa, qda), (qb, qdb) = (joint_state(np.asarray(x, np.float64)) for x in (next_obs, replayed))
    dq = base_angle(qa - qb, None)  # wrapped to [-pi, pi)
    return np.linalg.norm(dq, axis=1) + robot.control_dt * np.linalg.norm(qda - qdb, axis=1)


def feasibility_gap(target_robot: RobotCard, obs: np.ndarray, action: np.ndarray,
                    next_obs: np.ndarray) -> np.ndarray:
    """The ground-truth dynamics gap of each recorded transition under ``target_robot``."""
    return dynamics_gap(target_robot, next_obs, replay_next_obs(target_robot, obs, action))


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho (average ranks for ties); nan when either side is constant."""
    rx, ry = _ranks(np.asarray(x, np.float64)), _ranks(np.asarray(y, np.float64))
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def _ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    return (sums / counts)[inverse]


@dataclass
class FeasibilityCheck:
    """Source transitions with their true gap in the target, ready to score Δr_dyn on."""

    obs: torch.Tensor
    action: torch.Tensor
    next_obs: torch.Tensor
    gap: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        return self.gap < FEASIBLE_GAP

    def rank(self, delta_r: np.ndarray) -> float:
        """How well Δr_dyn ranks these transitions by feasibility (1 = perfectly)."""
        return rank_correlation(delta_r, -self.gap)


def can_replay(robot) -> bool:
    """Whether recorded transitions of this robot's world can be replayed in its simulator
    from the observation alone, which the feasibility diagnostics need: the reacher's
    observation holds its whole joint state, a locomotion one all but the position along
    the floor (:func:`replay_locomotion`)."""
    return card_family(robot) in ("reacher", "locomotion")


def feasibility_check(target_robot: RobotCard, obs: torch.Tensor, action: torch.Tensor,
                      next_obs: torch.Tensor) -> FeasibilityCheck | None:
    """The true gap of each transition under ``target_robot``; None where it cannot replay."""
    if not can_replay(target_robot):
        return None
    gap = feasibility_gap(target_robot, obs.cpu().numpy(), action.cpu().numpy(),
                          next_obs.cpu().numpy())
    return FeasibilityCheck(obs, action, next_obs, gap)


def policy_transitions(act, robot: RobotCard, task: TaskCard, episodes: int = 10,
                       noise_std: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(obs, action, next_obs) of ``episodes`` episodes of ``act`` (deterministic actions plus
    Gaussian noise from a fixed numpy stream, so the learner's random state is untouched)."""
    if card_family(robot) == "locomotion":
        return _locomotion_policy_transitions(act, robot, task, episodes, noise_std)
    worlds = BatchedWorlds(robot, task, episodes)
    obs = worlds.reset(np.arange(DIAG_SEED, DIAG_SEED + episodes))
    rng = np.random.default_rng(DIAG_SEED)
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for _ in range(worlds.episode_steps):
        action = np.clip(act(obs) + rng.normal(0.0, noise_std, (episodes, 2)), -1.0, 1.0)
        next_obs, *_ = worlds.step(action)
        rows.append((obs, action, next_obs))
        obs = next_obs
    return tuple(np.concatenate(part) for part in zip(*rows, strict=True))  # type: ignore[return-value]


def _locomotion_policy_transitions(act, robot, task, episodes: int, noise_std: float,
                                  episode_steps: int = 200) -> tuple:
    """:func:`policy_transitions` on a locomotion robot (the reward plays no part), the
    first ``episode_steps`` steps of each episode, up to its fall."""
    from rc_offline.envs.locomotion import BatchedLocomotionWorlds

    worlds = BatchedLocomotionWorlds(robot, task, episodes, episode_steps)
    obs = worlds.reset(np.arange(DIAG_SEED, DIAG_SEED + episodes))
    low, high = worlds.action_low_high
    rng = np.random.default_rng(DIAG_SEED)
    alive = np.ones(episodes, bool)
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for _ in range(episode_steps):
        noise = rng.normal(0.0, noise_std, (episodes, len(low)))
        action = np.clip(act(obs) + noise, low, high).astype(np.float32)
        next_obs, _, term, _, _ = worlds.step(action)
        rows.append((obs[alive], action[alive], next_obs[alive]))
        alive &= ~term
        if not alive.any():
            break
        obs = next_obs
    return tuple(np.concatenate(part) for part in zip(*rows, strict=True))


@dataclass
class Calibration:
    """Held-out accuracy of both classifiers and q_sas's reliability curve."""

    accuracy_sa: float
    accuracy_sas: float
    ece_sas: float
    bins: list[dict] = field(default_factory=list)  # mean predicted, fraction target, count


def calibration(classifiers, source: tuple, target: tuple, n_bins: int = 10) -> Calibration:
    """Score the classifiers on held-out source and target transitions (equal weight)."""
    with torch.no_grad():
        out_src = classifiers.logits(*source)
        out_tgt = classifiers.logits(*target)
    labels = np.concatenate([np.zeros(len(source[0])), np.ones(len(target[0]))])
    weights = np.concatenate([np.full(len(source[0]), 0.5 / len(source[0])),
                              np.full(len(target[0]), 0.5 / len(target[0]))])
    acc = []
    for k in range(2):
        logits = torch.cat([out_src[k], out_tgt[k]])
        acc.append(float(((logits.argmax(-1).cpu().numpy() == labels) * weights).sum()))
    p = torch.softmax(torch.cat([out_src[1], out_tgt[1]]), -1)[:, 1].cpu().numpy()
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(p, edges) - 1, 0, n_bins - 1)
    bins, ece = [], 0.0
    for b in range(n_bins):
        in_bin = which == b
        if not in_bin.any():
            continue
        w = weights[in_bin].sum()
        predicted = float((p[in_bin] * weights[in_bin]).sum() / w)
        observed = float((labels[in_bin] * weights[in_bin]).sum() / w)
        ece += w * abs(predicted - observed)
        bins.append({"predicted": predicted, "observed": observed, "count": int(in_bin.sum())})
    return Calibration(acc[0], acc[1], float(ece), bins)


@dataclass
class DynamicsDiagnostics:
    """What the run directory's diagnostics.json holds."""

    rank_correlation: float
    feasible_fraction: float
    called_feasible_fraction: float
    delta_r_feasible: list[float]
    delta_r_infeasible: list[float]
    calibration: Calibration
    saturated: bool
    feasible_gap: float = FEASIBLE_GAP

    def summary(self) -> dict:
        """The headline figures, for summary.json and the report."""
        cal = self.calibration
        return {"rank_correlation": _finite(self.rank_correlation),
                "feasible_fraction": self.feasible_fraction,
                "called_feasible_fraction": self.called_feasible_fraction,
                "heldout_accuracy_sa": cal.accuracy_sa, "heldout_accuracy_sas": cal.accuracy_sas,
                "heldout_ece_sas": cal.ece_sas, "saturated": self.saturated,
                "delta_r_feasible_mean": _mean(self.delta_r_feasible),
                "delta_r_infeasible_mean": _mean(self.delta_r_infeasible)}

    def as_dict(self) -> dict:
        out = asdict(self)
        out["rank_correlation"] = _finite(self.rank_correlation)
        return out


def is_saturated(accuracy: float, rank: float) -> bool:
    """Near-perfect separation while Δr_dyn carries no ranking of true gaps."""
    return accuracy >= SATURATED_ACCURACY and not (rank >= SATURATED_RANK)


def saturation_warning(accuracy: float, rank: float) -> str:
    return (f"warning: domain classifiers saturated (accuracy {accuracy:.3f}, rank "
            f"correlation of delta_r_dynamics with the true gap {rank:.2f}): delta_r_dynamics "
            "separates the domains but no longer ranks transitions; consider more "
            "--classifier-noise or --delta-r-clip")


def diagnose(classifiers, check: FeasibilityCheck, heldout_source: tuple,
             heldout_target: tuple, max_hist: int = 2000) -> DynamicsDiagnostics:
    delta = classifiers.delta_r_dynamics(check.obs, check.action, check.next_obs).cpu().numpy()
    rank = check.rank(delta)
    cal = calibration(classifiers, heldout_source, heldout_target)
    feasible = check.feasible
    return DynamicsDiagnostics(
        rank_correlation=rank, feasible_fraction=float(feasible.mean()),
        called_feasible_fraction=float((delta >= CALLED_FEASIBLE).mean()),
        delta_r_feasible=[float(x) for x in delta[feasible][:max_hist]],
        delta_r_infeasible=[float(x) for x in delta[~feasible][:max_hist]],
        calibration=cal, saturated=is_saturated(cal.accuracy_sas, rank))


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None
