"""Collect throughput with camera views: ``rc-offline collect --camera`` end to end.

Runs, in this order, in one process (imports outside the timings):

1. state-only collection (rollout + bulk write), the figure a camera must not slow down;
2. rendering alone: the camera views of the same frames, no writing;
3. the whole camera collection as ``rc-offline collect --camera NAME`` runs it: rollout with
   poses, rendering, LeRobot's ``add_frame``/``save_episode`` with its streaming h264
   encoder; then the dataset is read back through ``LeRobotDataset`` (PyAV) as a check.

Frames/s are frames of the dataset per second of wall time. The load average is printed
before and after: other processes on the machine slow every figure down.

    .venv/bin/python benchmarks/bench_collect_camera.py [--episodes 100] [--size 128] \
        [--camera top]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.envs.render import use_egl  # noqa: E402

use_egl()  # before the first import of mujoco

import torch  # noqa: E402

from rc_offline.cards import load_task  # noqa: E402
from rc_offline.data.lerobot_io import write_dataset  # noqa: E402
from rc_offline.envs.render import DatasetFrames, PoseRenderer  # noqa: E402
from rc_offline.envs.rollout import rollout_transitions, rollout_with_poses  # noqa: E402


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="arm1")
    p.add_argument("--task", default="euclid")
    p.add_argument("--policy", default="mixed")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--camera", nargs="+", default=["top"])
    args = p.parse_args()
    torch.set_num_threads(1)
    from rc_offline.data._lerobot import quiet_lerobot

    quiet_lerobot()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"load average before: {load()}")
    goal = load_task(args.task).success_threshold
    tmp = Path(tempfile.mkdtemp(prefix="bench-camera-"))
    try:
        start = time.perf_counter()
        t = rollout_transitions(args.robot, args.task, args.policy, args.episodes, seed=0)
        write_dataset(t, tmp / "state-only")
        state_s = time.perf_counter() - start
        frames = len(t)
        print(f"state-only collect: {frames} frames in {state_s:.2f} s "
              f"({frames / state_s:,.0f} frames/s)")

        _, qpos = rollout_with_poses(args.robot, args.task, args.policy, args.episodes, seed=0)
        with PoseRenderer(args.robot, args.camera, args.size, goal) as renderer:
            start = time.perf_counter()
            for i in range(frames):
                renderer.render(qpos[i])
            render_s = time.perf_counter() - start
        print(f"render only ({'+'.join(args.camera)}, {args.size}x{args.size}): {frames} "
              f"frames in {render_s:.2f} s ({frames / render_s:,.0f} frames/s)")

        start = time.perf_counter()
        renderer = PoseRenderer(args.robot, args.camera, args.size, goal)
        try:
            t, qpos = rollout_with_poses(args.robot, args.task, args.policy, args.episodes,
                                         seed=0)
            write_dataset(t, tmp / "camera", frames=DatasetFrames(renderer, qpos))
        finally:
            renderer.close()
        camera_s = time.perf_counter() - start
        print(f"camera collect (rollout + render + LeRobot video write): {frames} frames in "
              f"{camera_s:.2f} s = {frames / camera_s:,.0f} frames/s; target >= 100 frames/s: "
              f"{'reached' if frames / camera_s >= 100 else 'NOT reached'}")

        ds = LeRobotDataset("local/camera", root=tmp / "camera", video_backend="pyav")
        key = f"observation.images.{args.camera[0]}"
        last = ds[len(ds) - 1][key]
        print(f"read back through LeRobotDataset: {len(ds)} frames, {key} {tuple(last.shape)}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after: {load()}")


if __name__ == "__main__":
    main()
