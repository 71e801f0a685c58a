"""One run = one directory: resolved config, metrics CSV, safetensors checkpoint, summary.

A run in progress lives in ``NAME.partial/``; only a finished run is renamed to ``NAME/``, so
a directory without ``.partial`` is always complete, and ``--resume NAME.partial`` continues.
Checkpoints are safetensors + JSON: nothing is ever unpickled.

Every write here is whole or not at all (temp file + rename, or a metrics row cut back on
failure), and an OS error of a write (disk full, read-only, ...) leaves as the one-line
:class:`~rc_offline.errors.WriteError` naming the file; ``transfer`` adds how to resume.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
from pathlib import Path

import torch
import yaml
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from rc_offline.agents.sac import SAC, SACConfig
from rc_offline.errors import RcOfflineError, WriteError, fix_for, write_errno, writing
from rc_offline.locks import lock_pid, pid_alive
from rc_offline.transfer.selection import DISCARDED

PARTIAL = ".partial"
CHECKPOINT = "checkpoint.safetensors"
CHECKPOINT_META = "checkpoint.json"
META_KEY = "rc_offline"  # safetensors header entry holding the checkpoint's JSON metadata


# what a run's files should be written again with, until `transfer` says better (resume)
RUN_AGAIN = "run the transfer again"


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with writing(path, RUN_AGAIN):
        try:
            tmp.write_text(text)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)  # no stray temp file, and its space back
            raise


def live_writer(run: Path) -> int:
    """pid of a live process other than this one named by ``run/.lock``, else 0."""
    pid = lock_pid(Path(run) / ".lock")
    if pid <= 0 or pid == os.getpid() or not pid_alive(pid):
        return 0  # none, ours, or a crashed writer's stale lock
    return pid


def _refuse_live(run: Path) -> None:
    pid = live_writer(run)
    if pid:
        raise RcOfflineError(f"{run}: run directory is being written by pid {pid}; wait for "
                             "it to finish or stop it first")


def finished_path(path: Path) -> Path:
    return path.with_name(path.name[: -len(PARTIAL)]) if path.name.endswith(PARTIAL) else path


class RunDirectory:
    """Writes (and reopens) one run directory."""

    def __init__(self, path: Path):
        self.path = Path(path)

    @classmethod
    def create(cls, out: Path, overwrite: bool = False) -> RunDirectory:
        out = finished_path(Path(out))
        partial = out.with_name(out.name + PARTIAL)
        for existing in (out, partial):
            if existing.exists():
                if not overwrite:
                    hint = ("use --resume " + str(partial)) if existing == partial else \
                        "use --overwrite or another --out"
                    raise RcOfflineError(f"{existing}: run directory exists; {hint}")
                _refuse_live(existing)
                shutil.rmtree(existing)
        try:
            partial.mkdir(parents=True)
        except OSError as err:
            code = write_errno(err)
            fix = f"; {fix_for(code)}, then {RUN_AGAIN}" if code else ""
            raise RcOfflineError(f"{partial}: cannot create run directory ({err.strerror})"
                                 f"{fix}") from None
        try:
            _write_lock(partial)
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)  # nothing but the lock was in it
            raise
        return cls(partial)

    @classmethod
    def reopen(cls, path: Path) -> RunDirectory:
        path = Path(path)
        if not path.name.endswith(PARTIAL) and path.with_name(path.name + PARTIAL).exists():
            path = path.with_name(path.name + PARTIAL)
        if not (path / "config.yaml").exists():
            raise RcOfflineError(f"{path}: not a run directory (no config.yaml); nothing to resume")
        if not path.name.endswith(PARTIAL):
            raise RcOfflineError(f"{path}: run already finished; nothing to resume")
        _refuse_live(path)
        run = cls(path)
        run.read_config()  # a damaged config.yaml fails here, before anything is written
        _write_lock(path)  # this process writes it from now on
        return run

    # -- config -------------------------------------------------------------------------
    def write_config(self, config: dict) -> None:
        _atomic_write_text(self.path / "config.yaml", yaml.safe_dump(config, sort_keys=False))

    def write_json(self, name: str, data: dict) -> None:
        """An extra JSON file of the run (e.g. diagnostics.json), written atomically."""
        _atomic_write_text(self.path / name, json.dumps(data, indent=2))

    def read_config(self) -> dict:
        from rc_offline.config import read_yaml

        return read_yaml(self.path / "config.yaml")  # one line for bad YAML / not a mapping

    # -- metrics ------------------------------------------------------------------------
    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.csv"

    def append_metrics(self, row: dict) -> None:
        """One row (and the header, for the first), fsynced; a row the disk could not take
        is cut off again, so metrics.csv never ends in half a row."""
        new = not self.metrics_path.exists()
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)
        with writing(self.metrics_path, RUN_AGAIN):
            _append_whole(self.metrics_path, text.getvalue().encode())

    def _metric_rows(self) -> list[dict[str, str]]:
        if not self.metrics_path.exists():
            return []
        with self.metrics_path.open() as fh:
            return list(csv.DictReader(fh))

    def last_metrics(self) -> dict[str, float | None]:
        """The last metrics.csv row, numbers as floats ({} if none)."""
        rows = self._metric_rows()
        return {k: float(v) if v else None for k, v in rows[-1].items()} if rows else {}

    def truncate_metrics(self, updates: int) -> None:
        """Drop rows logged after the checkpoint a resumed run continues from (in one atomic
        replace: a full disk here must not lose the rows before the checkpoint)."""
        if not self.metrics_path.exists():
            return
        keep = [r for r in self._metric_rows() if int(r["updates"]) <= updates]
        if not keep:
            self.metrics_path.unlink()
            return
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=list(keep[0]))
        writer.writeheader()
        writer.writerows(keep)
        _atomic_write_text(self.metrics_path, text.getvalue())

    # -- checkpoint -----------------------------------------------------------------------
    def save_checkpoint(self, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        """Atomic: tensors and metadata (in the safetensors header) are one file, replaced in
        one step, so a crash mid-save leaves the previous checkpoint intact and never pairs
        new tensors with old metadata. ``checkpoint.json`` is a readable copy of the header."""
        tmp = self.path / (CHECKPOINT + ".tmp")
        # safetensors' error for a full disk is a SafetensorError with the errno in its text
        with writing(self.path / CHECKPOINT, RUN_AGAIN):
            try:
                save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()},
                          str(tmp), metadata={META_KEY: json.dumps(meta)})
                os.replace(tmp, self.path / CHECKPOINT)
            except BaseException:
                tmp.unlink(missing_ok=True)  # the last good checkpoint stays as it was
                raise
        _atomic_write_text(self.path / CHECKPOINT_META, json.dumps(meta))

    def load_checkpoint(self) -> tuple[dict[str, torch.Tensor], dict]:
        return load_checkpoint(self.path)

    # -- finish ---------------------------------------------------------------------------
    def finish(self, summary: dict) -> Path:
        self.write_json("summary.json", summary)
        (self.path / ".lock").unlink(missing_ok=True)
        final = finished_path(self.path)
        if final != self.path:
            with writing(final, RUN_AGAIN):
                if final.exists():
                    shutil.rmtree(final)
                os.replace(self.path, final)
            self.path = final
        return final


def _write_lock(run: Path) -> None:
    """``run/.lock`` holding this process's pid (who writes the run)."""
    _atomic_write_text(run / ".lock", str(os.getpid()))


def _append_whole(path: Path, data: bytes) -> None:
    """Append ``data`` to ``path`` and fsync, or leave the file as it was: unbuffered, so a
    failed write leaves nothing queued that a later close would try again."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        end = os.fstat(fd).st_size
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except BaseException:
            with contextlib.suppress(OSError):  # if even this fails, resume drops the row
                os.ftruncate(fd, end)
            raise
    finally:
        os.close(fd)


def load_checkpoint(run: Path) -> tuple[dict[str, torch.Tensor], dict]:
    """Tensors and metadata of a run's checkpoint; refuses anything that is not safetensors."""
    return _read_checkpoint(Path(run), tensors=True)


def load_checkpoint_meta(run: Path) -> dict:
    """The metadata of a run's checkpoint (its safetensors header only, no tensors read)."""
    return _read_checkpoint(Path(run), tensors=False)[1]


def unprefixed(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """The checkpoint tensors under ``prefix``, named without it."""
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


def load_policy(run: Path, device: str = "cpu", discarded: bool = False) -> SAC:
    """The trained policy of a run directory (safetensors only): what the commands that take
    ``run:PATH`` hand the world layer as its ``RunLoader``. ``discarded``: the learned final
    actor the do-no-harm rule turned down for the start (refused where it kept the final)."""
    tensors, meta = load_checkpoint(Path(run))
    hp = meta.get("agent") or {}
    config = SACConfig(**{k: tuple(v) if k == "hidden_sizes" else v
                          for k, v in hp.get("config", {}).items()})
    agent = SAC(hp["obs_dim"], hp["act_dim"], config, device=device)
    state = unprefixed(tensors, "agent.")
    if discarded:
        turned_down = unprefixed(tensors, DISCARDED)
        if not turned_down:
            raise RcOfflineError(f"{run}: no discarded policy (the run ended with its final "
                                 "actor, or chose before discarded actors were kept)")
        state.update(turned_down)
    agent.load_state_dict(state)
    return agent


def _read_checkpoint(run: Path, tensors: bool) -> tuple[dict[str, torch.Tensor], dict]:
    path = run / CHECKPOINT if run.is_dir() else run
    meta_path = path.with_name(CHECKPOINT_META)
    if not path.exists():
        raise RcOfflineError(f"{run}: no {CHECKPOINT}; is this a run directory?")
    try:
        with safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
        loaded = load_file(str(path)) if tensors else {}
    except (SafetensorError, OSError, ValueError) as err:
        raise RcOfflineError(f"{path}: not a safetensors checkpoint ({err}); refusing to load it")\
            from None
    try:
        if META_KEY in header:  # written with the tensors, in the same atomic replace
            meta = json.loads(header[META_KEY])
        else:  # checkpoints from before the header held the metadata
            meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise RcOfflineError(f"{path}: its metadata is not valid JSON; the checkpoint is "
                             "damaged") from None
    return loaded, meta


# -- policy videos ------------------------------------------------------------------------
VIDEO_EPISODES = 3  # evaluation episodes in a policy video, one after the other
VIDEO_SIZE = 128  # pixels, square: small enough to cost well under a second here
VIDEO_CAMERA = "top"


def video_stem(robot_name: str, task_name: str) -> str:
    """``policy-ROBOT-TASK``: the file names of a run's video and still frame of one world."""
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "-", f"policy-{robot_name}-{task_name}")


def write_policy_video(run: Path, policy, robot, task, episodes: int = VIDEO_EPISODES,
                       size: int = VIDEO_SIZE) -> dict:
    """``policy-ROBOT-TASK.mp4`` (the first ``episodes`` evaluation episodes of ``policy``,
    seen from the top camera, the goal marked by a disc of the task's success radius; a
    locomotion robot: its first evaluation episode, up to 300 steps, from a camera tracking
    its torso) and ``policy-ROBOT-TASK.png`` (the last frame of the first episode) in ``run``.

    Returns the two file names, the episodes, the size and the seconds spent.
    """
    import time

    from rc_offline.cards import load_robot, load_task
    from rc_offline.data.lerobot_io import fps_of
    from rc_offline.data.video import write_mp4, write_png
    from rc_offline.envs.evaluation import evaluation_poses
    from rc_offline.envs.layout import layout_of
    from rc_offline.envs.render import PoseRenderer

    start = time.perf_counter()
    robot, task = load_robot(robot), load_task(task)
    stem = video_stem(robot.name, task.name)
    if layout_of(robot, task).goal_conditioned:
        poses = evaluation_poses(policy, robot, task, episodes)
        with PoseRenderer(robot, [VIDEO_CAMERA], size, goal_radius=task.success_threshold) as r:
            frames = [r.render(q)[VIDEO_CAMERA] for q in poses.reshape(-1, poses.shape[-1])]
        still = frames[poses.shape[1] - 1]  # the end of the first episode
    else:  # a robot on the move: the first evaluation episode, a camera on its torso
        from rc_offline.envs.evaluation import EVAL_SEED
        from rc_offline.envs.locomotion.render import policy_frames

        frames = policy_frames(policy, robot, task, EVAL_SEED, size)
        still, episodes = frames[-1], 1
    with writing(Path(run) / f"{stem}.mp4", RUN_AGAIN):  # temp files: removed on failure
        write_mp4(frames, Path(run) / f"{stem}.mp4", fps_of(robot))
    with writing(Path(run) / f"{stem}.png", RUN_AGAIN):
        write_png(still, Path(run) / f"{stem}.png")
    return {"video": f"{stem}.mp4", "still": f"{stem}.png", "episodes": episodes,
            "size": size, "seconds": round(time.perf_counter() - start, 3)}


def final_policy_video(rundir: RunDirectory, run, summary: dict) -> None:
    """The video of a finished transfer run's policy on its target world, recorded in
    ``summary['policy_video']``; a machine that cannot render gets a warning, not a failed
    run (the policy is trained and saved either way)."""
    import sys

    from rc_offline.envs.evaluation import ActorPolicy

    try:
        video = write_policy_video(rundir.path, ActorPolicy(run.agent.act), run.robot, run.task)
    except WriteError:
        raise  # a full disk is not a missing renderer: the run fails, to be resumed
    except Exception as err:  # no renderer, no codec: the trained policy must not be lost
        reason = str(err) if isinstance(err, RcOfflineError) else \
            f"{err.__class__.__name__}: {str(err)[:160]}"
        print(f"rc-offline transfer: warning: no policy video ({reason})", file=sys.stderr)
        return
    video.pop("seconds")  # wall-clock: a resumed run's summary equals an uninterrupted one's
    summary["policy_video"] = video
