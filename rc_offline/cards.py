"""Robot cards (dynamics) and task cards (reward and goals), loaded from ``cards/``."""

from __future__ import annotations

import dataclasses
import math
import os
from functools import cache
from pathlib import Path
from typing import Any

from rc_offline.base_models import BASE_MODELS
from rc_offline.config import from_mapping, read_yaml, spec, to_mapping
from rc_offline.errors import RcOfflineError, suggest

CARDS_DIR = Path(os.environ.get("RC_OFFLINE_CARDS", Path(__file__).resolve().parents[1] / "cards"))


@dataclasses.dataclass(frozen=True)
class RobotCard:
    """A planar two-link arm; the MJCF of its world is generated from these fields."""

    name: str = spec("card name, e.g. arm1")
    description: str = spec("one line on what this robot is")
    link_lengths: tuple[float, float] = spec("lengths of link0 and link1 in m", min=0.01,
                                             max=1.0, length=2)
    fingertip_offset: float = spec("fingertip distance beyond the end of link1 in m", min=0.0)
    link_radius: float = spec("capsule radius of both links in m", min=0.001, strict_min=True)
    density: float = spec("density of link and fingertip geoms in kg/m^3", min=0.0,
                          strict_min=True)
    armature: float = spec("joint armature (rotor inertia) in kg m^2", min=0.0)
    damping: float = spec("joint damping in N m s/rad", min=0.0)
    gear: float = spec("motor gear: torque in N m at |action| = 1", min=0.0, strict_min=True)
    joint_range: tuple[float, float] = spec("range of the elbow joint (joint1) in rad", length=2)
    timestep: float = spec("MuJoCo timestep in s", 0.01, min=0.0, strict_min=True)
    frame_skip: int = spec("physics steps per environment step", 2, min=1)
    integrator: str = spec("MuJoCo integrator", "RK4", choices=("RK4", "Euler", "implicit",
                                                                 "implicitfast"))
    actuator_gains: tuple[float, float] = spec(
        "per-joint multiplier on gear (base, elbow): a weak motor < 1; 0 = a broken actuator "
        "whose joint stays passive (free to swing, only damping), as in DARC's broken reacher",
        (1.0, 1.0), min=0.0, length=2)
    base_range: tuple[float, float] | None = spec(
        "range of the base joint (joint0) in rad, a stop the upper link cannot pass (a wall or "
        "a cable behind the arm); at most 2 pi wide, so cos/sin of the angle still tell where "
        "the arm is; null = unlimited, as in Reacher-v5", None, length=2)
    joint_friction: float = spec("dry (Coulomb) friction of both joints in N m, MuJoCo's "
                                 "frictionloss: a worn gearbox whose stiction eats small "
                                 "torques (0 = none)", 0.0, min=0.0)
    payload_mass: float = spec("point-like mass held at the fingertip in kg (0 = none); a "
                               "link of arm1 weighs about 0.036 kg", 0.0, min=0.0)
    obstacle: tuple[float, float, float] | None = spec(
        "[x, y, radius] in m of a fixed post in the workspace that the links and the fingertip "
        "collide with (a fixture across the arm's direct path, DARC's obstacle setting); "
        "null = none", None, length=3)

    def validate(self) -> None:
        lo, hi = self.joint_range
        if not lo < hi:
            raise ValueError(f"field 'joint_range' must be increasing, got {[lo, hi]}")
        if self.base_range is not None:
            lo, hi = self.base_range
            if not 0 < hi - lo <= 2 * math.pi:
                raise ValueError("field 'base_range' must be increasing and at most 2 pi wide, "
                                 f"got {[lo, hi]}")
        if self.obstacle is not None:
            self._validate_obstacle()
        if not any(self.actuator_gains):
            raise ValueError("field 'actuator_gains' must leave at least one actuator working, "
                             f"got {list(self.actuator_gains)}")

    def _validate_obstacle(self) -> None:
        x, y, radius = self.obstacle
        if radius <= 0:
            raise ValueError(f"field 'obstacle' needs a radius > 0, got {radius}")
        clearance = radius + self.link_radius
        # the arm starts stretched along +x (within 0.1 rad); a post there would start inside it
        along = min(max(x, 0.0), self.reach)
        if math.hypot(x - along, y) < clearance + math.sin(0.1) * along:
            raise ValueError(f"field 'obstacle' {[x, y, radius]} overlaps the arm's start pose "
                             "along +x; move the post off the x axis")
        if math.hypot(x, y) - radius >= self.reach + self.link_radius:
            raise ValueError(f"field 'obstacle' {[x, y, radius]} lies beyond the arm's reach "
                             f"({self.reach:g} m) and could never touch it")

    @property
    def reach(self) -> float:
        """Distance from the base to the fingertip with the arm stretched out."""
        return self.link_lengths[0] + self.link_lengths[1] + self.fingertip_offset

    @property
    def control_dt(self) -> float:
        return self.timestep * self.frame_skip

    @property
    def joint_gears(self) -> tuple[float, float]:
        """Torque in N m at |action| = 1 of each joint's motor (0 for a broken one)."""
        return (self.gear * self.actuator_gains[0], self.gear * self.actuator_gains[1])

    @property
    def fully_actuated(self) -> bool:
        return all(self.actuator_gains)


@dataclasses.dataclass(frozen=True)
class GoalRegion:
    """Goals drawn uniformly in area from an annulus sector centred on the arm's base."""

    r_min: float = spec("inner radius in m", min=0.0)
    r_max: float = spec("outer radius in m", min=0.0, strict_min=True)
    angle_min_deg: float = spec("sector start, degrees from +x", -180.0)
    angle_max_deg: float = spec("sector end, degrees from +x", 180.0)
    sampler: str = spec("'sector' (uniform in area) or 'gymnasium-disc' (Reacher-v5's "
                        "rejection sampler over [-r_max, r_max]^2)", "sector",
                        choices=("sector", "gymnasium-disc"))

    def validate(self) -> None:
        if not self.r_min < self.r_max:
            raise ValueError(f"goals: r_min ({self.r_min}) must be < r_max ({self.r_max})")
        if not self.angle_min_deg < self.angle_max_deg:
            raise ValueError("goals: angle_min_deg must be < angle_max_deg")


@dataclasses.dataclass(frozen=True)
class TaskCard:
    """A reaching task: reward metric, control cost and goal distribution."""

    name: str = spec("card name, e.g. euclid")
    description: str = spec("one line on what this task is")
    metric: str = spec("distance metric of the reward", choices=("euclid", "manhattan"))
    control_weight: float = spec("c in -dist - c * ||a||^2", min=0.0)
    goals: GoalRegion = spec("goal region")
    distance_weight: float = spec("weight of the distance term", 1.0, min=0.0)
    reward_from: str = spec("'state': distance before the step (Gymnasium Reacher-v5); "
                            "'next_state': distance after it", "next_state",
                            choices=("state", "next_state"))
    success_threshold: float = spec("final distance (task metric) counted as success, m", 0.02,
                                    min=0.0, strict_min=True)


# -- Gymnasium MuJoCo locomotion robots and their tasks ----------------------------------------
# (the bases a card may name and their XML: rc_offline.base_models.BASE_MODELS)
# Gymnasium 1.x v5 reward weights of each base (the constructor defaults of
# gymnasium/envs/mujoco/*_v5.py): what a locomotion task card leaves unset comes from here.
V5_REWARD_WEIGHTS: dict[str, dict[str, float]] = {
    "HalfCheetah-v5": {"forward_reward_weight": 1.0, "ctrl_cost_weight": 0.1,
                       "healthy_reward": 0.0, "contact_cost_weight": 0.0},
    "Hopper-v5": {"forward_reward_weight": 1.0, "ctrl_cost_weight": 1e-3,
                  "healthy_reward": 1.0, "contact_cost_weight": 0.0},
    "Walker2d-v5": {"forward_reward_weight": 1.0, "ctrl_cost_weight": 1e-3,
                    "healthy_reward": 1.0, "contact_cost_weight": 0.0},
    "Ant-v5": {"forward_reward_weight": 1.0, "ctrl_cost_weight": 0.5,
               "healthy_reward": 1.0, "contact_cost_weight": 5e-4},
}


class FrozenMapping(dict):
    """A read-only dict that hashes: the name -> factor fields of a base-model card, so the
    frozen card stays hashable (cards are keys of cached look-ups, e.g. evaluation's
    references) and still reads, compares, pickles and serialises as a plain mapping."""

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(sorted(self.items())))

    def __reduce__(self):
        return (FrozenMapping, (dict(self),))

    def _read_only(self, *args, **kwargs):
        raise TypeError("a card's mappings are read-only; build a new card instead")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _read_only  # type: ignore[assignment]
    __ior__ = _read_only  # type: ignore[assignment]


def _frozen(value: Any) -> Any:
    """A YAML mapping as a :class:`FrozenMapping` (lists in it as tuples); anything else as
    is, for :meth:`BaseModelCard.validate` to refuse with a one-line message."""
    if not isinstance(value, dict):
        return value
    return FrozenMapping({k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})


def _positive_factor(field: str, key: str, value: Any, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"field {field!r}: {key!r} must be a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        op = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"field {field!r}: {key!r} must be {op}, got {value!r}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class BaseModelCard:
    """A Gymnasium MuJoCo v5 locomotion robot, optionally shifted the ways ODRL shifts them.

    The model is the XML that ships inside the installed gymnasium package (never a copy),
    loaded with ``mujoco.MjSpec.from_file`` and edited in the spec before compiling
    (:func:`rc_offline.envs.locomotion.build_locomotion_model`). With every field at its
    default the compiled model is bit for bit Gymnasium's, so the world steps exactly like
    ``gymnasium.make(base)``. Shifts, matched against ODRL (OffDynamicsRL/off-dynamics-rl,
    commit 34bba73, envs/mujoco/assets/):

    - ``gravity_scale``: the gravity vector (``*_gravity_0.5.xml``: -9.81 -> -4.905).
    - ``friction_scale``: all three friction coefficients of every geom, the floor included
      unless ``friction_floor`` is false. ``halfcheetah_friction_0.5.xml`` halves the default
      geom class, which every geom of the cheetah (floor too) inherits; ``hopper_friction_
      0.5.xml`` halves the sliding friction of the four body geoms only (the floor keeps
      MuJoCo's 1.0): the hopper cards set ``friction_floor: false``. Hopper's contacts are
      condim 3, so the torsional/rolling coefficients this also scales play no part.
    - ``joint_range_scale``: a joint's range about 0 (``*_kinematic_*_medium.xml``: x 0.5).
    - ``geom_size_scale``: body -> factor, or [length, radius] factors, on that body's
      limb geoms (see :func:`rc_offline.envs.locomotion.model.scale_body` for the rule,
      which reproduces ``hopper_morph_foot_*``, ``hopper_morph_torso_*`` and
      ``halfcheetah_morph_torso_*``; ``halfcheetah_morph_thigh_*`` redraw the legs by hand
      and are not a scaling).
    - ``actuator_gains``: actuator -> factor on its gear (0 = a broken motor, as in DARC).
      Unnamed actuators (Hopper, Walker2d, Ant) go by the joint they drive.
    - ``mass_scale``: every body's mass and inertia (the density of every geom, and the
      cheetah's ``settotalmass``); not an ODRL shift.
    """

    name: str = spec("card name, e.g. halfcheetah-gravity-0.5")
    description: str = spec("one line on what this robot is, and the ODRL file it matches")
    base: str = spec("Gymnasium MuJoCo v5 model the robot is built from",
                     choices=tuple(BASE_MODELS))
    gravity_scale: float = spec("factor on the gravity vector (ODRL gravity shift)", 1.0,
                                min=0.0, strict_min=True)
    friction_scale: float = spec("factor on every geom's friction coefficients (ODRL "
                                 "friction shift)", 1.0, min=0.0, strict_min=True)
    friction_floor: bool = spec("whether friction_scale also scales the floor (the geoms of "
                                "the world body): true as in ODRL's HalfCheetah, false as in "
                                "its Hopper", True)
    joint_range_scale: dict[str, float] = spec(
        "joint name -> factor > 0 on its range about 0 (ODRL kinematic shift); the range "
        "must still hold every start pose the unshifted one allows", {})
    geom_size_scale: dict[str, float | tuple[float, float]] = spec(
        "body name -> factor, or [length, radius] factors, on the body's limb geoms (ODRL "
        "morphology shift); unnamed bodies (Ant's lower legs) go by their joint's name", {})
    actuator_gains: dict[str, float] = spec(
        "actuator name -> factor >= 0 on its gear (0 = broken motor, as in DARC); unnamed "
        "actuators go by the joint they drive", {})
    mass_scale: float = spec("factor on every body's mass and inertia", 1.0, min=0.0,
                             strict_min=True)

    def __post_init__(self) -> None:
        for field in ("joint_range_scale", "geom_size_scale", "actuator_gains"):
            object.__setattr__(self, field, _frozen(getattr(self, field)))

    def validate(self) -> None:
        for field in ("joint_range_scale", "geom_size_scale", "actuator_gains"):
            if not isinstance(getattr(self, field), dict):
                raise ValueError(f"field {field!r} must be a mapping of names to factors, "
                                 f"got {getattr(self, field)!r}")
        for key, value in self.joint_range_scale.items():
            _positive_factor("joint_range_scale", key, value)
        for key, value in self.actuator_gains.items():
            _positive_factor("actuator_gains", key, value, allow_zero=True)
        for key, value in self.geom_size_scale.items():
            for part in (value if isinstance(value, tuple) else (value,)):
                _positive_factor("geom_size_scale", key, part)
            if isinstance(value, tuple) and len(value) != 2:
                raise ValueError(f"field 'geom_size_scale': {key!r} must be one factor or "
                                 f"[length, radius], got {list(value)}")
        from rc_offline.base_models.mjspec import check_card  # MuJoCo, on demand

        check_card(self)  # names, start poses, limbs: against the base model's XML


@dataclasses.dataclass(frozen=True)
class LocomotionTaskCard:
    """A locomotion reward on one base (``base``): ``forward`` is that base's Gymnasium v5
    reward exactly; ``backward`` and ``target_speed`` change only the progress term.

    Tasks name their base because the v5 rewards differ per base (healthy reward, control
    and contact weights); every weight left unset (null) is the base's v5 default
    (:data:`V5_REWARD_WEIGHTS`), filled in when the card is built so a stored card is
    self-contained. With v = x velocity of the step (m/s), ``h`` = 1 if healthy else 0:

    - forward: ``w_f v + w_h h - w_c ||a||^2 - w_k contact``  (Gymnasium v5)
    - backward: ``-w_f v + w_h h - ...``  (running backward, the cheetah-backward of meta-RL)
    - target_speed: ``-w_f |v - v*| + w_h h - ...``  (0 at the target speed, falling off
      linearly on both sides, so neither standing still nor sprinting pays)

    Gymnasium 1.x gives the healthy reward only on healthy steps (``is_healthy * w_h``,
    also under ``terminate_when_unhealthy``), and so does this.
    """

    name: str = spec("card name, e.g. hopper-forward")
    description: str = spec("one line on what this task is")
    base: str = spec("the Gymnasium v5 base this task is for", choices=tuple(BASE_MODELS))
    reward: str = spec("progress term", choices=("forward", "backward", "target_speed"))
    target_speed: float | None = spec("v* in m/s of reward 'target_speed' (null otherwise)",
                                      None)
    forward_reward_weight: float | None = spec("w_f on the progress term; null = the base's "
                                               "v5 default", None, min=0.0)
    ctrl_cost_weight: float | None = spec("w_c in w_c * ||a||^2; null = the base's v5 default",
                                          None, min=0.0)
    healthy_reward: float | None = spec("w_h per healthy step; null = the base's v5 default "
                                        "(0 for HalfCheetah, which has no health)", None,
                                        min=0.0)
    contact_cost_weight: float | None = spec("w_k on the sum of squared clipped external "
                                             "contact forces; null = the base's v5 default "
                                             "(Ant only)", None, min=0.0)
    terminate_when_unhealthy: bool = spec("end the episode when the robot falls (Hopper, "
                                          "Walker2d, Ant; Gymnasium v5's default)", True)

    def __post_init__(self) -> None:
        defaults = V5_REWARD_WEIGHTS.get(self.base, {})
        for field, value in defaults.items():
            if getattr(self, field) is None:
                object.__setattr__(self, field, value)

    def validate(self) -> None:
        if self.reward == "target_speed" and self.target_speed is None:
            raise ValueError("field 'target_speed' is required by reward 'target_speed' "
                             "(the speed to hold, m/s)")
        if self.reward != "target_speed" and self.target_speed is not None:
            raise ValueError(f"field 'target_speed' applies to reward 'target_speed' only; "
                             f"remove it or set reward: target_speed (reward is "
                             f"{self.reward!r})")


AnyRobotCard = RobotCard | BaseModelCard
AnyTaskCard = TaskCard | LocomotionTaskCard


def card_family(card: AnyRobotCard | AnyTaskCard) -> str:
    """'reacher' (RobotCard, TaskCard) or 'locomotion' (BaseModelCard, LocomotionTaskCard)."""
    return "locomotion" if isinstance(card, BaseModelCard | LocomotionTaskCard) else "reacher"


def check_pair(robot: AnyRobotCard, task: AnyTaskCard) -> None:
    """Refuse, in one line, a robot and a task that cannot make one world: a reacher with a
    locomotion task or the other way round, or a locomotion task for another base."""
    r_family, t_family = card_family(robot), card_family(task)
    if r_family != t_family:
        raise RcOfflineError(
            f"robot {robot.name!r} is a {r_family} robot but task {task.name!r} is a "
            f"{t_family} task; pair {r_family} robots with "
            f"{'reaching' if r_family == 'reacher' else 'locomotion'} tasks")
    if r_family == "locomotion" and robot.base != task.base:
        raise RcOfflineError(f"robot {robot.name!r} is built on {robot.base} but task "
                             f"{task.name!r} is for {task.base}; pick a task for {robot.base}")


def _card_path(kind: str, name_or_path: str | Path) -> Path:
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        return candidate
    path = CARDS_DIR / kind / f"{name_or_path}.yaml"
    if not path.exists():
        known = list_cards(kind)
        raise RcOfflineError(f"unknown {kind[:-1]} {str(name_or_path)!r}: {suggest(str(name_or_path), known)}")
    return path


# The key that marks a card of the locomotion family: RobotCard has no 'base', TaskCard no
# 'reward'.
_LOCOMOTION_KEY = {"robots": "base", "tasks": "reward"}


def list_cards(kind: str, family: str | None = None) -> list[str]:
    """Names of shipped cards of ``kind`` ('robots' or 'tasks'); ``family`` 'reacher' or
    'locomotion' keeps only that family (None: all)."""
    names = sorted(p.stem for p in (CARDS_DIR / kind).glob("*.yaml"))
    if family is None:
        return names
    if family not in ("reacher", "locomotion"):
        raise ValueError(f"family must be 'reacher', 'locomotion' or None, got {family!r}")
    return [n for n in names
            if _family_of(kind, read_yaml(CARDS_DIR / kind / f"{n}.yaml")) == family]


def _family_of(kind: str, data: dict) -> str:
    return "locomotion" if _LOCOMOTION_KEY[kind] in data else "reacher"


def _card_class(kind: str, data: dict) -> type:
    locomotion = _family_of(kind, data) == "locomotion"
    if kind == "robots":
        return BaseModelCard if locomotion else RobotCard
    return LocomotionTaskCard if locomotion else TaskCard


@cache
def _load(kind: str, path: Path) -> AnyRobotCard | AnyTaskCard:
    data = read_yaml(path)
    return from_mapping(_card_class(kind, data), data, path)


def load_robot(name_or_path: str | Path | AnyRobotCard) -> AnyRobotCard:
    """A robot card by shipped name (``arm1``, ``halfcheetah-v5``) or YAML path; a card with
    ``base:`` is a :class:`BaseModelCard`."""
    if isinstance(name_or_path, RobotCard | BaseModelCard):
        return name_or_path
    return _load("robots", _card_path("robots", name_or_path).resolve())


def load_task(name_or_path: str | Path | AnyTaskCard) -> AnyTaskCard:
    """A task card by shipped name (``euclid``, ``hopper-forward``) or YAML path; a card
    with ``reward:`` is a :class:`LocomotionTaskCard`."""
    if isinstance(name_or_path, TaskCard | LocomotionTaskCard):
        return name_or_path
    return _load("tasks", _card_path("tasks", name_or_path).resolve())


def card_dict(card: AnyRobotCard | AnyTaskCard) -> dict:
    """Plain-dict form, for dataset metadata and resolved configs."""
    return to_mapping(card)


def robot_from_dict(data: dict, source: str = "<metadata>") -> AnyRobotCard:
    cls = _card_class("robots", data) if isinstance(data, dict) else RobotCard
    return from_mapping(cls, data, source)


def task_from_dict(data: dict, source: str = "<metadata>") -> AnyTaskCard:
    cls = _card_class("tasks", data) if isinstance(data, dict) else TaskCard
    return from_mapping(cls, data, source)
