"""Behaviour policies acting on batches of observations.

A policy sees only observations (the shared 10-dim layout of the reacher, or a locomotion
robot's own, ``rc_offline.envs.layout.layout_of``); model-based policies carry their *own*
robot's MuJoCo model, which is what makes an expert built for one robot lose on another:
that loss is the dynamics gap the project closes.

Every family has ``random`` (uniform in [-limit, limit]^act_dim), ``zero`` and
``run:PATH`` / ``run-stochastic:PATH`` (the SAC policy of a trained rc-offline run); the
model-based experts and their mixtures are the reacher's. This layer never reads a run
directory: a command that takes ``run:PATH`` hands down a :data:`RunLoader`
(``rc_offline.transfer.rundir.load_policy``) with the policy name.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np

from rc_offline.cards import (
    AnyRobotCard,
    AnyTaskCard,
    RobotCard,
    TaskCard,
    card_family,
    load_robot,
    load_task,
)
from rc_offline.envs.layout import WorldLayout, layout_of
from rc_offline.envs.mjcf import build_model
from rc_offline.envs.tasks import GOAL, joint_state
from rc_offline.errors import RcOfflineError, suggest


class Policy(Protocol):
    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        """Start an episode in each of ``len(obs)`` worlds."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-limit, limit], shape (N, act_dim) (the reacher: [-1, 1], (N, 2))."""


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def base_angle(q0: np.ndarray, q0_range: tuple[float, float] | None) -> np.ndarray:
    """The base angle as the joint holds it: inside a base stop's range (at most 2 pi wide,
    so an observed cos/sin has one such angle), else wrapped to [-pi, pi)."""
    if q0_range is None:
        return _wrap(q0)
    lo, hi = q0_range
    inside = lo + np.mod(q0 - lo, 2 * np.pi)
    # an angle in the gap past the stop: the nearer end of the range
    past_hi, before_lo = inside - hi, lo + 2 * np.pi - inside
    return np.where(inside <= hi, inside, np.where(past_hi < before_lo, hi, lo))


class RandomPolicy:
    """Uniform actions in [-limit, limit]^act_dim (default: the reacher's 2 in [-1, 1])."""

    def __init__(self, rng: np.random.Generator | None = None, act_dim: int = 2,
                 limit: float = 1.0):
        self.rng = rng or np.random.default_rng(0)
        self.act_dim, self.limit = act_dim, limit

    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        self.rng = rng

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-self.limit, self.limit, size=(len(obs), self.act_dim))


class ZeroPolicy:
    def __init__(self, act_dim: int = 2):
        self.act_dim = act_dim

    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((len(obs), self.act_dim))


RUN_PREFIXES = {"run:": True, "run-stochastic:": False}  # prefix -> deterministic


class Actor(Protocol):
    """A trained policy as :class:`RunPolicy` uses it (``rc_offline.agents.SAC`` is one)."""

    obs_dim: int
    act_dim: int

    def act(self, obs: np.ndarray, deterministic: bool = False) -> Any:
        """Actions in [-1, 1] for a batch of observations."""


# Reads the policy of a run directory; handed down by the commands that parse ``run:PATH``.
RunLoader = Callable[[Path], Actor]


class RunPolicy:
    """The SAC policy of a trained rc-offline run (its ``checkpoint.safetensors``, read by the
    ``load_run`` its caller hands down): the mean action (``deterministic``) or a sample.
    Samples draw from a torch generator state of this policy's own, seeded from the episode
    generator at :meth:`reset`, so a collection stays a function of its seed (and torch's
    global generator is left as it was)."""

    def __init__(self, run: str | Path, load_run: RunLoader, robot: AnyRobotCard,
                 layout: WorldLayout, deterministic: bool = True):
        import torch

        self.run, self.deterministic = Path(run), deterministic
        self.agent = load_run(self.run)
        got = (int(self.agent.obs_dim), int(self.agent.act_dim))
        if got != (layout.obs_dim, layout.act_dim):
            raise RcOfflineError(
                f"run {self.run}: its policy observes {got[0]} numbers and acts with {got[1]}, "
                f"but robot card {robot.name!r} observes {layout.obs_dim} and acts with "
                f"{layout.act_dim}; use a run trained on a {robot.name} world")
        self._torch_state = torch.get_rng_state()

    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        import torch

        if not self.deterministic:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(rng.integers(2**63)))
                self._torch_state = torch.get_rng_state()

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch

        if self.deterministic:
            with torch.inference_mode():
                action = self.agent.act(obs, deterministic=True)
        else:
            with torch.random.fork_rng(devices=[]), torch.inference_mode():
                torch.set_rng_state(self._torch_state)
                action = self.agent.act(obs, deterministic=False)
                self._torch_state = torch.get_rng_state()
        return np.asarray(action)  # SAC acts in [-1, 1] (tanh); rollouts clip to the limits


class ComputedTorque:
    """Inverse dynamics of one robot: torques that produce joint accelerations ``qdd``.

    Uses ``mj_inverse`` on the robot's own compiled model, so armature, damping, link
    inertia and gear all enter exactly as MuJoCo simulates them.
    """

    def __init__(self, robot: RobotCard):
        # the arm's own dynamics: a post in the workspace is not part of the robot, and its
        # contacts would enter mj_inverse as if the arm could push off it
        self.model = build_model(dataclasses.replace(robot, obstacle=None))
        self.data = mujoco.MjData(self.model)
        gear = self.model.actuator_gear[:2, 0]
        # a broken actuator (gear 0) cannot be commanded: its joint gets no torque
        self._inv_gear = np.divide(1.0, gear, out=np.zeros(2), where=gear > 0)
        self.l0 = float(self.model.body_pos[self.model.body("body1").id][0])
        self.l1 = float(self.model.body_pos[self.model.body("fingertip").id][0])
        self.q1_range = tuple(self.model.jnt_range[self.model.joint("joint1").id])
        base = self.model.joint("joint0").id
        self.q0_range = (tuple(self.model.jnt_range[base]) if self.model.jnt_limited[base]
                         else None)

    def joint_error(self, goal: np.ndarray, q: np.ndarray) -> np.ndarray:
        """goal - q per joint, the way the arm can turn: the short way round an unlimited
        base, through the range (never past the stop) for a limited one."""
        err = _wrap(goal - q)
        if self.q0_range is not None:
            err[..., 0] = (base_angle(goal[..., 0], self.q0_range)
                           - base_angle(q[..., 0], self.q0_range))
        return err

    def controls(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        out = np.empty_like(qdd)
        d = self.data
        if self.q0_range is not None:  # the angle the joint holds, or its stop looks violated
            q = np.concatenate([base_angle(q[:, :1], self.q0_range), q[:, 1:]], axis=1)
        for i in range(len(q)):
            d.qpos[:2], d.qvel[:2], d.qacc[:2] = q[i], qd[i], qdd[i]
            d.qvel[2:], d.qacc[2:] = 0.0, 0.0
            mujoco.mj_inverse(self.model, d)
            out[i] = d.qfrc_inverse[:2] * self._inv_gear
        return np.clip(out, -1.0, 1.0)

    def inverse_kinematics(self, point: np.ndarray, q: np.ndarray,
                           elbow: np.ndarray | None = None) -> np.ndarray:
        """Joint angles putting the fingertip at ``point`` (clamped to the reachable annulus),
        choosing the elbow branch closest to the current angles ``q``, or the branch of sign
        ``elbow`` (+1 / -1 per row) where that one is within the elbow's range."""
        l0, l1 = self.l0, self.l1
        dist = np.clip(np.linalg.norm(point, axis=-1), abs(l0 - l1) + 1e-6, l0 + l1 - 1e-6)
        cos_elbow = np.clip((dist**2 - l0**2 - l1**2) / (2 * l0 * l1), -1.0, 1.0)
        heading = np.arctan2(point[:, 1], point[:, 0])
        branches = []
        for sign in (1.0, -1.0):
            q1 = sign * np.arccos(cos_elbow)
            q0 = heading - np.arctan2(l1 * np.sin(q1), l0 + l1 * np.cos(q1))
            branches.append(np.stack([q0, q1], axis=-1))
        lo, hi = self.q1_range
        costs = [np.abs(self.joint_error(b, q)).sum(-1) + 100.0 * ((b[:, 1] < lo) | (b[:, 1] > hi))
                 for b in branches]
        second = costs[1] < costs[0]
        if elbow is not None:  # a fixed branch, unless it lies past the elbow's range
            second = np.where(elbow < 0, costs[1] < 100.0, costs[0] >= 100.0)
        return np.where(second[:, None], branches[1], branches[0])


class ExpertPolicy:
    """Model-based expert: IK to the goal, then computed-torque PD control.

    The PD gains put the closed loop at natural frequency ``omega`` (critically damped);
    saturating torques are clipped, which the damping term tolerates without overshoot.
    """

    def __init__(self, robot: str | RobotCard, omega: float = 25.0, any_branch: bool = False,
                 minus_share: float = 0.5):
        self.ct = ComputedTorque(load_robot(robot))
        self.kp, self.kd = omega**2, 2.0 * omega
        # any_branch: each episode reaches with an elbow branch drawn at random instead of
        # the nearer one, so the data shows both ways of reaching every goal; minus_share is
        # the chance of the minus branch (a demonstrator's habit)
        self.any_branch = any_branch
        self.minus_share = minus_share
        self.elbow: np.ndarray | None = None

    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        if self.any_branch and self.minus_share == 0.5:  # kept apart: same draws as before
            self.elbow = rng.choice([-1.0, 1.0], size=len(obs))
        elif self.any_branch:
            self.elbow = np.where(rng.random(len(obs)) < self.minus_share, -1.0, 1.0)

    def act(self, obs: np.ndarray) -> np.ndarray:
        q, qd = joint_state(obs)
        elbow = self.elbow if self.elbow is not None and len(self.elbow) == len(obs) else None
        q_goal = self.ct.inverse_kinematics(obs[:, GOAL], q, elbow)
        qdd = self.kp * self.ct.joint_error(q_goal, q) - self.kd * qd
        return self.ct.controls(q, qd, qdd)


def forced_branch_experts(robot: str | RobotCard, omega: float) -> tuple[ExpertPolicy,
                                                                         ExpertPolicy]:
    """The expert with its elbow branch forced in every episode: (minus, plus)."""
    return tuple(ExpertPolicy(robot, omega, any_branch=True, minus_share=share)
                 for share in (1.0, 0.0))


class NoisyExpertPolicy:
    """The expert with Gaussian action noise: medium-quality data."""

    def __init__(self, robot: str | RobotCard, noise_std: float = 0.5):
        self.expert = ExpertPolicy(robot)
        self.noise_std = noise_std
        self.rng = np.random.default_rng(0)

    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        self.rng = rng
        self.expert.reset(obs, rng)

    def act(self, obs: np.ndarray) -> np.ndarray:
        noise = self.rng.normal(0.0, self.noise_std, size=(len(obs), 2))
        return np.clip(self.expert.act(obs) + noise, -1.0, 1.0)


class HumanLikePolicy:
    """Human-like reaches: a reaction delay, a minimum-jerk Cartesian path to an imperfect
    endpoint, tracked by computed torque with physiological tremor (8-12 Hz) and noise."""

    def __init__(self, robot: str | RobotCard = "human", omega: float = 20.0,
                 dt: float | None = None):
        card = load_robot(robot)
        self.ct = ComputedTorque(card)
        self.kp, self.kd = omega**2, 2.0 * omega
        self.dt = dt or card.control_dt
        self.rng = np.random.default_rng(0)

    def reset(self, obs: np.ndarray, rng: np.random.Generator) -> None:
        n = len(obs)
        self.rng = rng
        q, _ = joint_state(obs)
        tip = obs[:, 8:10] + obs[:, GOAL]
        self.t = 0
        self.start = tip
        self.end = obs[:, GOAL] + rng.normal(0.0, 0.008, size=(n, 2))  # imperfect endpoint
        self.delay = rng.integers(3, 7, size=n)  # reaction time 60-140 ms
        self.duration = rng.uniform(0.35, 0.6, size=n)
        self.tremor_hz = rng.uniform(8.0, 12.0, size=(n, 1))
        self.tremor_phase = rng.uniform(0, 2 * math.pi, size=(n, 2))
        self.hold = q

    def _min_jerk(self, tau: np.ndarray) -> np.ndarray:
        tau = np.clip(tau, 0.0, 1.0)[:, None]
        return 10 * tau**3 - 15 * tau**4 + 6 * tau**5

    def act(self, obs: np.ndarray) -> np.ndarray:
        q, qd = joint_state(obs)
        elapsed = self.t * self.dt - self.delay * self.dt
        s_now = self._min_jerk(elapsed / self.duration)
        s_next = self._min_jerk((elapsed + self.dt) / self.duration)
        waypoint = self.start + s_now * (self.end - self.start)
        ahead = self.start + s_next * (self.end - self.start)
        q_ref = self.ct.inverse_kinematics(waypoint, q)
        qd_ref = _wrap(self.ct.inverse_kinematics(ahead, q_ref) - q_ref) / self.dt
        waiting = (elapsed < 0)[:, None]
        q_ref = np.where(waiting, self.hold, q_ref)
        qd_ref = np.where(waiting, 0.0, qd_ref)
        qdd = self.kp * _wrap(q_ref - q) + self.kd * (qd_ref - qd)
        u = self.ct.controls(q, qd, qdd)
        time = self.t * self.dt
        tremor = 0.06 * np.sin(2 * math.pi * self.tremor_hz * time + self.tremor_phase)
        self.t += 1
        return np.clip(u + tremor + self.rng.normal(0.0, 0.03, size=u.shape), -1.0, 1.0)


# Elbow-branch habits of the experts: suffix -> share of episodes reaching with the minus
# branch (None: the nearer branch). `-minus-branch` is the data of recipes/dyn-stop.yaml;
# `-minus-branch-80` that of its seed-0 ablations (recipes/ablation-dyn-stop.yaml).
BRANCH_SHARES = {"": None, "-any-branch": 0.5, "-minus-branch": 0.65, "-minus-branch-80": 0.8}


def _branch_mixture(suffix: str) -> dict[str, float]:
    return {f"expert{suffix}": 0.4, f"noisy-expert{suffix}": 0.4, "random": 0.2}


# `mixed` (the default source data, like D4RL's medium-replay): per episode, this share of
# each behaviour policy; `mixed-any-branch` etc.: the same shares with experts of that habit
MIXTURE = _branch_mixture("")
MIXTURES = {f"mixed{suffix}": _branch_mixture(suffix) for suffix in BRANCH_SHARES}
BEHAVIOUR_POLICIES = ("random", "zero", "human-like",
                      *(f"{base}{suffix}" for suffix in BRANCH_SHARES
                        for base in ("expert", "noisy-expert", "mixed")))


def _branch_habit(name: str) -> tuple[str, dict]:
    """``name`` without its branch suffix, and the ExpertPolicy arguments of that habit."""
    for suffix in sorted(BRANCH_SHARES, key=len, reverse=True):
        if suffix and name.endswith(suffix):
            return name.removesuffix(suffix), {"any_branch": True,
                                               "minus_share": BRANCH_SHARES[suffix]}
    return name, {}


# Candidate closed-loop frequencies for the expert; the best on calibration episodes wins,
# because the best speed depends on the task's control-cost weight (Reacher-v5's is 1).
EXPERT_OMEGAS = (6.0, 10.0, 15.0, 25.0, 35.0)
CALIBRATION_SEED = 7_000_000


@functools.cache
def tuned_omega(robot: RobotCard, task: TaskCard) -> float:
    """The expert gain with the best mean return on 16 calibration episodes of the world
    (seeds disjoint from evaluation and collection seeds)."""
    from rc_offline.envs.world import BatchedWorlds

    best, best_return = EXPERT_OMEGAS[0], -np.inf
    for omega in EXPERT_OMEGAS:
        worlds = BatchedWorlds(robot, task, 16)
        obs = worlds.reset(np.arange(CALIBRATION_SEED, CALIBRATION_SEED + 16))
        policy, total = ExpertPolicy(robot, omega=omega), 0.0
        for _ in range(worlds.episode_steps):
            obs, reward, _, _ = worlds.step(policy.act(obs))
            total += float(reward.sum())
        if total > best_return:
            best, best_return = omega, total
    return best


# the behaviour policies of a locomotion robot (the reacher's experts need its arm model)
LOCOMOTION_POLICIES = ("random", "zero", "run:PATH", "run-stochastic:PATH")


def _run_policy(name: str) -> tuple[str, bool] | None:
    """(PATH, deterministic) of a ``run:PATH`` / ``run-stochastic:PATH`` name, else None."""
    for prefix, deterministic in RUN_PREFIXES.items():
        if name.startswith(prefix):
            path = name[len(prefix):]
            if not path:
                raise RcOfflineError(f"policy {name!r}: give the run directory, e.g. "
                                     f"{prefix}runs/NAME")
            return path, deterministic
    return None


def _from_run(name: str, run: tuple[str, bool], load_run: RunLoader | None,
              robot: AnyRobotCard, layout: WorldLayout) -> RunPolicy:
    if load_run is None:
        raise RcOfflineError(f"policy {name!r}: a run's policy is not taken here; name it "
                             "to rc-offline collect or in a recipe's sources")
    return RunPolicy(run[0], load_run, robot, layout, deterministic=run[1])


def make_policy(name: str, robot: str | AnyRobotCard,
                task: str | AnyTaskCard | None = None, *,
                load_run: RunLoader | None = None) -> Policy:
    """A single (non-mixture) behaviour policy by name, built on ``robot``'s own model
    (the expert's gain tuned for ``task``, default ``euclid``). A locomotion robot takes
    :data:`LOCOMOTION_POLICIES`; ``run:PATH`` works for every robot whose layout the run's
    policy was trained on, read by ``load_run``."""
    robot = load_robot(robot)
    run = _run_policy(name)
    if card_family(robot) == "locomotion":
        layout = layout_of(robot, None if task is None else load_task(task))
        if name == "random":
            return RandomPolicy(act_dim=layout.act_dim, limit=layout.action_limit)
        if name == "zero":
            return ZeroPolicy(layout.act_dim)
        if run is not None:
            return _from_run(name, run, load_run, robot, layout)
        known = ", ".join(LOCOMOTION_POLICIES)
        if name in BEHAVIOUR_POLICIES or name in MIXTURES:
            raise RcOfflineError(f"policy {name!r} is a reacher policy (it drives the two-link "
                                 f"arm's model); locomotion robot {robot.name!r} takes {known}")
        raise RcOfflineError(f"unknown policy {name!r} ({suggest(name, ['random', 'zero'])}); "
                             f"locomotion robot {robot.name!r} takes {known}")
    task = load_task("euclid" if task is None else task)
    if run is not None:
        return _from_run(name, run, load_run, robot, layout_of(robot, task))
    base, branch_args = _branch_habit(name)
    if base == "expert":
        return ExpertPolicy(robot, omega=tuned_omega(robot, task), **branch_args)
    if base == "noisy-expert":
        policy = NoisyExpertPolicy(robot)
        policy.expert = ExpertPolicy(robot, omega=tuned_omega(robot, task), **branch_args)
        return policy
    if name == "random":
        return RandomPolicy()
    if name == "zero":
        return ZeroPolicy()
    if name == "human-like":
        return HumanLikePolicy(robot)
    raise RcOfflineError(f"unknown policy {name!r}: {suggest(name, list(BEHAVIOUR_POLICIES))}")
