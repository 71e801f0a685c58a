"""End to end, the seed axis: ``rc-offline run`` of one variant's seeds in one
process against one process per seed, one after the other, side by side in one invocation.

Each setting runs the same recipe variant and seeds into its own fresh runs folder with
``--jobs 1``: ``alone`` is ``--seeds-per-process 1`` (today's rule: a process per run, one
torch thread), ``alone-2t`` the same with two threads per process, ``together`` puts all
seeds in one process with its default threads (the process's share of the cores: 2 here),
``together-1t`` the same with ``--threads 1``, ``together-glibc`` the default with glibc's
malloc untuned (``RC_OFFLINE_MALLOC=glibc``), ``together-nowatch`` the default with the
threads it starts with kept whatever the load (``RC_OFFLINE_NEIGHBOUR_WATCH=off``).

``--neighbour-after S`` starts a busy-looping Python process S seconds into each setting's
run and stops it when the run ends: a neighbour that the thread choice at start cannot see.
Its loop rate is reported beside the run's wall time (what the neighbour lost). Reported: wall
time of each ``rc-offline run`` (dataset already on disk), the speed-up over ``alone``, and
each setting's mean final score (the seeds' trajectories agree up to fp32 round-off, so the
scores should agree closely).

    .venv/bin/python benchmarks/bench_seed_axis.py [--recipe v5a] [--variant v5a_low_r_algo]
        [--seeds 4] [--updates 2000] [--settings alone together together-1t]
        [--neighbour-after 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"alone": ["--seeds-per-process", "1"],
            "alone-2t": ["--seeds-per-process", "1", "--threads", "2"],
            "together": [], "together-1t": ["--threads", "1"],
            "together-glibc": [],  # with RC_OFFLINE_MALLOC=glibc: freed memory not kept
            "together-nowatch": []}  # with RC_OFFLINE_NEIGHBOUR_WATCH=off
ENV = {"together-glibc": ("RC_OFFLINE_MALLOC", "glibc"),
       "together-nowatch": ("RC_OFFLINE_NEIGHBOUR_WATCH", "off")}
# the neighbour: counts loop turns until SIGTERM, then prints its rate
SPIN = """
import signal, sys, time
n, start = 0, time.perf_counter()
def stop(*_):
    print(n / (time.perf_counter() - start)); sys.exit(0)
signal.signal(signal.SIGTERM, stop)
while True:
    n += 1
"""


class Neighbour:
    """A busy loop started ``after_s`` seconds after entering, stopped on exit; ``rate`` is
    its loop turns per second while it ran (None if the run ended first or no neighbour)."""

    def __init__(self, after_s: float | None):
        self.after_s, self.proc, self.rate = after_s, None, None

    def __enter__(self):
        if self.after_s is not None:
            self.proc = subprocess.Popen(
                ["bash", "-c", f'sleep {self.after_s} && exec "$0" -c "$1"', sys.executable,
                 SPIN], stdout=subprocess.PIPE, text=True)
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is None:
            return
        self.proc.send_signal(signal.SIGTERM)
        out = self.proc.communicate()[0].strip()
        self.rate = float(out) if out else None


def run(setting: str, args, runs: Path) -> tuple[float, list[float], float | None]:
    """Wall time, the seeds' final scores, and the neighbour's loop rate (or None)."""
    updates = ["--updates", str(args.updates)] if args.updates else []  # 0: the recipe's
    cmd = [sys.executable, "-m", "rc_offline.cli", "run", args.recipe, "--seeds",
           str(args.seeds), *updates, "--variants", args.variant, "--jobs", "1",
           "--runs-dir", str(runs), *SETTINGS[setting]]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    if setting in ENV:
        name, value = ENV[setting]
        env[name] = value
    with Neighbour(args.neighbour_after) as neighbour:
        start = time.perf_counter()
        done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - start
    if done.returncode:
        sys.exit(f"{setting}: rc-offline run failed:\n{done.stderr[-2000:]}")
    summaries = sorted((runs / args.recipe).glob(f"{args.variant}/seed*/summary.json"))
    return wall, [json.loads(p.read_text())["final_score"] for p in summaries], neighbour.rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", default="v5a")
    parser.add_argument("--variant", default="v5a_low_r_algo")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--updates", type=int, default=2000,
                        help="SAC updates per run; 0: the recipe's own (v5a: 10000)")
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=SETTINGS)
    parser.add_argument("--neighbour-after", type=float, default=None, metavar="S",
                        help="start a busy-looping process S seconds into each run")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for setting in args.settings:
            results[setting] = run(setting, args, Path(tmp) / setting)
            wall, scores, _ = results[setting]
            print(f"{setting}: {wall:.1f} s, scores {[round(s, 2) for s in scores]}",
                  file=sys.stderr)
    base = results.get("alone", (None,))[0]
    updates = f" --updates {args.updates}" if args.updates else ""
    late = (f", a busy neighbour from {args.neighbour_after:g} s"
            if args.neighbour_after is not None else "")
    print(f"\n`rc-offline run {args.recipe} --variants {args.variant} --seeds {args.seeds}"
          f"{updates} --jobs 1`, {os.cpu_count()} cores{late}\n")
    print("| setting | wall s | speed-up over alone | mean final score | neighbour loops/s |")
    print("|---|---:|---:|---:|---:|")
    for setting, (wall, scores, rate) in results.items():
        ratio = f"{base / wall:.2f}x" if base else "-"
        spin = f"{rate / 1e6:.1f} M" if rate else "-"
        print(f"| {setting} | {wall:.1f} | {ratio} | {sum(scores) / len(scores):.2f} | {spin} |")
    print(f"\npython {platform.python_version()}, {platform.processor() or platform.machine()}")
    print(f"command: `python benchmarks/bench_seed_axis.py {' '.join(sys.argv[1:])}`")


if __name__ == "__main__":
    main()
