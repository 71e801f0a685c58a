"""Whether two trees of run directories hold the same runs, bit for bit: every metrics row
(timings aside), every checkpoint tensor (NaN equal to NaN) and every summary field (wall
time aside). For refactors that must not change results: make the same runs at two commits,
then compare.

    .venv/bin/python benchmarks/compare_runs.py runs-before runs-after
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import torch
from safetensors.torch import load_file

TIMINGS = ("wall_s", "updates_per_s")


def _same_tensor(a: torch.Tensor, b: torch.Tensor) -> bool:
    a, b = a.float(), b.float()
    return a.shape == b.shape and torch.equal(a.nan_to_num(nan=1e30), b.nan_to_num(nan=1e30))


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def differences(a: Path, b: Path) -> list[str]:
    """What differs between run directories ``a`` and ``b`` (empty: the same run)."""
    rows_a, rows_b = (_rows(d / "metrics.csv") for d in (a, b))
    out = [] if len(rows_a) == len(rows_b) else [f"{len(rows_a)} against {len(rows_b)} rows"]
    out += [f"metrics row {i} {k}: {x[k]} against {y.get(k)}"
            for i, (x, y) in enumerate(zip(rows_a, rows_b, strict=False)) for k in x
            if k not in TIMINGS and x[k] != y.get(k)]
    ta, tb = (load_file(d / "checkpoint.safetensors") for d in (a, b))
    out += [f"tensor {k} in one checkpoint only" for k in sorted(set(ta) ^ set(tb))]
    out += [f"tensor {k}" for k in sorted(set(ta) & set(tb)) if not _same_tensor(ta[k], tb[k])]
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    out += [f"summary {k}" for k in sorted(set(sa) | set(sb))
            if k != "wall_s" and json.dumps(sa.get(k)) != json.dumps(sb.get(k))]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    args = parser.parse_args()
    different = 0
    for metrics in sorted(args.before.rglob("metrics.csv")):
        run = metrics.parent.relative_to(args.before)
        if not (args.after / run / "metrics.csv").exists():
            print(f"{run}: missing in {args.after}")
            different += 1
            continue
        diff = differences(metrics.parent, args.after / run)
        different += bool(diff)
        print(f"{run}: " + ("same" if not diff else "; ".join(diff[:6])))
    print(f"{different} of the runs differ")


if __name__ == "__main__":
    main()
