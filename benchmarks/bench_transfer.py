"""Acceptance of Algorithm 1: V1 (dynamics), V3 (task), V5a (both), budget 1k.

Runs the recipes' variants over several seeds through ``rc-offline run`` (resumable, one
process per run, one torch thread each), then writes the report (figures + results.md) and
prints the table: compensated transfer (``*_low_r_algo``), ``source`` zero-shot, ``target``
low_r (1k) and high_r, as mean +- std normalised score and success rate.

    .venv/bin/python benchmarks/bench_transfer.py [--seeds 5] [--updates 5000] [--jobs 2]
        [--recipes v1 v3 v5a] [--runs-dir runs/bench] [--out reports/bench]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.experiments.recipes import load_recipe  # noqa: E402
from rc_offline.experiments.report import write_report  # noqa: E402
from rc_offline.experiments.runner import run_recipe  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+", default=["v1", "v3", "v5a"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=5000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--runs-dir", type=Path, default=Path("runs/bench"))
    parser.add_argument("--out", type=Path, default=Path("reports/bench"))
    parser.add_argument("--variants", nargs="+", default=None,
                        help="variant names or suffixes kept in every recipe, e.g. "
                        "low_r_algo low_r_no_dyn target target_high_r source")
    args = parser.parse_args()
    start = time.perf_counter()
    for name in args.recipes:
        loaded = load_recipe(name)
        keep = None if args.variants is None else [
            v for v in loaded.configs if any(v == k or v.endswith("_" + k) for k in args.variants)]
        result = run_recipe(loaded, args.runs_dir, seeds=args.seeds, jobs=args.jobs,
                            updates=args.updates, variants=keep)
        if result.failed:
            print(f"{name}: {len(result.failed)} run(s) failed", file=sys.stderr)
    _, tables = write_report(args.runs_dir, args.out, args.recipes)
    print(f"wall time {time.perf_counter() - start:.0f} s; report in {args.out}/results.md")
    for name, table in tables.items():
        print(f"\n## {name}\n")
        print(table.to_string())


if __name__ == "__main__":
    main()
