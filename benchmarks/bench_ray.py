"""``rc-offline run --backend ray`` against the local process pool, and a costed suite plan.

Throughput: the fixed recipe of ``bench_jobs.py`` (2 target-only variants x 2 seeds = 4 real
transfer runs of ``--updates`` updates) runs, one after the other in this one invocation,
through the local pool with ``--jobs 1`` (a process per run, then the default: a variant's
two seeds stacked in one process) and ``--jobs 2``, and through a local Ray instance with 1
and 2 CPUs (1 and 2 Ray workers; the instance's start and shutdown are timed too), the
latter also with ``--seeds-per-process 2`` (one task per variant, its seeds stacked).
Each prints wall time and runs per hour; the machine's own parallel ceiling (two busy loops
at once) is printed first, since other work may share the cores.

Plan (``--plan``): the paper suite (recipes v1..v10, h1, h2; every shipped recipe with
``--all-recipes``) at its own 10,000 updates. Its runs fall into a few cost classes
(algorithm or baseline, online source, dynamics compensation); one variant of each class is
run here through the local pool at two sizes (``--plan-updates``, default 250 and 1000), a
line ``t = a + b * updates`` through the two per-run wall times (process start included) is
extrapolated to each run's updates, and the runs are list-scheduled (longest first) on 64
and 512 cores for the wall time. The repo's ``datasets/`` are used read-only (linked into a
temporary folder); a missing one is collected there first, and that time is printed apart.

    .venv/bin/python benchmarks/bench_ray.py [--updates 1000] [--plan] [--plan-updates 250 1000]
"""

from __future__ import annotations

import argparse
import collections
import heapq
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_jobs import ceiling, tiny_recipe  # noqa: E402

from rc_offline.experiments.recipes import list_recipes, load_recipe  # noqa: E402
from rc_offline.experiments.runner import run_recipe  # noqa: E402
from rc_offline.transfer.config import TransferConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER = ("v1", "v2", "v3", "v4", "v5a", "v5b", "v6", "v7", "v8", "v9", "v10", "h1", "h2")
CORES = (64, 512)


def machine() -> str:
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()
    keep = ("Architecture", "CPU(s):", "Model name", "Thread(s) per core", "Core(s) per socket")
    lines = [ln.strip() for ln in lscpu if ln.strip().startswith(keep)]
    return "; ".join(" ".join(ln.split()) for ln in lines)


def load_line() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} CPUs"


# -- throughput -------------------------------------------------------------------------------
# (backend, jobs, seeds per process; None: the backend's default)
SETTINGS = (("local", 1, 1), ("local", 1, None), ("local", 2, None), ("ray", 1, None),
            ("ray", 2, None), ("ray", 2, 2))


def setting_name(backend: str, jobs: int, seeds_per_process: int | None) -> str:
    grouped = "" if seeds_per_process is None else f", --seeds-per-process {seeds_per_process}"
    if backend == "local":
        return f"local pool, --jobs {jobs}{grouped}"
    return f"Ray, {jobs} worker(s){grouped}"


def timed(recipe: Path, runs: Path, backend: str, jobs: int,
          seeds_per_process: int | None) -> float:
    loaded = load_recipe(recipe)
    start = time.perf_counter()
    result = run_recipe(loaded, runs, jobs=jobs, backend=backend, log=lambda line: None,
                        seeds_per_process=seeds_per_process)
    wall = time.perf_counter() - start
    if result.failed or len(result.results) != 4:
        raise SystemExit(f"{backend} {jobs}: runs failed: {[r.error for r in result.failed]}")
    return wall


def throughput(updates: int, rounds: int) -> None:
    print(f"throughput: 4 target-only runs x {updates} updates per setting", flush=True)
    walls: dict[tuple[str, int, int | None], list[float]] = collections.defaultdict(list)
    with tempfile.TemporaryDirectory(prefix="bench-ray-") as tmp:
        recipe = tiny_recipe(Path(tmp), updates)
        for r in range(rounds):
            print(f"round {r}: machine ceiling (2 busy loops at once): {ceiling():.2f}x; "
                  f"{load_line()}", flush=True)
            for setting in SETTINGS:
                runs = Path(tmp) / f"runs-{r}-{'-'.join(map(str, setting))}"
                wall = timed(recipe, runs, *setting)
                walls[setting].append(wall)
                print(f"round {r}: {setting_name(*setting):44s} {wall:6.1f} s  "
                      f"{4 / wall * 3600:6.0f} runs/hour", flush=True)
    print("| setting | wall s | runs/hour |\n|---|---|---|")
    for setting, w in walls.items():
        best = min(w)
        print(f"| {setting_name(*setting)} | {best:.1f} | {4 / best * 3600:.0f} |")


# -- plan -------------------------------------------------------------------------------------
def cost_class(config: TransferConfig) -> str:
    kind = config.algorithm if config.baseline == "none" else f"{config.baseline} baseline"
    if config.baseline == "target":
        return kind
    online = ", online source" if config.source_online else ""
    dyn = ", dyn comp" if config.dynamics_compensation else ""
    return f"{kind}{online}{dyn}"


def suite(names: list[str]) -> list[tuple[str, str, str, TransferConfig]]:
    """(recipe, variant, class, config) of every run (variant x seed) of ``names``."""
    runs = []
    for name in names:
        loaded = load_recipe(name)
        for variant, config in loaded.configs.items():
            runs += [(name, variant, cost_class(config), config)] * loaded.recipe.seeds
    return runs


def measure(name: str, variant: str, updates: int, runs_dir: Path, datasets: Path) -> float:
    """Wall time of one run of ``name``/``variant`` at ``updates``, seed 0."""
    loaded = load_recipe(name, datasets_dir=datasets)
    for spec, path in loaded.datasets(datasets):  # the repo's datasets, read only
        shipped = REPO / "datasets" / spec.name
        if shipped.exists() and not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.symlink_to(shipped)
    start = time.perf_counter()
    result = run_recipe(loaded, runs_dir, seeds=1, updates=updates, variants=[variant],
                        datasets_dir=datasets, log=lambda line: None)
    collect = time.perf_counter() - start - sum(r.wall_s for r in result.results)
    if collect > 5:
        print(f"  (collected {name}'s missing datasets first: {collect:.0f} s)", flush=True)
    (only,) = result.results
    if not only.ok:
        raise SystemExit(f"{name}/{variant}: {only.error}")
    return only.wall_s


def makespan(times: list[float], cores: int) -> float:
    """Longest-first list scheduling of ``times`` on ``cores`` (each run one core)."""
    loads = [0.0] * min(cores, len(times))
    heapq.heapify(loads)
    for t in sorted(times, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + t)
    return max(loads)


def plan(names: list[str], sizes: tuple[int, int]) -> None:
    runs = suite(names)
    examples = {}
    for name, variant, kind, config in runs:
        examples.setdefault(kind, (name, variant, config))
    print(f"plan: {len(names)} recipes, {len(runs)} runs, {len(examples)} cost classes; "
          f"per-run wall (process start included) at {sizes[0]} and {sizes[1]} updates, "
          "one run at a time", flush=True)
    fits = {}
    with tempfile.TemporaryDirectory(prefix="bench-plan-") as tmp:
        for kind, (name, variant, _) in sorted(examples.items()):
            t1, t2 = (measure(name, variant, u, Path(tmp) / f"{kind}-{u}",
                              Path(tmp) / "datasets") for u in sizes)
            b = (t2 - t1) / (sizes[1] - sizes[0])
            fits[kind] = (t1 - b * sizes[0], b)
            n = sum(1 for r in runs if r[2] == kind)
            print(f"  {kind:38s} ({name}/{variant}, {n} runs): {t1:5.1f} s / {t2:5.1f} s "
                  f"-> {fits[kind][0]:.1f} s + {b * 1000:.2f} s per 1k updates; "
                  f"{load_line()}", flush=True)
    times = [fits[kind][0] + fits[kind][1] * config.updates for _, _, kind, config in runs]
    total = sum(times)
    print(f"suite at its own updates ({sorted({c.updates for *_, c in runs})}): {len(runs)} runs, "
          f"{total / 3600:.1f} core-hours (longest run {max(times) / 60:.1f} min)")
    for cores in CORES:
        print(f"  {cores} cores: wall {makespan(times, cores) / 60:.1f} min")
    print("| class | runs | s per run at 10k updates |\n|---|---|---|")
    for kind, (a, b) in sorted(fits.items()):
        print(f"| {kind} | {sum(1 for r in runs if r[2] == kind)} | {a + b * 10_000:.0f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=1000, help="updates per throughput run")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--no-throughput", action="store_true", help="only the plan")
    ap.add_argument("--plan", action="store_true", help="also measure and print the plan")
    ap.add_argument("--plan-updates", type=int, nargs=2, default=(250, 1000))
    ap.add_argument("--all-recipes", action="store_true",
                    help="plan every shipped recipe, not only the paper suite")
    args = ap.parse_args()
    print(f"machine: {machine()}\n{load_line()}; python {sys.version.split()[0]}", flush=True)
    if not args.no_throughput:
        throughput(args.updates, args.rounds)
    if args.plan:
        names = list_recipes() if args.all_recipes else list(PAPER)
        plan(names, tuple(args.plan_updates))


if __name__ == "__main__":
    main()
