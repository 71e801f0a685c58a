"""Write :class:`Transitions` as a LeRobot v3.0 dataset, atomically and fast.

The dataset is created with ``LeRobotDataset.create`` and its metadata (tasks, per-episode
rows, ``info.json``, ``stats.json``) goes through lerobot's own ``LeRobotDatasetMetadata``
(``save_episode_tasks`` / ``save_episode`` / ``finalize``) with stats from lerobot's
``compute_episode_stats``. Only the frame table is written differently: LeRobot's
``save_episode`` builds a ``datasets.Dataset`` per episode and maps ``embed_images`` over
it row by row (~1 ms per frame even without images), so the bulk writer writes each data
file as one Arrow table with exactly the schema lerobot derives from the features
(``get_hf_features_from_features``). ``writer="lerobot"`` keeps the plain
``add_frame``/``save_episode`` path; a test checks both give the same files.

Sizes and names come from the world: :func:`dataset_features` of
``rc_offline.envs.layout.layout_of(robot, task)`` (a reacher: 10 observations, 2 torques; a
HalfCheetah: 17 and 6). A world with reward signals (locomotion) also stores them per frame
as the float32 feature ``next.signals`` named by ``layout.signal_names``; a reacher dataset
has no such feature and is byte for byte what it was before locomotion existed.

Camera views (``collect --camera``) are LeRobot video features ``observation.images.NAME``;
they go through LeRobot's own recording path (``add_frame``/``save_episode``) with its
streaming encoder (frames are encoded in a thread as they are added, no PNGs on disk), so
``LeRobotDataset`` decodes them and its visualizer shows them. The frames come from a
:class:`FrameSource` (``rc_offline.envs.render.DatasetFrames``) one at a time.

Atomicity: everything is written into ``.NAME.partial-PID`` beside the destination and
renamed at the end; a lock file ``.NAME.lock`` keeps a second writer out. A write the file
system refuses (disk full, quota, read-only, I/O error: pyarrow's and lerobot's ``OSError``)
removes the partial folder and leaves as one :class:`~rc_offline.errors.WriteError` line
naming the destination.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import re
import shutil
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rc_offline.cards import (
    AnyRobotCard,
    AnyTaskCard,
    card_dict,
    card_family,
    load_robot,
    load_task,
    robot_from_dict,
    task_from_dict,
)
from rc_offline.data._lerobot import quiet_lerobot
from rc_offline.data.transitions import Transitions
from rc_offline.data.video import VIDEO_CODEC
from rc_offline.envs.layout import (
    REACHER_ACTION_NAMES,
    REACHER_LAYOUT,
    REACHER_OBSERVATION_NAMES,
    WorldLayout,
    layout_of,
)
from rc_offline.errors import AGAIN, RcOfflineError, fix_for, write_errno, writing
from rc_offline.locks import lock_pid, pid_alive

CODEBASE_VERSION = "v3.0"
RC_META_PATH = "meta/rc_offline.json"
RC_META_FORMAT = "rc-offline-dataset/1"
INFO_PATH = "meta/info.json"
SIGNALS_FEATURE = "next.signals"  # per-step reward signals (locomotion), float32 (S,)
_REPO_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*/[A-Za-z0-9][A-Za-z0-9_.-]*$")

# The reacher's 10 observation and 2 action names (envs/layout.py), as lists: what
# reacher datasets store. Other worlds name theirs in layout_of(robot, task).
OBSERVATION_NAMES = list(REACHER_OBSERVATION_NAMES)
ACTION_NAMES = list(REACHER_ACTION_NAMES)

IMAGE_PREFIX = "observation.images."
# h264 (libx264, "ultrafast"): encodes 128x128 frames several times faster than LeRobot's
# default libsvtav1 on these CPUs and plays in every browser; keyframes every 2 frames
# (LeRobot's default GOP) keep random access cheap for training loaders.
VIDEO_PRESET = "ultrafast"


class FrameSource(Protocol):
    """Camera images of a dataset's frames: ``frame(i)`` -> ``{camera: (size, size, 3) uint8}``
    for transition ``i`` (its ``observation.state``)."""

    cameras: tuple[str, ...]
    size: int

    def frame(self, i: int) -> dict[str, np.ndarray]: ...


def image_features(cameras: tuple[str, ...], size: int) -> dict[str, dict]:
    """LeRobot video features of the named cameras (square RGB images)."""
    return {f"{IMAGE_PREFIX}{name}": {"dtype": "video", "shape": (size, size, 3),
                                      "names": ["height", "width", "channels"]}
            for name in cameras}


def dataset_features(layout: WorldLayout = REACHER_LAYOUT, signals: bool = True
                     ) -> dict[str, dict]:
    """The state-only LeRobot features of an rc-offline dataset of ``layout``'s world
    (SPEC §8): ``next.signals`` where the world has signals (and ``signals``)."""
    obs, act = list(layout.observation_names), list(layout.action_names)
    features = {
        "observation.state": {"dtype": "float32", "shape": (len(obs),), "names": obs},
        "action": {"dtype": "float32", "shape": (len(act),), "names": act},
        "next.observation.state": {"dtype": "float32", "shape": (len(obs),), "names": obs},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
        "next.truncated": {"dtype": "bool", "shape": (1,), "names": None},
    }
    if layout.signal_names and signals:
        features[SIGNALS_FEATURE] = {"dtype": "float32", "shape": (len(layout.signal_names),),
                                     "names": list(layout.signal_names)}
    return features


def control_step(robot: AnyRobotCard) -> tuple[float, int]:
    """(MuJoCo timestep in s, frame skip) of a robot's control loop."""
    if card_family(robot) == "locomotion":
        from rc_offline.base_models import BASE_DYNAMICS
        from rc_offline.base_models.mjspec import reference_model

        return (float(reference_model(robot.base).opt.timestep),
                BASE_DYNAMICS[robot.base].frame_skip)
    return float(robot.timestep), int(robot.frame_skip)


def fps_of(robot: AnyRobotCard) -> int:
    """Frames per second of a robot's control loop: 1 / (timestep * frame_skip)."""
    if card_family(robot) == "reacher":
        fps = 1.0 / robot.control_dt
    else:
        timestep, frame_skip = control_step(robot)
        fps = 1.0 / (timestep * frame_skip)
    if abs(fps - round(fps)) > 1e-6:
        raise RcOfflineError(f"robot card {robot.name!r}: control rate {fps:.4f} Hz is not an "
                             "integer; LeRobot needs integer fps (change timestep/frame_skip)")
    return int(round(fps))


def check_repo_id(repo_id: str) -> str:
    """``USER/NAME`` with no path tricks (``..``, absolute paths, backslashes)."""
    if (not isinstance(repo_id, str) or not _REPO_ID.match(repo_id) or ".." in repo_id
            or repo_id.endswith((".", ".git"))):
        raise RcOfflineError(f"repo id {repo_id!r} is not valid: use USER/NAME with letters, "
                             "digits, '-', '_' or '.' (no '..', no absolute paths)")
    return repo_id


def cards_of(metadata: dict) -> tuple[AnyRobotCard, AnyTaskCard]:
    """Robot and task cards from transition metadata (card dicts or card names)."""
    out = []
    for key, load, from_dict in (("robot", load_robot, robot_from_dict),
                                 ("task", load_task, task_from_dict)):
        value = metadata.get(key)
        if value is None:
            raise RcOfflineError(f"transitions metadata has no {key!r} card; fill "
                                 f"metadata[{key!r}] with rc_offline.cards.card_dict(...)")
        out.append(from_dict(value, f"<metadata {key}>") if isinstance(value, dict)
                   else load(value))
    return out[0], out[1]


def default_repo_id(out_dir: Path) -> str:
    return f"local/{Path(out_dir).name}"


# ---------------------------------------------------------------------------------------
# Lock and temp dir


def lock_path(out_dir: Path) -> Path:
    return out_dir.parent / f".{out_dir.name}.lock"


_HELD: set[Path] = set()


@contextlib.contextmanager
def writer_lock(out_dir: Path) -> Iterator[Path]:
    """Hold ``.NAME.lock`` beside ``out_dir``; refuse if a live process holds it.

    Re-entrant within one process (``collect`` holds it across rollout and write).
    """
    path = lock_path(Path(out_dir).absolute())
    if path in _HELD:
        yield path
        return
    # folders made for the lock go again if nothing was written in them (a refused command
    # leaves no empty datasets/ behind); deepest first
    created = [p for p in (path.parent, *path.parent.parents) if not p.exists()]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # e.g. --out under a regular file, or a read-only file system
        raise RcOfflineError(f"{out_dir}: cannot create the output directory "
                             f"({err.strerror or err.__class__.__name__}); choose a writable "
                             f"--out{_or_fix(err)}") from None
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = lock_pid(path)
            if pid and pid_alive(pid):
                raise RcOfflineError(
                    f"{out_dir}: another writer (pid {pid}) is writing this dataset; wait for "
                    f"it to finish, or delete {path} if that process is not rc-offline") from None
            path.unlink(missing_ok=True)  # stale lock of a crashed writer
            continue
        except OSError as err:
            raise RcOfflineError(f"{out_dir}: cannot write in {path.parent} "
                                 f"({err.strerror or err.__class__.__name__}); choose a "
                                 f"writable --out{_or_fix(err)}") from None
        try:
            with writing(out_dir), os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
        except BaseException:
            path.unlink(missing_ok=True)  # a lock without its pid would block the next writer
            raise
        break
    else:
        raise RcOfflineError(f"{path}: cannot take the writer lock; delete it and retry")
    _HELD.add(path)
    try:
        yield path
    finally:
        _HELD.discard(path)
        path.unlink(missing_ok=True)
        for folder in created:
            try:
                folder.rmdir()  # only if empty
            except OSError:
                break


def _or_fix(err: OSError) -> str:
    """``' or FIX'`` for an error where another --out is not the only way out (a full disk
    can be freed), else ''."""
    code = write_errno(err)
    return f" or {fix_for(code)}" if code in (errno.ENOSPC, errno.EDQUOT, errno.EIO) else ""


def _remove_stale_partials(out_dir: Path) -> None:
    """Delete ``.NAME.partial-PID`` dirs left by writers that were killed (SIGKILL)."""
    for p in out_dir.parent.glob(f".{out_dir.name}.partial-*"):
        pid = p.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into KeyboardInterrupt while writing, so cleanup runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------------------------
# Episode layout checks


def episode_bounds(t: Transitions, layout: WorldLayout = REACHER_LAYOUT) -> np.ndarray:
    """Start offsets of each episode plus the total length: shape (E + 1,).

    Episodes must be contiguous runs of ``episode_index`` with ``frame_index`` 0, 1, ...;
    observations and actions as wide as ``layout`` says, signals (if any) one per name.
    """
    n = len(t)
    if n == 0:
        raise RcOfflineError("no transitions to write (0 frames); collect at least one episode")
    ep = np.asarray(t.episode_index)
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    bounds = np.r_[starts, n]
    if np.unique(ep).size != starts.size:
        raise RcOfflineError("transitions: episodes are not contiguous (an episode_index "
                             "appears in two runs); sort transitions by episode first")
    expected = np.arange(n) - np.repeat(starts, np.diff(bounds))
    if not np.array_equal(np.asarray(t.frame_index), expected):
        raise RcOfflineError("transitions: frame_index must count 0, 1, ... within each episode")
    widths = [("observation", layout.obs_dim), ("action", layout.act_dim),
              ("next_observation", layout.obs_dim)]
    if t.signals is not None:
        if not layout.signal_names:
            raise RcOfflineError(f"transitions: signals given, but a {layout.family} world has "
                                 "no reward signals; set signals=None")
        widths.append(("signals", len(layout.signal_names)))
    for name, width in widths:
        shape = np.shape(getattr(t, name))
        if shape != (n, width):
            raise RcOfflineError(f"transitions: {name} has shape {shape}, expected ({n}, {width})"
                                 f" (the {layout.family} layout of the robot card)")
    for name in ("reward", "done", "truncated"):
        if np.shape(getattr(t, name)) != (n,):
            raise RcOfflineError(f"transitions: {name} has shape {np.shape(getattr(t, name))}, "
                                 f"expected ({n},)")
    return bounds


# ---------------------------------------------------------------------------------------
# rc-offline metadata and dataset card


def rc_metadata(t: Transitions, robot: AnyRobotCard, task: AnyTaskCard, task_text: str,
                layout: WorldLayout | None = None) -> dict:
    from rc_offline import __version__

    # returns of the rewards as stored (float32), so they match what a loader recomputes
    stored = dataclasses.replace(t, reward=np.asarray(t.reward, np.float32))
    returns = stored.episode_returns()
    known = {"robot", "task", "policy", "seed", "rc_offline_version", "version"}
    layout = layout or layout_of(robot, task)
    meta = {
        "format": RC_META_FORMAT,
        "robot": card_dict(robot),
        "task": card_dict(task),
        "task_text": task_text,
        "policy": t.metadata.get("policy"),
        "seed": t.metadata.get("seed"),
        "rc_offline_version": t.metadata.get("rc_offline_version",
                                             t.metadata.get("version", __version__)),
        "observation_names": list(layout.observation_names),
        "action_names": list(layout.action_names),
        "episodes": int(returns.size),
        "frames": len(t),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "extra": {k: v for k, v in t.metadata.items() if k not in known},
    }
    if layout.signal_names:  # reacher metadata stays as it was
        meta["family"] = layout.family
        meta["signal_names"] = list(layout.signal_names) if t.signals is not None else []
    return meta


def card_description(meta: dict) -> str:
    """Markdown of the dataset card's description: robot, task, policy, episodes, returns."""
    robot, task = meta["robot"], meta["task"]
    lines = [
        "A state-only offline RL dataset written by rc-offline, for transferring policies "
        "across robots and tasks by reward compensation.",
        "",
        f"- **Robot:** `{robot['name']}` - {robot['description']}",
        f"- **Task:** `{task['name']}` - {task['description']}",
        f"- **Behaviour policy:** `{meta.get('policy')}` (seed {meta.get('seed')})",
        f"- **Episodes:** {meta['episodes']} ({meta['frames']} transitions)",
        f"- **Return:** mean {meta['return_mean']:.3f}, std {meta['return_std']:.3f}, "
        f"min {meta['return_min']:.3f}, max {meta['return_max']:.3f}",
        f"- **rc-offline version:** {meta.get('rc_offline_version')}",
        *([f"- **Signals:** `{SIGNALS_FEATURE}` ({', '.join(meta['signal_names'])}): the "
           "reward of any task for this base recomputes from them and the action"]
          if meta.get("signal_names") else []),
        *([f"- **Cameras:** {', '.join(meta['cameras']['names'])} "
           f"({meta['cameras']['size']}x{meta['cameras']['size']} {VIDEO_CODEC} video, goal "
           "marked by a disc of the task's success radius)"] if meta.get("cameras") else []),
        "",
        "The robot card, task card, behaviour policy and seed are in "
        f"[{RC_META_PATH}]({RC_META_PATH}).",
        "",
        "```yaml",
        "robot: " + json.dumps(robot),
        "task: " + json.dumps(task),
        "```",
    ]
    return "\n".join(lines)


CARD_TAGS = ["rc-offline", "offline-rl", "reacher", "mujoco"]


def card_tags(meta: dict) -> list[str]:
    """Hub tags of a dataset: :data:`CARD_TAGS` for a reacher, else its family and base."""
    robot = meta.get("robot") if isinstance(meta.get("robot"), dict) else {}
    if "base" not in robot:
        return CARD_TAGS
    return ["rc-offline", "offline-rl", "locomotion", "mujoco", str(robot["base"])]


def dataset_card(info: Any, meta: dict, repo_id: str):
    """The LeRobot dataset card (``huggingface_hub.DatasetCard``) with our description."""
    from lerobot.datasets.utils import create_lerobot_dataset_card

    return create_lerobot_dataset_card(tags=card_tags(meta), dataset_info=info,
                                       license="apache-2.0",
                                       repo_id=repo_id, dataset_description=card_description(meta))


def read_rc_metadata(root: Path, *, missing_ok: bool = False) -> dict | None:
    """``meta/rc_offline.json``; ``None`` where it is missing and ``missing_ok``."""
    path = Path(root) / RC_META_PATH
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        if missing_ok:
            return None
        raise RcOfflineError(
            f"{path}: missing, so the robot and task cards are unknown; name them "
            f"(transfer --source-robot CARD --source-task CARD) or write them in with "
            f"rc-offline annotate {root} --robot CARD --task CARD") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RcOfflineError(f"{path}: unreadable ({err.__class__.__name__}); rewrite the "
                             "dataset") from None
    if not isinstance(meta, dict):
        raise RcOfflineError(f"{path}: expected a JSON object, got {type(meta).__name__}; "
                             "rewrite it with rc-offline annotate --overwrite")
    return meta


# ---------------------------------------------------------------------------------------
# Writers


def _episode_columns(t: Transitions, bounds: np.ndarray, fps: int, task_index: int
                     ) -> dict[str, np.ndarray]:
    """All columns of the frame table, as lerobot's save_episode would produce them."""
    n = len(t)
    lengths = np.diff(bounds)
    frame_index = np.arange(n, dtype=np.int64) - np.repeat(bounds[:-1], lengths)
    signals = {} if t.signals is None else {
        SIGNALS_FEATURE: np.ascontiguousarray(t.signals, dtype=np.float32)}
    return {
        "observation.state": np.ascontiguousarray(t.observation, dtype=np.float32),
        "action": np.ascontiguousarray(t.action, dtype=np.float32),
        "next.observation.state": np.ascontiguousarray(t.next_observation, dtype=np.float32),
        "next.reward": np.asarray(t.reward, dtype=np.float32),
        "next.done": np.asarray(t.done, dtype=bool),
        "next.truncated": np.asarray(t.truncated, dtype=bool),
        **signals,
        # lerobot: timestamp = frame_index / fps (a Python float), stored as float32
        "timestamp": (frame_index / fps).astype(np.float32),
        "frame_index": frame_index,
        "episode_index": np.repeat(np.arange(lengths.size, dtype=np.int64), lengths),
        "index": np.arange(n, dtype=np.int64),
        "task_index": np.full(n, task_index, dtype=np.int64),
    }


def _arrow_table(columns: dict[str, np.ndarray], lo: int, hi: int, schema):
    import pyarrow as pa

    arrays = []
    for field in schema:
        col = columns[field.name][lo:hi]
        if col.ndim == 2:
            flat = pa.array(col.reshape(-1), type=field.type.value_type)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, col.shape[1]))
        else:
            arrays.append(pa.array(col, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def _write_bulk(ds, t: Transitions, bounds: np.ndarray, task_text: str,
                progress: Callable[[int], None] | None) -> None:
    """Frames as whole Arrow tables per data file; metadata through lerobot's metadata API."""
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import compute_episode_stats
    from lerobot.datasets.feature_utils import get_hf_features_from_features
    from lerobot.datasets.utils import update_chunk_file_indices

    meta = ds.meta
    meta.save_episode_tasks([task_text])
    columns = _episode_columns(t, bounds, meta.fps, meta.get_task_index(task_text))
    schema = get_hf_features_from_features(meta.features).arrow_schema
    lengths = np.diff(bounds)

    # Split episodes into data files below data_files_size_in_mb (uncompressed estimate, as
    # conservative as lerobot's running estimate from the compressed size).
    bytes_per_frame = sum(c.itemsize * (c.shape[1] if c.ndim == 2 else 1)
                          for c in columns.values())
    max_frames = max(1, int(meta.data_files_size_in_mb * 1024 * 1024 / bytes_per_frame))
    chunk_idx, file_idx = 0, 0
    file_of_episode = np.zeros(lengths.size, dtype=np.int64)
    files: list[tuple[int, int, int, int]] = []  # chunk, file, first episode, end episode
    first, frames = 0, 0
    for e, length in enumerate(lengths):
        if frames and frames + length > max_frames:
            files.append((chunk_idx, file_idx, first, e))
            chunk_idx, file_idx = update_chunk_file_indices(chunk_idx, file_idx, meta.chunks_size)
            first, frames = e, 0
        frames += length
        file_of_episode[e] = len(files)
    files.append((chunk_idx, file_idx, first, lengths.size))

    for chunk, file, e0, e1 in files:
        path = ds.root / meta.data_path.format(chunk_index=chunk, file_index=file)
        path.parent.mkdir(parents=True, exist_ok=True)
        table = _arrow_table(columns, int(bounds[e0]), int(bounds[e1]), schema)
        pq.write_table(table, path, compression="snappy", use_dictionary=True)

    stat_keys = [k for k in meta.features if meta.features[k]["dtype"] not in ("string",)]
    for e, length in enumerate(lengths):
        lo, hi = int(bounds[e]), int(bounds[e + 1])
        episode = {k: columns[k][lo:hi] for k in stat_keys}
        # lerobot's buffer holds timestamps as Python floats, so its stats are float64 ones
        episode["timestamp"] = episode["frame_index"] / meta.fps
        stats = compute_episode_stats(episode, meta.features)
        chunk, file, _, _ = files[file_of_episode[e]]
        meta.save_episode(e, int(length), [task_text], stats, {
            "data/chunk_index": chunk, "data/file_index": file,
            "dataset_from_index": lo, "dataset_to_index": hi})
        if progress is not None:
            progress(1)


def _write_per_frame(ds, t: Transitions, bounds: np.ndarray, task_text: str,
                     progress: Callable[[int], None] | None,
                     frames: FrameSource | None = None) -> None:
    """LeRobot's recording path: add_frame per frame, save_episode per episode (~1 ms/frame);
    camera images from ``frames`` join each frame as it is added."""
    obs = np.asarray(t.observation, np.float32)
    act = np.asarray(t.action, np.float32)
    nxt = np.asarray(t.next_observation, np.float32)
    rew = np.asarray(t.reward, np.float32)
    done, trunc = np.asarray(t.done, bool), np.asarray(t.truncated, bool)
    sig = None if t.signals is None else np.asarray(t.signals, np.float32)
    for e in range(bounds.size - 1):
        for i in range(int(bounds[e]), int(bounds[e + 1])):
            frame = {"observation.state": obs[i], "action": act[i],
                     "next.observation.state": nxt[i], "next.reward": rew[i:i + 1],
                     "next.done": done[i:i + 1], "next.truncated": trunc[i:i + 1],
                     "task": task_text}
            if sig is not None:
                frame[SIGNALS_FEATURE] = sig[i]
            if frames is not None:
                frame.update({IMAGE_PREFIX + k: v for k, v in frames.frame(i).items()})
            ds.add_frame(frame)
        ds.save_episode()
        if progress is not None:
            progress(1)


def write_dataset(transitions: Transitions, out_dir: str | Path, repo_id: str | None = None,
                  task_text: str | None = None, overwrite: bool = False, *,
                  writer: str = "bulk", progress: Callable[[int], None] | None = None,
                  frames: FrameSource | None = None) -> Path:
    """Write ``transitions`` as a LeRobot v3.0 dataset at ``out_dir``; returns the path.

    ``task_text`` defaults to the task card's description. ``writer`` is ``"bulk"`` (whole
    columns, fast) or ``"lerobot"`` (lerobot's per-frame ``add_frame``/``save_episode``).
    ``progress(k)`` is called as episodes are stored. Nothing appears at ``out_dir`` unless
    the whole dataset was written; an interrupted write (KeyboardInterrupt, SIGTERM, error)
    removes its partial files and re-raises. ``frames`` adds its cameras as video features
    (written through LeRobot's recording path whatever ``writer`` says).
    """
    if writer not in ("bulk", "lerobot"):
        raise ValueError(f"writer must be 'bulk' or 'lerobot', got {writer!r}")
    out_dir = Path(out_dir).absolute()
    robot, task = cards_of(transitions.metadata)
    layout = layout_of(robot, task)
    fps = fps_of(robot)
    task_text = task_text or task.description
    if repo_id is not None:  # a user's repo id: no path tricks (collect/import --repo-id)
        check_repo_id(repo_id)
    repo_id = repo_id or default_repo_id(out_dir)
    bounds = episode_bounds(transitions, layout)
    features = dataset_features(layout, signals=transitions.signals is not None)
    # writing() is outside the try below: its cleanup has run (and freed the space) by the
    # time an OS error becomes the one line
    with writer_lock(out_dir), sigterm_as_interrupt(), writing(out_dir, AGAIN):
        check_free(out_dir, overwrite)
        _remove_stale_partials(out_dir)
        tmp = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        ds = None
        try:
            quiet_lerobot()
            ds = _create(repo_id, fps, tmp, robot.name, frames, int(np.diff(bounds).max()),
                         features)
            if writer == "bulk" and frames is None:
                _write_bulk(ds, transitions, bounds, task_text, progress)
            else:
                _write_per_frame(ds, transitions, bounds, task_text, progress, frames)
            ds.finalize()
            _stable_stats(tmp, ds.meta.features)
            meta = rc_metadata(transitions, robot, task, task_text, layout)
            if frames is not None:
                meta["cameras"] = {"names": list(frames.cameras), "size": frames.size,
                                   "codec": VIDEO_CODEC}
            (tmp / RC_META_PATH).write_text(json.dumps(meta, indent=2) + "\n")
            dataset_card(ds.meta.info, meta, repo_id).save(tmp / "README.md")
            _replace(tmp, out_dir)
        except BaseException:  # Ctrl-C, SIGTERM, errors: leave nothing half-written
            if ds is not None:  # flush lerobot's buffers now, or its __del__ writes into tmp later
                with contextlib.suppress(Exception):
                    ds.finalize()
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return out_dir


def _create(repo_id: str, fps: int, root: Path, robot_type: str, frames: FrameSource | None,
            max_episode: int, features: dict[str, dict]):
    """``LeRobotDataset.create`` with ``features``: state-only, or with the cameras of
    ``frames`` as videos."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if frames is None:
        return LeRobotDataset.create(repo_id, fps=fps, features=features, root=root,
                                     robot_type=robot_type, use_videos=False)
    import av
    from lerobot.configs.video import RGBEncoderConfig

    # LeRobot's encoder threads hand FFmpeg's log back to its own stderr printer, which
    # would print x264's statistics for every episode
    av.logging.set_libav_level(av.logging.ERROR)
    features = {**features, **image_features(frames.cameras, frames.size)}
    # the encoder queue holds a whole episode: LeRobot drops frames when its queue is full
    return LeRobotDataset.create(
        repo_id, fps=fps, features=features, root=root, robot_type=robot_type,
        use_videos=True, streaming_encoding=True, encoder_queue_maxsize=max_episode + 1,
        encoder_threads=1, rgb_encoder=RGBEncoderConfig(vcodec=VIDEO_CODEC,
                                                        preset=VIDEO_PRESET))


def _stable_stats(root: Path, features: dict) -> None:
    """Rewrite ``meta/stats.json`` with its keys in feature order.

    lerobot aggregates episode stats over a ``set`` of keys, so their order in the file
    changes with the process's hash seed; in feature order, the same transitions give the
    same bytes. The values are untouched (JSON floats round-trip exactly).
    """
    from lerobot.utils.io_utils import write_json

    path = root / "meta" / "stats.json"
    if not path.exists():
        return
    stats = json.loads(path.read_text())
    rank = {k: i for i, k in enumerate(features)}
    write_json({k: stats[k] for k in sorted(stats, key=lambda k: (rank.get(k, len(rank)), k))},
               path)


def check_free(out_dir: Path, overwrite: bool) -> None:
    """Refuse an existing output unless ``overwrite``."""
    if Path(out_dir).exists() and not overwrite:
        raise RcOfflineError(f"{out_dir}: already exists; pass --overwrite to replace it or "
                             "choose another --out")


def _replace(tmp: Path, out_dir: Path) -> None:
    """Rename ``tmp`` to ``out_dir``, moving an existing ``out_dir`` aside first."""
    old = None
    if out_dir.exists() or out_dir.is_symlink():
        old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out_dir, old)
    try:
        os.replace(tmp, out_dir)
    except BaseException:
        if old is not None:  # put the replaced dataset back: --overwrite never loses it
            os.replace(old, out_dir)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
