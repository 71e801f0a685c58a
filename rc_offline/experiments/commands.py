"""CLI subcommands of the experiments domain: ``run``, ``report`` and ``recipes``."""

from __future__ import annotations

import argparse
from pathlib import Path

from rc_offline.errors import RcOfflineError


def add_commands(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("run", help="run every variant and seed of a recipe (resumable)",
                       description="Run a recipe of SPEC section 6: trains the source runs "
                       "its missing datasets are collected from, collects (imports, pulls) "
                       "those datasets, pretrains its learners, then runs each variant's seeds in shared processes (the seed "
                       "axis; with --backend ray: a Ray task per run) into "
                       "runs/<recipe>/<variant>/seed<k>/. "
                       "Finished runs are skipped, interrupted ones resumed; a second `run` "
                       "skips runs that are locked.")
    r.add_argument("recipe", help="recipe file (recipes/v5a.yaml) or name (v5a)")
    r.add_argument("--seeds", type=int, default=None,
                   help="seeds per variant, 0..N-1 (default: the recipe's, usually 5)")
    r.add_argument("--jobs", type=int, default=None,
                   help="local backend: runs at a time, one torch thread each (default 1); "
                   "ray: CPUs of the local Ray instance (default all), or with --address the "
                   "most runs in flight (default: as many as the cluster takes)")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process per run on this machine (default); ray: a Ray task "
                   "per run, on a local Ray instance or the cluster at --address (needs "
                   "pip install 'rc-offline[ray]'; docs/SCALE.md)")
    r.add_argument("--address", default=None, metavar="auto|HOST:PORT|ray://HOST:PORT",
                   help="ray backend: the cluster to use (auto: the one `ray start` runs on "
                   "this machine); default: a local Ray instance started and stopped here. "
                   "--runs-dir and --datasets-dir (and this working directory) must be on a "
                   "filesystem every node mounts at the same path")
    r.add_argument("--seeds-per-process", type=int, default=None, metavar="K",
                   help="seeds of one variant per process (or Ray task), their updates "
                   "stacked into one batched update (local default: enough to keep --jobs "
                   "processes busy, e.g. all 5 with --jobs 1; Ray default 1: a task per "
                   "run; 1: a process per run)")
    r.add_argument("--threads", type=int, default=None,
                   help="local backend: torch threads per process (default: a process of "
                   "several seeds gets its share of the cores, a single run 1)")
    r.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None,
                   help="override every run's device (default: the recipe's)")
    r.add_argument("--gpus-per-run", type=float, default=0.25,
                   help="ray backend: the fraction of a GPU each cuda run reserves (default 0.25)")
    r.add_argument("--updates", type=int, default=None,
                   help="override every run's SAC updates for a quick look (start_updates, "
                   "eval_every and checkpoint_every scale with it)")
    r.add_argument("--variants", nargs="+", default=None, metavar="VARIANT",
                   help="run only these variants of the recipe (default: all)")
    r.add_argument("--runs-dir", type=Path, default=Path("runs"), help="default runs/")
    r.add_argument("--datasets-dir", type=Path, default=Path("datasets"),
                   help="where source datasets are found or collected (default datasets/)")
    r.add_argument("--learners-dir", type=Path, default=Path("learners"),
                   help="where the learners of variants with 'init: pretrained' are "
                   "pretrained once per source dataset and found (default learners)")
    r.add_argument("--dry-run", action="store_true",
                   help="validate the recipe and list its runs; run nothing")
    r.set_defaults(handler=cmd_run)

    p = sub.add_parser("report", help="figures and a results table of finished recipe runs",
                       description="For each recipe folder under RUNS: <out>/<recipe>.png "
                       "(learning curves, x = target steps, mean +- std over seeds) and "
                       "<out>/results.md (final scores, success, gap closed).")
    p.add_argument("runs", type=Path, nargs="?", default=Path("runs"),
                   help="runs folder (default runs/) or one recipe's folder")
    p.add_argument("--out", type=Path, default=Path("reports"), help="default reports/")
    p.add_argument("--recipe", action="append", default=None,
                   help="only this recipe (repeatable)")
    p.set_defaults(handler=cmd_report)

    ls = sub.add_parser("recipes", help="list the shipped recipes")
    ls.set_defaults(handler=cmd_recipes)


def cmd_run(args: argparse.Namespace) -> int:
    from rc_offline.experiments.recipes import load_recipe
    from rc_offline.experiments.runner import results_table, run_recipe

    loaded = load_recipe(args.recipe, datasets_dir=args.datasets_dir,
                         learners_dir=args.learners_dir)
    if args.dry_run:
        specs = loaded.expand(args.runs_dir, seeds=args.seeds, updates=args.updates,
                              variants=args.variants)
        for s in specs:
            c = s.config
            start = f"  from {c.init}" if c.init else ""
            print(f"{s.out_dir}  {c.algorithm}/{c.baseline}  {','.join(c.source) or '-'} -> "
                  f"{c.robot}/{c.task}  budget {c.budget}  updates {c.updates}{start}")
        learners = sorted({p for s in specs for p in (s.config.init, *s.config.start_candidates)}
                          & set(loaded.learners))
        made = [p + (f" (of {loaded.learners[p].from_run})" if loaded.learners[p].from_run else "")
                for p in learners]
        print(f"{loaded.id}: {len(specs)} runs" + (
            f"; learners made once if missing: {', '.join(made)}" if learners else ""))
        for line in _made_first(loaded, specs, args.datasets_dir):
            print(line)
        return 0
    if args.address and args.backend != "ray":
        raise RcOfflineError("--address names a Ray cluster; add --backend ray")
    if not 0 < args.gpus_per_run <= 1:
        raise RcOfflineError(f"--gpus-per-run must be in (0, 1], got {args.gpus_per_run}")
    result = run_recipe(loaded, args.runs_dir, seeds=args.seeds, jobs=args.jobs,
                        updates=args.updates, datasets_dir=args.datasets_dir,
                        variants=args.variants, backend=args.backend, address=args.address,
                        device=args.device, gpus_per_run=args.gpus_per_run,
                        seeds_per_process=args.seeds_per_process, threads=args.threads)
    if result.results:
        print(results_table(result.results))
    done = len(result.results) - len(result.failed)
    print(f"{loaded.id}: {done} runs finished now, {result.counts['finished']} were already "
          f"finished, {result.counts['locked']} locked elsewhere, {len(result.failed)} failed")
    if result.failed:
        first = result.failed[0]
        raise RcOfflineError(f"{len(result.failed)} run(s) failed, e.g. {first.spec.label}: "
                             f"{first.error} (log {first.spec.out_dir}.log)")
    return 0


def _made_first(loaded, specs, datasets_dir: Path) -> list[str]:
    """What a run of ``specs`` makes before its first run: source runs, then datasets."""
    from rc_offline.experiments.jobs import (
        Job,
        missing_datasets,
        needed_learners,
        needed_source_runs,
        needed_sources,
    )

    jobs = [Job(s, "start", s.out_dir) for s in specs]
    missing = missing_datasets(loaded, needed_sources(jobs, loaded), datasets_dir)
    lines = []
    for run in needed_source_runs(loaded, missing, needed_learners(jobs, loaded)):
        if not (run.out_dir / "summary.json").exists():
            c = run.config
            stop = f", until score {c.stop_score:g}" if c.stop_score is not None else ""
            lines.append(f"first: train {run.out_dir} ({c.robot}/{c.task}, up to {c.updates} "
                         f"updates{stop}, seed {run.seed})")
    verbs = {"collect": "collect", "minari": "import", "repo_id": "pull"}
    lines += [f"first: {verbs[spec.origin]} {path}" for spec, path in missing]
    return lines


def cmd_report(args: argparse.Namespace) -> int:
    from rc_offline.experiments.report import write_report

    written, tables = write_report(args.runs, args.out, recipes=args.recipe)
    for recipe, table in tables.items():
        print(f"{recipe}: {len(table)} variants, {int(table['n_seeds'].sum())} runs")
    for path in written:
        print(f"wrote {path}")
    return 0


def cmd_recipes(args: argparse.Namespace) -> int:
    from rc_offline.experiments.recipes import list_recipes, load_recipe

    for name in list_recipes():
        loaded = load_recipe(name)
        r = loaded.recipe
        print(f"{name:5s} {r.algorithm:8s} {len(r.variants)} variants x {r.seeds} seeds  "
              f"{r.title}")
    return 0
