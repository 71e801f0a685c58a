"""Load throughput: LeRobot datasets into a TransitionBuffer, as whole columns (pyarrow).

Writes a dataset of random-action transitions (``--episodes`` x 50 steps), then times
``load_dataset`` cold (first call in the process: pyarrow/pandas imports included) and warm
(median of ``--repeats``), a 4-dataset load, and, for scale, LeRobotDataset's frame-by-frame
``__getitem__`` on the same files.

    .venv/bin/python benchmarks/bench_load.py [--episodes 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import torch  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--getitem-frames", type=int, default=2000)
    args = p.parse_args()
    torch.set_num_threads(1)

    from conftest import random_transitions

    from rc_offline.data.lerobot_io import write_dataset

    tmp = Path(tempfile.mkdtemp(prefix="bench-load-"))
    try:
        root = write_dataset(random_transitions(args.episodes, seed=0), tmp / "ds")
        from rc_offline.data.buffer import load_dataset

        start = time.perf_counter()
        buf = load_dataset(root)
        cold = time.perf_counter() - start
        warm = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            buf = load_dataset(root)
            warm.append(time.perf_counter() - start)
        start = time.perf_counter()
        multi = load_dataset([root] * 4)
        multi_s = time.perf_counter() - start

        gen = torch.Generator().manual_seed(0)
        start = time.perf_counter()
        for _ in range(1000):
            buf.sample(256, gen)
        sample_s = (time.perf_counter() - start) / 1000

        from rc_offline.data._lerobot import quiet_lerobot

        quiet_lerobot()
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        ds = LeRobotDataset("local/ds", root=root)
        k = min(args.getitem_frames, len(ds))
        start = time.perf_counter()
        for i in range(k):
            ds[i]
        getitem_s = time.perf_counter() - start
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    n, med = len(buf), statistics.median(warm)
    print(f"dataset: {args.episodes} episodes, {n} transitions, {os.cpu_count()} cores")
    print(f"load_dataset cold : {cold * 1e3:7.1f} ms = {n / cold:>12,.0f} transitions/s")
    print(f"load_dataset warm : {med * 1e3:7.1f} ms = {n / med:>12,.0f} transitions/s "
          f"(median of {args.repeats})")
    print(f"load_dataset x4   : {multi_s * 1e3:7.1f} ms = {len(multi) / multi_s:>12,.0f} "
          f"transitions/s ({len(multi)} transitions, tagged)")
    print(f"buffer.sample(256): {sample_s * 1e6:7.1f} us per batch")
    print(f"LeRobotDataset[i] : {k / getitem_s:>12,.0f} frames/s (frame by frame, {k} frames)")
    print(f"target >= 1M transitions/s (warm): {'met' if n / med >= 1e6 else 'MISSED'}")


if __name__ == "__main__":
    main()
