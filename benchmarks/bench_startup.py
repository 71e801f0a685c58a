"""CLI start-up time: ``rc-offline --help``, this checkout against an earlier one.

The earlier package is put first on ``PYTHONPATH`` (e.g. ``git archive b5812bf rc_offline |
tar -x -C /tmp/rc-before``), so both run the same console script and interpreter; runs are
interleaved (before, after, before, ...) from a neutral folder, and the median of each is
reported, with the child's CPU time (user + sys), which other processes on the machine
disturb less than the wall time, because this machine is shared and noisy. Usage:
    .venv/bin/python benchmarks/bench_startup.py --before /tmp/rc-before [--runs 10]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = Path(sys.executable).with_name("rc-offline")


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(env: dict[str, str], cwd: str) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``rc-offline --help``."""
    cpu, start = _children_cpu(), time.perf_counter()
    subprocess.run([str(CLI), "--help"], stdout=subprocess.DEVNULL, env=env, cwd=cwd,
                   check=True)
    return time.perf_counter() - start, _children_cpu() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True,
                        help="folder holding an earlier rc_offline package")
    parser.add_argument("--runs", type=int, default=10, help="runs of each (10)")
    args = parser.parse_args()
    if not (args.before / "rc_offline" / "__init__.py").exists():
        parser.error(f"{args.before}: no rc_offline/__init__.py")
    envs = {"before": dict(os.environ, PYTHONPATH=str(args.before.resolve())),
            "after": dict(os.environ)}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in envs}
    with tempfile.TemporaryDirectory() as cwd:  # not the checkout: '' on sys.path is cwd
        for env in envs.values():
            run_once(env, cwd)  # warm the page cache
        for _ in range(args.runs):
            for name, env in envs.items():
                times[name].append(run_once(env, cwd))
    for name, t in times.items():
        wall, cpu = [w for w, _ in t], [c for _, c in t]
        print(f"{name:6s} wall median {statistics.median(wall) * 1e3:.0f} ms (min "
              f"{min(wall) * 1e3:.0f}, max {max(wall) * 1e3:.0f}), CPU median "
              f"{statistics.median(cpu) * 1e3:.0f} ms, {len(t)} runs")


if __name__ == "__main__":
    main()
