"""Robot cards (dynamics) and task cards (reward and goals), loaded from ``cards/``."""

from __future__ import annotations

import dataclasses
import math
import os
from functools import cache
from pathlib import Path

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


def _card_path(kind: str, name_or_path: str | Path) -> Path:
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        return candidate
    path = CARDS_DIR / kind / f"{name_or_path}.yaml"
    if not path.exists():
        known = list_cards(kind)
        raise RcOfflineError(f"unknown {kind[:-1]} {str(name_or_path)!r}: {suggest(str(name_or_path), known)}")
    return path


def list_cards(kind: str) -> list[str]:
    """Names of shipped cards of ``kind`` ('robots' or 'tasks')."""
    return sorted(p.stem for p in (CARDS_DIR / kind).glob("*.yaml"))


@cache
def _load(kind: str, path: Path) -> RobotCard | TaskCard:
    cls = RobotCard if kind == "robots" else TaskCard
    return from_mapping(cls, read_yaml(path), path)


def load_robot(name_or_path: str | Path | RobotCard) -> RobotCard:
    """A robot card by shipped name (``arm1``) or YAML path."""
    if isinstance(name_or_path, RobotCard):
        return name_or_path
    return _load("robots", _card_path("robots", name_or_path).resolve())


def load_task(name_or_path: str | Path | TaskCard) -> TaskCard:
    """A task card by shipped name (``euclid``) or YAML path."""
    if isinstance(name_or_path, TaskCard):
        return name_or_path
    return _load("tasks", _card_path("tasks", name_or_path).resolve())


def card_dict(card: RobotCard | TaskCard) -> dict:
    """Plain-dict form, for dataset metadata and resolved configs."""
    return to_mapping(card)


def robot_from_dict(data: dict, source: str = "<metadata>") -> RobotCard:
    return from_mapping(RobotCard, data, source)


def task_from_dict(data: dict, source: str = "<metadata>") -> TaskCard:
    return from_mapping(TaskCard, data, source)
