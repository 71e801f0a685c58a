"""Source experience for a transfer: fixed LeRobot datasets as tensors on the device."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from rc_offline.cards import RobotCard, TaskCard
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.config import DEFAULT_SOURCE, TransferConfig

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

    def reserve(self, extra: int) -> None:
        """Grow capacity by ``extra`` transitions once, so appends never reallocate."""
        for name in _FIELDS:
            old = getattr(self, name)
            new = torch.zeros((self.size + extra, *old.shape[1:]), dtype=old.dtype,
                              device=old.device)
            new[: self.size] = old[: self.size]
            setattr(self, name, new)

    def append(self, **columns: torch.Tensor) -> None:
        n = int(columns["obs"].shape[0])
        if self.size + n > self.obs.shape[0]:
            raise RuntimeError("source buffer capacity exceeded; reserve() more")
        for name in _FIELDS:
            getattr(self, name)[self.size: self.size + n] = columns[name]
        self.size += n

    def online_tensors(self) -> dict[str, torch.Tensor]:
        """The appended (online) part, for checkpoints."""
        return {f"online.{k}": getattr(self, k)[self.fixed_size: self.size] for k in _FIELDS}

    def load_online(self, tensors: dict[str, torch.Tensor]) -> None:
        self.size = self.fixed_size
        if "online.obs" in tensors:
            self.append(**{k: tensors[f"online.{k}"] for k in _FIELDS})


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


def load_sources(config: TransferConfig, device: torch.device) -> SourceData:
    from rc_offline.data.buffer import load_dataset

    if config.source == [DEFAULT_SOURCE]:
        ensure_default_source(Path(DEFAULT_SOURCE))
    buffer = load_dataset(config.source, device=device)
    try:
        robot, task = buffer.robot, buffer.task
    except ValueError as err:
        raise RcOfflineError(f"--source: {err}; Algorithm 1 takes one source world "
                             "(use --algorithm multi for several)") from None
    name = f"{robot.name}/{task.name}"
    return SourceData(obs=buffer.observation.float(), action=buffer.action.float(),
                      reward=buffer.reward.float(), next_obs=buffer.next_observation.float(),
                      done=buffer.done.float(), robot=robot, task=task, name=name)
