"""Source experience for a transfer: fixed LeRobot datasets as tensors on the device."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from rc_offline.cards import RobotCard, TaskCard
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.config import DEFAULT_SOURCE, TransferConfig

if TYPE_CHECKING:
    from rc_offline.data.buffer import TransitionBuffer

DEFAULT_SOURCE_WORLD = ("arm1", "euclid", "mixed", 1000)


_FIELDS = ("obs", "action", "reward", "next_obs", "done")


@dataclass
class SourceData:
    """The source buffer the learner trains on with compensated rewards.

    Tensors may be preallocated beyond ``size`` (online mode appends rollouts in place).
    """

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor  # float: 1.0 only where the MDP terminated
    robot: RobotCard
    task: TaskCard
    name: str
    signals: torch.Tensor | None = None  # (N, S) reward signals (world layout order), or None
    size: int = -1
    fixed_size: int = -1  # transitions from the fixed dataset (the rest are online rollouts)

    def __post_init__(self) -> None:
        if self.size < 0:
            self.size = int(self.obs.shape[0])
        if self.fixed_size < 0:
            self.fixed_size = self.size

    def __len__(self) -> int:
        return self.size

    def indices(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randint(0, self.size, (n,), generator=generator, device=self.obs.device)

    def fields(self) -> tuple[str, ...]:
        """The per-transition tensors (reward signals where the source has them)."""
        return _FIELDS if self.signals is None else (*_FIELDS, "signals")

    def reserve(self, extra: int) -> None:
        """Grow capacity by ``extra`` transitions once, so appends never reallocate."""
        for name in self.fields():
            old = getattr(self, name)
            new = torch.zeros((self.size + extra, *old.shape[1:]), dtype=old.dtype,
                              device=old.device)
            new[: self.size] = old[: self.size]
            setattr(self, name, new)

    def append(self, **columns: torch.Tensor) -> None:
        n = int(columns["obs"].shape[0])
        if self.size + n > self.obs.shape[0]:
            raise RuntimeError("source buffer capacity exceeded; reserve() more")
        for name in self.fields():
            getattr(self, name)[self.size: self.size + n] = columns[name]
        self.size += n

    def online_tensors(self) -> dict[str, torch.Tensor]:
        """The appended (online) part, for checkpoints."""
        return {f"online.{k}": getattr(self, k)[self.fixed_size: self.size]
                for k in self.fields()}

    def load_online(self, tensors: dict[str, torch.Tensor]) -> None:
        self.size = self.fixed_size
        if "online.obs" in tensors:
            self.append(**{k: tensors[f"online.{k}"] for k in self.fields()})


def ensure_default_source(path: Path, quiet: bool = False) -> None:
    """Collect the default source dataset (arm1/euclid, mixed, 1000 episodes) if missing."""
    if path.exists():
        return
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.envs.rollout import rollout_transitions

    robot, task, policy, episodes = DEFAULT_SOURCE_WORLD
    if not quiet:
        print(f"collecting the default source dataset {path} ({robot}/{task}, {policy}, "
              f"{episodes} episodes)", file=sys.stderr)
    write_dataset(rollout_transitions(robot, task, policy, episodes, seed=0), path)


def _flag_card(config: TransferConfig, kind: str) -> RobotCard | TaskCard | None:
    """The card ``--source-robot`` / ``--source-task`` names, or None where it names none."""
    from rc_offline.cards import load_robot, load_task

    value = getattr(config, f"source_{kind}")
    if not value:
        return None
    try:
        return (load_robot if kind == "robot" else load_task)(value)
    except RcOfflineError as err:
        raise RcOfflineError(f"--source-{kind}: {err}") from None


def _check_flags_agree(buffer: TransitionBuffer, robot: RobotCard | None,
                       task: TaskCard | None) -> None:
    """A dataset with its own cards keeps them; a flag that names other cards is refused."""
    for s in buffer.sources:
        if s.cards_given:
            continue
        for kind, flag, card in (("robot", robot, s.robot), ("task", task, s.task)):
            if flag is not None and flag != card:
                raise RcOfflineError(
                    f"--source-{kind} {flag.name}: {s.root} holds {kind} card {card.name!r} "
                    f"(meta/rc_offline.json), which a dataset keeps; drop the flag")


def _refuse_unknown_cards(sources: list[str]) -> None:
    """A dataset without cards needs both flags; say so before reading any data."""
    from rc_offline.data.buffer import resolve_root
    from rc_offline.data.lerobot_io import RC_META_PATH

    for item in sources:
        root = resolve_root(item)
        if (root / "meta" / "info.json").exists() and not (root / RC_META_PATH).exists():
            raise RcOfflineError(
                f"{root}: no {RC_META_PATH}, so its robot and task cards are unknown; name "
                "both with --source-robot CARD --source-task CARD or write them in with "
                f"rc-offline annotate {root} --robot CARD --task CARD")


def load_sources(config: TransferConfig, device: torch.device) -> SourceData:
    from rc_offline.data.buffer import load_dataset

    if config.source == [DEFAULT_SOURCE]:
        ensure_default_source(Path(DEFAULT_SOURCE))
    robot, task = _flag_card(config, "robot"), _flag_card(config, "task")
    cards = (robot, task) if robot is not None and task is not None else None
    if cards is None:
        _refuse_unknown_cards(config.source)
    buffer = load_dataset(config.source, device=device, cards=cards)
    _check_flags_agree(buffer, robot, task)
    try:
        robot, task = buffer.robot, buffer.task
    except ValueError as err:
        raise RcOfflineError(f"--source: {err}; Algorithm 1 takes one source world "
                             "(use --algorithm multi for several)") from None
    name = f"{robot.name}/{task.name}"
    signals = None if buffer.signals is None else buffer.signals.float()
    return SourceData(obs=buffer.observation.float(), action=buffer.action.float(),
                      reward=buffer.reward.float(), next_obs=buffer.next_observation.float(),
                      done=buffer.done.float(), robot=robot, task=task, name=name,
                      signals=signals)
