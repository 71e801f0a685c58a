"""Offline replay buffer: LeRobot datasets read as whole columns into torch tensors.

``load_dataset`` reads the parquet files of one or several datasets with pyarrow (never
frame by frame, and without importing lerobot), validates them, and returns a
:class:`TransitionBuffer`; sampling is random indexing into preallocated tensors (CORL).
Every transition is tagged with the ids of its dataset, robot and task.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from rc_offline.cards import RobotCard, TaskCard, robot_from_dict, task_from_dict
from rc_offline.data.lerobot_io import (
    CODEBASE_VERSION,
    OBSERVATION_NAMES,
    RC_META_PATH,
    dataset_features,
    read_rc_metadata,
)
from rc_offline.errors import RcOfflineError

INFO_PATH = "meta/info.json"
DATASETS_DIR = Path(os.environ.get("RC_OFFLINE_DATASETS", "datasets"))
_REPO_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*/[A-Za-z0-9][A-Za-z0-9_.-]*$")

# buffer field <- parquet column
COLUMNS = {
    "observation": "observation.state",
    "action": "action",
    "next_observation": "next.observation.state",
    "reward": "next.reward",
    "done": "next.done",
    "truncated": "next.truncated",
    "episode_index": "episode_index",
    "frame_index": "frame_index",
    "timestamp": "timestamp",
}
_EXTRA_COLUMNS = {"episode_index": ("int64", (1,)), "frame_index": ("int64", (1,)),
                  "timestamp": ("float32", (1,))}


class TransitionBatch(NamedTuple):
    """A sampled minibatch (SB3-style typed sample)."""

    observation: torch.Tensor  # (B, 10)
    action: torch.Tensor  # (B, 2)
    reward: torch.Tensor  # (B,)
    next_observation: torch.Tensor  # (B, 10)
    done: torch.Tensor  # (B,) bool: true termination; truncation is not termination
    truncated: torch.Tensor  # (B,) bool
    dataset_id: torch.Tensor  # (B,) int64 index into TransitionBuffer.sources
    robot_id: torch.Tensor  # (B,) int64 index into TransitionBuffer.robots
    task_id: torch.Tensor  # (B,) int64 index into TransitionBuffer.tasks


@dataclasses.dataclass(frozen=True)
class DatasetSource:
    """Where one dataset of a buffer came from and what it holds."""

    root: Path
    robot: RobotCard
    task: TaskCard
    policy: str | None
    seed: int | None
    episodes: int
    frames: int
    fps: int
    metadata: dict  # meta/rc_offline.json (or, without one, what the caller named)
    cards_given: bool = False  # the cards came from the caller, not from the dataset


@dataclasses.dataclass
class TransitionBuffer:
    """N transitions from one or more datasets, as tensors on one device."""

    observation: torch.Tensor  # (N, 10) float32
    action: torch.Tensor  # (N, 2) float32
    reward: torch.Tensor  # (N,) float32
    next_observation: torch.Tensor  # (N, 10) float32
    done: torch.Tensor  # (N,) bool
    truncated: torch.Tensor  # (N,) bool
    episode_index: torch.Tensor  # (N,) int64, within its dataset
    frame_index: torch.Tensor  # (N,) int64
    timestamp: torch.Tensor  # (N,) float32, s since episode start
    dataset_id: torch.Tensor  # (N,) int64
    robot_id: torch.Tensor  # (N,) int64
    task_id: torch.Tensor  # (N,) int64
    sources: list[DatasetSource]
    robots: list[str]  # robot_id -> robot card name
    tasks: list[str]  # task_id -> task card name

    _TENSORS = ("observation", "action", "reward", "next_observation", "done", "truncated",
                "episode_index", "frame_index", "timestamp", "dataset_id", "robot_id", "task_id")

    def __len__(self) -> int:
        return int(self.observation.shape[0])

    @property
    def device(self) -> torch.device:
        return self.observation.device

    @property
    def robot(self) -> RobotCard:
        """The robot card, when all transitions come from one robot."""
        if len({s.robot for s in self.sources}) != 1:
            raise ValueError(f"buffer mixes robots {self.robots}; use sources[i].robot")
        return self.sources[0].robot

    @property
    def task(self) -> TaskCard:
        """The task card, when all transitions come from one task."""
        if len({s.task for s in self.sources}) != 1:
            raise ValueError(f"buffer mixes tasks {self.tasks}; use sources[i].task")
        return self.sources[0].task

    def to(self, device: str | torch.device) -> TransitionBuffer:
        """A copy of the buffer with every tensor on ``device``."""
        moved = {k: getattr(self, k).to(device) for k in self._TENSORS}
        return dataclasses.replace(self, **moved)

    def sample(self, batch_size: int, generator: torch.Generator | None = None
               ) -> TransitionBatch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        gen_device = generator.device if generator is not None else torch.device("cpu")
        idx = torch.randint(len(self), (batch_size,), generator=generator, device=gen_device)
        idx = idx.to(self.device)
        return TransitionBatch(*(getattr(self, k)[idx] for k in TransitionBatch._fields))

    def episode_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Index of each episode's first transition, and the same with len(self) appended
        (episode k spans bounds[k]:bounds[k + 1]); episodes are contiguous runs."""
        ep = self.episode_index.cpu().numpy()
        starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
        return starts, np.r_[starts, len(ep)]

    def episode_returns(self) -> torch.Tensor:
        """Undiscounted return of every (dataset, episode), in buffer order."""
        key = self.dataset_id * (int(self.episode_index.max()) + 1) + self.episode_index
        _, inverse = torch.unique_consecutive(key, return_inverse=True)
        out = torch.zeros(int(inverse.max()) + 1, dtype=torch.float64, device=self.device)
        return out.index_add_(0, inverse, self.reward.double())


# ---------------------------------------------------------------------------------------
# Resolving and validating


def check_repo_id(repo_id: str) -> str:
    """``USER/NAME`` with no path tricks (``..``, absolute paths, backslashes)."""
    if (not isinstance(repo_id, str) or not _REPO_ID.match(repo_id) or ".." in repo_id
            or repo_id.endswith((".", ".git"))):
        raise RcOfflineError(f"repo id {repo_id!r} is not valid: use USER/NAME with letters, "
                             "digits, '-', '_' or '.' (no '..', no absolute paths)")
    return repo_id


def resolve_root(path_or_repo_id: str | Path) -> Path:
    """A local dataset directory for a path or a ``USER/NAME`` repo id (never downloads)."""
    path = Path(path_or_repo_id)
    if path.exists():
        return path
    text = str(path_or_repo_id)
    if _REPO_ID.match(text) and ".." not in text:
        from lerobot.utils.constants import HF_LEROBOT_HOME

        for candidate in (DATASETS_DIR / text.split("/")[1], Path(HF_LEROBOT_HOME) / text):
            if (candidate / INFO_PATH).exists():
                return candidate
        raise RcOfflineError(f"{text}: no local copy (looked in {DATASETS_DIR}/"
                             f"{text.split('/')[1]} and {Path(HF_LEROBOT_HOME) / text}); "
                             f"download it with: rc-offline pull {text}")
    raise RcOfflineError(f"{path}: no such dataset directory; collect one with rc-offline "
                         "collect or give the path of a LeRobot dataset")


def read_info(root: Path, *, rc_features: bool = True) -> dict:
    """``meta/info.json`` of a LeRobot v3.0 dataset, checked for version and (unless
    ``rc_features=False``, for a dataset rc-offline did not write) rc-offline's features."""
    info_path = root / INFO_PATH
    if not info_path.exists():
        if not (root / "meta").is_dir():
            raise RcOfflineError(f"{root}: not a LeRobot dataset (no meta/info.json); give the "
                                 "dataset's root directory")
        raise RcOfflineError(f"{info_path}: missing; the dataset is incomplete, re-collect or "
                             "re-download it")
    try:
        info = json.loads(info_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RcOfflineError(f"{info_path}: not valid JSON ({err.__class__.__name__}); "
                             "re-download the dataset") from None
    if not isinstance(info, dict):
        raise RcOfflineError(f"{info_path}: expected a JSON object, got {type(info).__name__}; "
                             "re-download the dataset")
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise RcOfflineError(f"{info_path}: codebase_version is {version!r}, expected "
                             f"{CODEBASE_VERSION!r}; convert it with lerobot's "
                             "convert_dataset_v21_to_v30 or re-collect it")
    features = info.get("features") or {}
    if not isinstance(features, dict):
        raise RcOfflineError(f"{info_path}: field 'features' must be a mapping of feature "
                             f"name to dtype and shape, got {type(features).__name__}")
    info["features"] = features  # {} where absent, so readers can index it
    if rc_features:
        check_features(info_path, features)
    return info


def check_features(info_path: Path, features: dict) -> None:
    """Every feature of an rc-offline dataset, with its dtype and shape."""
    expected = {k: (v["dtype"], tuple(v["shape"])) for k, v in dataset_features().items()}
    expected.update(_EXTRA_COLUMNS)
    for key, (dtype, shape) in expected.items():
        if key not in features:
            raise RcOfflineError(f"{info_path}: missing feature {key!r}; rc-offline datasets "
                                 "need observation.state, action, next.observation.state, "
                                 "next.reward, next.done, next.truncated")
        feature = features[key]
        raw_shape = feature.get("shape") if isinstance(feature, dict) else None
        if not isinstance(feature, dict) or not isinstance(raw_shape, list | tuple | None):
            raise RcOfflineError(f"{info_path}: feature {key!r} must be a mapping with a dtype "
                                 f"and a list shape, got {feature!r:.60}")
        got = (feature.get("dtype"), tuple(raw_shape or ()))
        if got != (dtype, shape):
            raise RcOfflineError(f"{info_path}: feature {key!r} is {got[0]} of shape "
                                 f"{list(got[1])}, expected {dtype} of shape {list(shape)}")


def _check_layout(root: Path, info: dict, names: Sequence[str] | None) -> None:
    if names is None:
        return
    got = info["features"]["observation.state"].get("names")
    if isinstance(got, dict):  # lerobot also allows {"axes": [...]}
        got = next(iter(got.values()), None)
    if got is not None and not isinstance(got, list | tuple):
        raise RcOfflineError(f"{root / INFO_PATH}: feature 'observation.state' names must be "
                             f"a list of {len(names)} names, got {got!r:.60}")
    if got is not None and list(got) != list(names):
        raise RcOfflineError(f"{root / INFO_PATH}: observation layout {list(got)} differs from "
                             f"the target's {list(names)}; datasets of one buffer must share "
                             "the observation layout")


def read_columns(root: Path, info: dict, wanted: Sequence[str] | None = None
                 ) -> dict[str, np.ndarray]:
    """The columns ``wanted`` (default: all of rc-offline's) of every data file, joined."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        raise RcOfflineError(f"{root}/data: no parquet files; the dataset is incomplete, "
                             "re-collect or re-download it")
    wanted = list(COLUMNS.values()) if wanted is None else list(wanted)
    parts: dict[str, list[np.ndarray]] = {c: [] for c in wanted}
    for f in files:
        try:
            table = pq.ParquetFile(f).read(columns=wanted)
        except (pa.ArrowException, OSError) as err:
            msg = str(err).splitlines()[0] if str(err) else err.__class__.__name__
            raise RcOfflineError(f"{f}: corrupt or unreadable parquet ({msg}); re-download or "
                                 "re-collect the dataset") from None
        missing = [c for c in wanted if c not in table.column_names]  # read() skips them
        if missing:
            raise RcOfflineError(f"{f}: no column {missing[0]!r} (as meta/info.json lists); "
                                 "re-download or re-collect the dataset")
        for c in wanted:
            parts[c].append(_column_array(f, c, table.column(c), info["features"][c]))
    return {c: np.concatenate(p) for c, p in parts.items()}


def _column_array(path: Path, name: str, col, feature: dict) -> np.ndarray:
    import pyarrow as pa

    dtype, shape = np.dtype(feature["dtype"]), tuple(feature["shape"])
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    typ = col.type
    if shape != (1,):
        width = shape[0]
        ok = (pa.types.is_fixed_size_list(typ) and typ.list_size == width) or (
            pa.types.is_list(typ) or pa.types.is_large_list(typ))
        if not ok:
            raise RcOfflineError(f"{path}: column {name!r} has type {typ}, expected a list of "
                                 f"{width} {dtype}")
        values = col.flatten()
        if values.null_count or len(values) != len(col) * width:
            raise RcOfflineError(f"{path}: column {name!r} has rows that are not {width} long "
                                 "or hold nulls; re-collect the dataset")
        arr = values.to_numpy(zero_copy_only=False).reshape(len(col), width)
    else:
        if col.null_count:
            raise RcOfflineError(f"{path}: column {name!r} holds nulls; re-collect the dataset")
        arr = col.to_numpy(zero_copy_only=False)
        if arr.ndim != 1:
            raise RcOfflineError(f"{path}: column {name!r} has type {typ}, expected {dtype}")
    if arr.dtype != dtype:
        raise RcOfflineError(f"{path}: column {name!r} is {arr.dtype}, expected {dtype} "
                             "(as meta/info.json says)")
    return arr


def _source(root: Path, info: dict, n: int, meta: dict) -> DatasetSource:
    meta_path = root / RC_META_PATH
    try:
        robot = robot_from_dict(meta["robot"], f"{meta_path}: robot")
        task = task_from_dict(meta["task"], f"{meta_path}: task")
    except (KeyError, TypeError):
        raise RcOfflineError(f"{meta_path}: no robot/task card; re-collect the dataset") from None
    counts = {}
    for key in ("total_episodes", "fps"):
        value = info.get(key, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise RcOfflineError(f"{root / INFO_PATH}: field {key!r} must be a whole number "
                                 f">= 0, got {value!r:.40}; re-download the dataset")
        counts[key] = value
    return DatasetSource(root=root, robot=robot, task=task, policy=meta.get("policy"),
                         seed=meta.get("seed"), episodes=counts["total_episodes"],
                         frames=n, fps=counts["fps"], metadata=meta)


def check_frames(root: Path, info: dict, cols: dict[str, np.ndarray]) -> int:
    """The number of frames, checked against ``total_frames``; NaN/inf refused."""
    n = len(cols["observation.state"])
    if n != info.get("total_frames"):
        raise RcOfflineError(f"{root / INFO_PATH}: total_frames is {info.get('total_frames')} "
                             f"but the data files hold {n} frames; re-download the dataset")
    for c in ("observation.state", "action", "next.observation.state", "next.reward"):
        if c not in cols:
            continue
        finite = np.isfinite(cols[c])
        if not finite.all():
            frame = int(np.flatnonzero(~finite.reshape(n, -1).all(1))[0])
            raise RcOfflineError(f"{root}: column {c!r} holds NaN or inf (first at frame "
                                 f"{frame}); drop those episodes or re-collect the dataset")
    return n


def _load_one(root: Path, observation_names: Sequence[str] | None,
              cards: tuple[RobotCard, TaskCard] | None
              ) -> tuple[DatasetSource, dict[str, np.ndarray]]:
    info = read_info(root, rc_features=False)
    meta = read_rc_metadata(root, missing_ok=True)
    if meta is None or meta.get("annotated"):
        # not written by rc-offline: cards from the caller or from rc-offline annotate,
        # next states from the next frame where the dataset has none (LeRobot's convention)
        from rc_offline.data.foreign import load_foreign

        return load_foreign(root, info, meta, cards)
    check_features(root / INFO_PATH, info["features"])
    _check_layout(root, info, observation_names)
    cols = read_columns(root, info)
    n = check_frames(root, info, cols)
    return _source(root, info, n, meta), cols


def load_dataset(path_or_repo_id: str | Path | Sequence[str | Path], *,
                 observation_names: Sequence[str] | None = OBSERVATION_NAMES,
                 device: str | torch.device = "cpu",
                 cards: tuple[RobotCard, TaskCard] | None = None) -> TransitionBuffer:
    """Load one dataset, or several (a list), into a :class:`TransitionBuffer`.

    ``observation_names`` is the target's observation layout; every dataset rc-offline
    wrote must match it (``None`` skips the check). ``cards`` (robot, task) are those of
    datasets without ``meta/rc_offline.json`` (recorded elsewhere, e.g. with LeRobot's own
    ``add_frame``); a dataset that has one keeps its own. Errors are one-line
    :class:`RcOfflineError`.
    """
    items = ([path_or_repo_id] if isinstance(path_or_repo_id, str | Path)
             else list(path_or_repo_id))
    if not items:
        raise RcOfflineError("no dataset given; pass a dataset directory or USER/NAME")
    sources, columns = [], []
    for item in items:
        source, cols = _load_one(resolve_root(item), observation_names, cards)
        sources.append(source)
        columns.append(cols)
    robots = list(dict.fromkeys(s.robot.name for s in sources))
    tasks = list(dict.fromkeys(s.task.name for s in sources))
    _check_same_names(sources)
    sizes = [s.frames for s in sources]

    def cat(col: str) -> torch.Tensor:
        arr = columns[0][col] if len(columns) == 1 else np.concatenate([c[col] for c in columns])
        return torch.from_numpy(np.ascontiguousarray(arr))

    def ids(values: list[int]) -> torch.Tensor:
        return torch.from_numpy(np.repeat(np.asarray(values, dtype=np.int64), sizes))

    buffer = TransitionBuffer(
        **{field: cat(col) for field, col in COLUMNS.items()},
        dataset_id=ids(list(range(len(sources)))),
        robot_id=ids([robots.index(s.robot.name) for s in sources]),
        task_id=ids([tasks.index(s.task.name) for s in sources]),
        sources=sources, robots=robots, tasks=tasks)
    return buffer if torch.device(device).type == "cpu" else buffer.to(device)


def _check_same_names(sources: list[DatasetSource]) -> None:
    """Two different cards under one name would make robot/task ids ambiguous."""
    for kind in ("robot", "task"):
        seen: dict[str, object] = {}
        for s in sources:
            card = getattr(s, kind)
            if seen.setdefault(card.name, card) != card:
                raise RcOfflineError(f"{s.root / RC_META_PATH}: {kind} card {card.name!r} "
                                     f"differs from the {kind} of that name in another dataset; "
                                     "rename one of the cards")
