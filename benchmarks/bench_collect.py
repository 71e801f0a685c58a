"""Collect throughput: rc-offline's bulk LeRobot writer against LeRobot's per-frame writer.

One rollout (``rollout_transitions``, default arm1/euclid ``mixed``, 1000 episodes x 50
steps) is written twice, side by side, from the same Transitions: by ``write_dataset``
(frame table as whole Arrow tables, metadata and stats through lerobot's metadata API) and
by LeRobot's recording path (``add_frame`` per frame, ``save_episode`` per episode). Both
results are loaded back with ``LeRobotDataset`` and compared column by column.

    .venv/bin/python benchmarks/bench_collect.py [--episodes 1000] [--baseline-episodes N]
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

import numpy as np  # noqa: E402
import torch  # noqa: E402

from rc_offline.data.lerobot_io import write_dataset  # noqa: E402
from rc_offline.data.transitions import Transitions  # noqa: E402
from rc_offline.envs.rollout import rollout_transitions  # noqa: E402


def first_episodes(t: Transitions, n: int) -> Transitions:
    keep = t.episode_index < n
    fields = ("observation", "action", "next_observation", "reward", "done", "truncated",
              "episode_index", "frame_index")
    return Transitions(**{k: getattr(t, k)[keep] for k in fields}, metadata=t.metadata)


def timed_write(t: Transitions, out: Path, writer: str) -> float:
    start = time.perf_counter()
    write_dataset(t, out, writer=writer)
    return time.perf_counter() - start


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="arm1")
    p.add_argument("--task", default="euclid")
    p.add_argument("--policy", default="mixed")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--baseline-episodes", type=int, default=None,
                   help="episodes for the per-frame writer (default: all)")
    args = p.parse_args()
    torch.set_num_threads(1)
    from rc_offline.data._lerobot import quiet_lerobot

    quiet_lerobot()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # import outside the timings

    start = time.perf_counter()
    t = rollout_transitions(args.robot, args.task, args.policy, args.episodes, seed=0)
    rollout_s = time.perf_counter() - start
    base = t if args.baseline_episodes is None else first_episodes(t, args.baseline_episodes)

    tmp = Path(tempfile.mkdtemp(prefix="bench-collect-"))
    try:
        bulk_s = timed_write(t, tmp / "bulk", "bulk")
        frame_s = timed_write(base, tmp / "per-frame", "lerobot")
        a = LeRobotDataset("local/bulk", root=tmp / "bulk").hf_dataset.with_format("numpy")
        b = LeRobotDataset("local/per-frame", root=tmp / "per-frame").hf_dataset
        b = b.with_format("numpy")
        n = len(base)
        same = all(np.array_equal(a[:n][k], b[:n][k]) for k in b.column_names)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    frames, base_frames = len(t), len(base)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch threads 1")
    print(f"rollout  {args.robot}/{args.task} {args.policy}: {t.num_episodes} episodes, "
          f"{frames} frames in {rollout_s:.2f} s ({frames / rollout_s:,.0f} frames/s)")
    print(f"write    rc-offline bulk writer : {frames:>7} frames in {bulk_s:6.2f} s "
          f"= {frames / bulk_s:>9,.0f} frames/s ({1e3 * bulk_s / t.num_episodes:.1f} ms/episode)")
    print(f"write    LeRobot add_frame/save : {base_frames:>7} frames in {frame_s:6.2f} s "
          f"= {base_frames / frame_s:>9,.0f} frames/s "
          f"({1e3 * frame_s / base.num_episodes:.1f} ms/episode)")
    speedup = (frames / bulk_s) / (base_frames / frame_s)
    print(f"speed-up of the write: {speedup:.1f}x; same data through LeRobotDataset: {same}")
    total = rollout_s + bulk_s
    print(f"collect (rollout + bulk write): {total:.1f} s for {t.num_episodes} episodes "
          f"({frames / total:,.0f} frames/s); target <= 60 s: {'met' if total <= 60 else 'MISSED'}")
    print(f"collect with the per-frame writer (extrapolated): "
          f"{rollout_s + frame_s * frames / base_frames:.1f} s")


if __name__ == "__main__":
    main()
