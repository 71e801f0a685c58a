"""``rc-offline run --jobs 2`` against ``--jobs 1``: wall time of one tiny recipe, side by side.

The recipe (built in a temporary folder) has 2 target-only variants x 2 seeds = 4 real
transfer runs of ``--updates`` SAC updates each (no source dataset needed, so only the runs
are timed). Each run is its own process with one torch thread (OMP/MKL_NUM_THREADS=1). The
two settings alternate for ``--rounds`` rounds in one invocation (these machines are noisy);
the median per-round speed-up is reported. Each round also measures the machine's own
ceiling: the speed-up of two pure-Python busy loops run at once over one after the other
(1.0x would mean the two "cores" give no parallelism at all, e.g. shared with other work).

    .venv/bin/python benchmarks/bench_jobs.py [--updates 300] [--rounds 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.experiments.recipes import load_recipe  # noqa: E402
from rc_offline.experiments.runner import run_recipe  # noqa: E402


def tiny_recipe(root: Path, updates: int) -> Path:
    data = {"id": "bench", "title": "jobs benchmark", "description": "4 target-only runs",
            "algorithm": "single", "targets": [{"robot": "arm2", "task": "manhattan"}],
            "budgets": {"low_r": updates, "high_r": updates},
            "config": {"updates": updates, "eval_every": max(1, updates // 3),
                       "eval_episodes": 5},
            "seeds": 2,
            "variants": {"target": {"baseline": "target", "budget": "low_r"},
                         "target_b": {"baseline": "target", "budget": "high_r",
                                      "batch_size": 128}}}
    path = root / "bench.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


SPIN = "x = 0\nfor i in range(20_000_000):\n    x += i\n"


def ceiling() -> float:
    """Wall time of two busy loops in sequence over the two at once."""
    def spin(n: int) -> float:
        start = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - start

    return 2 * spin(1) / spin(2)


def timed(recipe: Path, runs: Path, jobs: int) -> float:
    loaded = load_recipe(recipe)
    start = time.perf_counter()
    result = run_recipe(loaded, runs, jobs=jobs, log=lambda line: None)
    wall = time.perf_counter() - start
    if result.failed or len(result.results) != 4:
        raise SystemExit(f"jobs {jobs}: runs failed: {[r.error for r in result.failed]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}; 4 runs x {args.updates} updates")
    rows: dict[int, list[float]] = {0: [], 1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="bench-jobs-") as tmp:
        recipe = tiny_recipe(Path(tmp), args.updates)
        for r in range(args.rounds):
            ceil = ceiling()
            rows[0].append(ceil)
            print(f"round {r}: machine ceiling (2 busy loops at once): {ceil:.2f}x", flush=True)
            for jobs in (1, 2):
                wall = timed(recipe, Path(tmp) / f"runs-{r}-{jobs}", jobs)
                rows[jobs].append(wall)
                print(f"round {r}: --jobs {jobs}: {wall:6.1f} s  ({4 / wall * 60:.1f} runs/min)",
                      flush=True)
    ratios = [a / b for a, b in zip(rows[1], rows[2], strict=True)]
    print(f"median --jobs 1: {statistics.median(rows[1]):.1f} s, --jobs 2: "
          f"{statistics.median(rows[2]):.1f} s; speed-up of --jobs 2: "
          f"{statistics.median(ratios):.2f}x (machine ceiling {statistics.median(rows[0]):.2f}x)")


if __name__ == "__main__":
    main()
