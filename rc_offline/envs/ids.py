"""rc-offline's Gymnasium ids: one for any world, one per shipped robot card.

- ``rc_offline/World-v0``: any robot and task card of either family, by name or YAML path:
  ``gymnasium.make("rc_offline/World-v0", robot="halfcheetah-gravity-0.5",
  task="halfcheetah-forward")``;
- ``rc_offline/Reacher-v0``: a reacher world (arm1 x euclid unless told), as it always was;
- one id per robot card in ``cards/robots/`` with its default task (:func:`world_ids`):
  the card's name with its base as Gymnasium spells it, an arm card's with ``Reacher-`` in
  front, then ``-v0``: ``rc_offline/HalfCheetah-gravity-0.5-v0``, ``rc_offline/Hopper-v5-v0``
  (Gymnasium's Hopper-v5 itself), ``rc_offline/Reacher-arm1-v0``. ``task=`` still picks
  another task for the same robot.

Every id has a vector entry point, the batched stepper behind
``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``
(:class:`rc_offline.envs.vector.WorldVectorEnv`). The time limit of a card's id is
Gymnasium's ``TimeLimit`` (``max_episode_steps``: 50 steps for a reacher, 1000 for a
locomotion robot); ``World-v0`` wraps its world in one of the world's own length
(``episode_steps=`` changes it).

The ids are registered inside ``import gymnasium`` (``rc_offline.register_envs``), so this
module reads a few top-level fields of the cards' files and imports neither the card classes
(they validate against MuJoCo models) nor a YAML parser.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# rc_offline.cards.CARDS_DIR, without importing rc_offline.cards (which imports MuJoCo)
CARDS_DIR = Path(os.environ.get("RC_OFFLINE_CARDS",
                                Path(__file__).resolve().parents[2] / "cards"))

# The time limit of each family's worlds: envs.layout's REACHER_EPISODE_STEPS and
# envs.locomotion's EPISODE_STEPS (Gymnasium's max_episode_steps of Reacher-v5 and of the
# v5 locomotion envs), which import MuJoCo; tests check that they agree.
EPISODE_STEPS = {"reacher": 50, "locomotion": 1000}
ENTRY_POINTS = {"reacher": "rc_offline.envs.world:ReacherWorld",
                "locomotion": "rc_offline.envs.locomotion.world:LocomotionWorld"}
VECTOR_ENTRY_POINT = "rc_offline.envs.vector:WorldVectorEnv"
REACHER_DEFAULT_TASK = "euclid"  # ReacherWorld's default: the paper's task 1
# the fields by which a locomotion task card departs from its base's v5 reward
_V5_OVERRIDES = ("target_speed", "forward_reward_weight", "ctrl_cost_weight",
                 "healthy_reward", "contact_cost_weight", "terminate_when_unhealthy")


@dataclass(frozen=True)
class WorldId:
    """One Gymnasium id and what ``gymnasium.register`` needs to make its world."""

    id: str
    entry_point: str
    kwargs: dict[str, Any]
    description: str
    max_episode_steps: int | None

    def register_kwargs(self) -> dict[str, Any]:
        return {"entry_point": self.entry_point, "vector_entry_point": VECTOR_ENTRY_POINT,
                "kwargs": dict(self.kwargs), "max_episode_steps": self.max_episode_steps}


def world_ids(generic: dict[str, str], cards_dir: Path | None = None) -> list[WorldId]:
    """The generic ids (``generic``: id -> entry point, ``rc_offline.ENV_IDS``, handed down
    rather than imported: the package imports this module), then one per robot card of
    ``cards_dir`` (default: the shipped cards) that has a default task; a card file that
    cannot be read gets no id."""
    ids = [WorldId(env_id, entry_point, *GENERIC_KWARGS[env_id], None)
           for env_id, entry_point in generic.items()]
    return [*ids, *card_ids(cards_dir or CARDS_DIR)]


# what each generic id's world takes (kwargs) and says in `rc-offline worlds`
GENERIC_KWARGS: dict[str, tuple[dict[str, Any], str]] = {
    "rc_offline/Reacher-v0": ({"robot": "arm1", "task": REACHER_DEFAULT_TASK},
                              "a reacher world: robot= and task= reacher cards (default arm1 "
                              "x euclid)"),
    "rc_offline/World-v0": ({}, "any world: robot= and task= cards of either family, names "
                                "or YAML paths"),
}


def card_ids(cards_dir: Path) -> list[WorldId]:
    """One id per robot card in ``cards_dir/robots`` with its default task, sorted by id."""
    robots, tasks = _read_cards(cards_dir / "robots"), _read_cards(cards_dir / "tasks")
    out = []
    for name, card in robots.items():
        family = "locomotion" if "base" in card else "reacher"
        task = default_task(name, card.get("base"), tasks)
        if task is None:
            continue
        # the world truncates nothing itself: Gymnasium's TimeLimit does (max_episode_steps)
        out.append(WorldId(id_of(name, card.get("base")), ENTRY_POINTS[family],
                           {"robot": name, "task": task, "episode_steps": None},
                           f"{name} x {task}", EPISODE_STEPS[family]))
    return sorted(out, key=lambda world: world.id)


def id_of(robot: str, base: str | None) -> str:
    """The id of a robot card: ``halfcheetah-gravity-0.5`` on HalfCheetah-v5 ->
    ``rc_offline/HalfCheetah-gravity-0.5-v0``; an arm (no base), ``arm1`` ->
    ``rc_offline/Reacher-arm1-v0``."""
    family = base.rsplit("-v", 1)[0] if base else "Reacher"
    if robot.lower().startswith(family.lower() + "-"):
        name = family + robot[len(family):]  # halfcheetah-v5 -> HalfCheetah-v5
    else:
        name = f"{family}-{robot}"
    return f"rc_offline/{name}-v0"


def default_task(robot: str, base: str | None, tasks: dict[str, dict]) -> str | None:
    """The task a robot card's id runs: a task card of the robot's own name (reacher-v5 x
    reacher-v5: Gymnasium's Reacher-v5), else for a locomotion robot its base's v5 reward
    (a ``forward`` card that overrides none of the base's weights), else the reacher's
    default task; None if the cards have none of these."""
    if robot in tasks:
        return robot
    if base is None:
        return REACHER_DEFAULT_TASK if REACHER_DEFAULT_TASK in tasks else None
    v5 = [name for name, task in tasks.items()
          if task.get("base") == base and task.get("reward") == "forward"
          and all(task.get(field) is None for field in _V5_OVERRIDES)]
    return v5[0] if v5 else None


def _read_cards(folder: Path) -> dict[str, dict[str, str | None]]:
    """name -> the top-level scalar fields of every card in ``folder``, sorted by name."""
    cards = {}
    for path in sorted(folder.glob("*.yaml")):
        try:
            cards[path.stem] = top_level_scalars(path.read_text())
        except (OSError, UnicodeDecodeError):
            continue  # loading the card by name says what is wrong with it
    return cards


def top_level_scalars(text: str) -> dict[str, str | None]:
    """``key: value`` lines of a block-style YAML mapping, values as text (null: None).

    Read by line, not parsed: importing PyYAML would cost ``import gymnasium`` ~25 ms, and the
    ids need only ``base``, ``reward`` and the weights. A field misread here could give a card
    the wrong id, never the wrong world (``gymnasium.make`` loads the card with the card
    loader); tests check every shipped card against PyYAML.
    """
    fields: dict[str, str | None] = {}
    for line in text.splitlines():
        if not line or line[0] in " \t#-" or ":" not in line:
            continue  # nested, comment, list item or not a mapping line
        key, _, value = line.partition(":")
        value = value.split(" #")[0].strip().strip("'\"")
        fields[key.strip()] = None if value in ("", "~", "null", "Null", "NULL") else value
    return fields


def make_world_env(robot: Any, task: Any, episode_steps: int | None = None):
    """The world behind ``rc_offline/World-v0``: (robot, task) of either family, in a
    ``TimeLimit`` of ``episode_steps`` (None: the world's own length), so that
    ``env.spec.max_episode_steps`` tells it as it does for any other id."""
    from gymnasium.wrappers import TimeLimit

    from rc_offline.cards import load_robot, load_task
    from rc_offline.envs.family import make_world

    world = make_world(load_robot(robot), load_task(task))
    limit = episode_steps or world.episode_steps
    world.episode_steps = None  # the wrapper truncates, as behind every id
    return TimeLimit(world, limit)
