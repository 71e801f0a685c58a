"""Run every variant and seed of a recipe: resumable, ``jobs`` processes at a time.

The seeds of one variant share a ``python -m rc_offline.cli transfer --seeds ...`` process
(the seed axis: their updates stacked into one batched update; ``seeds_per_process`` sets
how many, 1 gives a process per run), each seed writing ``runs/<recipe>/<variant>/seed<k>/``
as it would alone. A process gets its share of the cores as torch threads (one per process
with ``jobs`` >= cores; ``OMP_NUM_THREADS`` likewise).
A run directory is only ever written by one process: the runner holds
``.seed<k>.lock`` beside it (the pid of the runner) from the moment it plans the run until
the run ends, and a second ``run`` skips locked runs. Finished runs (``summary.json``) are
skipped; a ``.partial`` run with a checkpoint is resumed, one without is started afresh.
Missing source datasets are collected once, before any run starts.

The run itself is ``rc-offline transfer ARGV`` (:func:`transfer_args`); the local backend
(here) runs it in a fresh process, the Ray backend (``ray_backend.py``) in a Ray worker
through :func:`run_in_this_process`. Both decide start/resume with :func:`decide_mode`, turn
the exit code into a :class:`RunResult` with :func:`run_result` and print :class:`Progress`:
that job model is ``jobs.py``, which both backends import and which imports neither.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import time
from collections import deque
from pathlib import Path

from rc_offline.errors import RcOfflineError
from rc_offline.experiments import ray_backend
from rc_offline.experiments.jobs import (
    ONE_THREAD_ENV,
    POLL_S,
    Job,
    JobGroup,
    Log,
    Progress,
    RunResult,
    _stderr,
    acquire_lock,
    busy_cores,
    check_algorithms,
    child_env,
    collect_dataset,
    command,
    config_argv,
    decide_mode,
    ensure_datasets,
    ensure_learners,
    group_args,
    group_jobs,
    link_logs,
    missing_datasets,
    needed_learners,
    needed_sources,
    partial_path,
    plan,
    plan_source_runs,
    release_lock,
    run_in_this_process,
    run_lock_path,
    run_result,
    thread_share,
    train_source_run,
    transfer_args,
    transfer_argv,
)
from rc_offline.experiments.recipes import LoadedRecipe, RunSpec

# the job model is jobs.py's; these names stay importable from the runner, as before
__all__ = [
    "Job",
    "JobGroup",
    "Log",
    "ONE_THREAD_ENV",
    "POLL_S",
    "Progress",
    "RunResult",
    "acquire_lock",
    "busy_cores",
    "check_algorithms",
    "child_env",
    "collect_dataset",
    "command",
    "config_argv",
    "decide_mode",
    "ensure_datasets",
    "group_args",
    "group_jobs",
    "link_logs",
    "missing_datasets",
    "needed_sources",
    "partial_path",
    "plan",
    "release_lock",
    "run_in_this_process",
    "run_lock_path",
    "run_result",
    "thread_share",
    "transfer_args",
    "transfer_argv",
    "BACKENDS", "RecipeResult", "results_table", "run_recipe",
]


def _launch(group: JobGroup) -> None:
    link_logs(group)
    with group.log_path.open("w") as fh:
        group.process = subprocess.Popen(command(group), stdout=fh, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL,
                                         env=child_env(group.threads))
    group.started = time.perf_counter()


@dataclasses.dataclass
class RecipeResult:
    recipe_id: str
    counts: dict[str, int]
    results: list[RunResult]

    @property
    def failed(self) -> list[RunResult]:
        return [r for r in self.results if not r.ok]


BACKENDS = ("local", "ray")


def run_recipe(loaded: LoadedRecipe, runs_dir: str | Path = "runs", seeds: int | None = None,
               jobs: int | None = None, updates: int | None = None,
               datasets_dir: str | Path = "datasets", log: Log = _stderr,
               variants: list[str] | None = None, backend: str = "local",
               address: str | None = None, device: str | None = None,
               gpus_per_run: float = 0.25, seeds_per_process: int | None = None,
               threads: int | None = None) -> RecipeResult:
    """Run (or resume) every variant x seed of ``loaded``; returns what happened.

    ``backend="local"``: ``jobs`` processes at a time (default 1). ``backend="ray"``: one Ray
    task per run on the cluster at ``address`` (None: a local Ray instance with ``jobs`` CPUs,
    default all), at most ``jobs`` runs in flight when given. ``device`` overrides the
    recipe's; a ``cuda`` run reserves ``gpus_per_run`` of a GPU on Ray.
    ``seeds_per_process``: seeds of a variant per process (a Ray task), stepped together
    (local backend, None: enough to keep ``jobs`` processes busy; Ray, None: 1, a task per
    run on each CPU; 1: a process per run). ``threads``: torch threads per process (default:
    its share of the cores when it holds several seeds, else 1; one on Ray)."""
    if backend not in BACKENDS:
        raise RcOfflineError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if jobs is not None and jobs < 1:
        raise RcOfflineError(f"--jobs must be >= 1, got {jobs}")
    if threads is not None and threads < 1:
        raise RcOfflineError(f"--threads must be >= 1, got {threads}")
    if seeds_per_process is not None and seeds_per_process < 1:
        raise RcOfflineError(f"--seeds-per-process must be >= 1, got {seeds_per_process}")
    if backend == "ray" and threads not in (None, 1):
        raise RcOfflineError("--threads is for the local backend; a Ray task runs on one "
                             "CPU with one torch thread (drop the flag)")
    if backend == "ray":
        ray_backend.require_ray()  # one line before any lock is taken
    specs = loaded.expand(runs_dir, seeds=seeds, updates=updates, variants=variants)
    if device is not None:
        specs = [dataclasses.replace(s, config=dataclasses.replace(s.config, device=device))
                 for s in specs]
    todo, counts = plan(specs, log)
    results: list[RunResult] = []
    trainings: list[Job] = []
    try:
        check_algorithms(todo)
        needed = needed_sources(todo, loaded)
        missing = missing_datasets(loaded, needed, datasets_dir)
        learners = needed_learners(todo, loaded)
        trainings = plan_source_runs(loaded, missing, log, learners)  # what those are made from
        if backend == "ray":
            first = [f"{len(trainings)} source run(s) to train"] * bool(trainings) + \
                [f"{len(missing)} dataset(s) to collect"] * bool(missing)
            before = f", first {' and '.join(first)}" if first else ""
            log(f"{loaded.id}: {_plan_line(specs, counts)}; on Ray"
                f"{f' at {address}' if address else ' (local instance)'}{before}")
            results = ray_backend.execute(todo, missing, address=address, jobs=jobs,
                                          gpus_per_run=gpus_per_run, log=log,
                                          seeds_per_process=seeds_per_process or 1,
                                          learners=learners,
                                          trainings=trainings)
        else:
            for job in trainings:
                train_source_run(job, log)
            ensure_datasets(loaded, needed, datasets_dir, log)
            ensure_learners(todo, loaded, log)
            jobs = jobs or 1
            log(f"{loaded.id}: {_plan_line(specs, counts)}; {min(jobs, max(len(todo), 1))} at "
                "a time")
            results = _execute(todo, jobs, log, seeds_per_process, threads)
    finally:
        for job in [*todo, *trainings]:
            release_lock(job.spec.out_dir)
    return RecipeResult(loaded.id, counts, results)


def _plan_line(specs: list[RunSpec], counts: dict[str, int]) -> str:
    return (f"{len(specs)} runs: {counts['finished']} finished, {counts['locked']} locked, "
            f"{counts['resume']} to resume, {counts['start']} to start")


def _execute(todo: list[Job], jobs: int, log: Log, seeds_per_process: int | None = None,
             threads: int | None = None) -> list[RunResult]:
    groups = group_jobs(todo, seeds_per_process, jobs, threads)
    idle = max((g.threads for g in groups), default=1)
    if threads is None and idle > 1:  # only then can others' load change the choice
        busy = busy_cores()
        groups = group_jobs(todo, seeds_per_process, jobs, threads, busy)
        chosen = max(g.threads for g in groups)
        if chosen < idle:
            log(f"other processes keep {busy:.1f} of {os.cpu_count()} cores busy: {chosen} "
                f"torch thread(s) per process instead of {idle} (--threads N to choose)")
    pending, running, results = deque(groups), [], []
    # a process finishing k runs at once: ETA slots are runs, jobs processes of k each
    per_process = max((len(g.jobs) for g in groups), default=1)
    progress = Progress(len(todo), jobs * per_process, log)

    def runs(groups) -> int:
        return sum(len(g.jobs) for g in groups)

    try:
        while pending or running:
            while pending and len(running) < jobs:
                group = pending.popleft()
                _launch(group)
                running.append(group)
            time.sleep(POLL_S)
            for group in [g for g in running if g.process.poll() is not None]:
                running.remove(group)
                for job in group.jobs:
                    results.append(_finish(group, job))
                    progress.finished(results[-1], running=runs(running), left=runs(pending))
    except BaseException:
        for group in running:  # leave .partial checkpoints behind for the next `run`
            group.process.terminate()
        for group in running:
            try:
                group.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                group.process.kill()
                group.process.wait()
        raise
    return results


def _finish(group: JobGroup, job: Job) -> RunResult:
    return run_result(job.spec, group.process.returncode, time.perf_counter() - group.started,
                      group.log_path)


# -- progress ---------------------------------------------------------------------------------
def results_table(results: list[RunResult]) -> str:
    """The final table of the runs done now: one row per run, failures with their error."""
    header = ["run", "status", "score", "success", "target steps", "wall s", "attempts"]
    rows = []
    for r in results:
        s = r.summary or {}

        def num(key: str, digits: int, s: dict = s) -> str:
            return "-" if s.get(key) is None else f"{float(s[key]):.{digits}f}"

        rows.append([r.spec.label, "ok" if r.ok else "FAILED", num("final_score", 1),
                     num("final_success", 2), str(s.get("target_steps_used", "-")),
                     f"{r.wall_s:.0f}", str(r.attempts)])
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
             for row in [header, *rows]]
    lines += [f"{r.spec.label}: {r.error}" for r in results if not r.ok]
    return "\n".join(lines)
