"""Run every variant and seed of a recipe: resumable, one process per run, ``jobs`` at a time.

Each run is its own ``python -m rc_offline.cli transfer`` process with one torch thread
(``--threads 1``, ``OMP_NUM_THREADS=1``), writing ``runs/<recipe>/<variant>/seed<k>/``.
A run directory is only ever written by one process: the runner holds
``.seed<k>.lock`` beside it (the pid of the runner) from the moment it plans the run until
the run ends, and a second ``run`` skips locked runs. Finished runs (``summary.json``) are
skipped; a ``.partial`` run with a checkpoint is resumed, one without is started afresh.
Missing source datasets are collected once, before any run starts.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from rc_offline.errors import RcOfflineError
from rc_offline.experiments.recipes import DatasetSpec, LoadedRecipe, RunSpec
from rc_offline.locks import lock_pid, pid_alive
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.rundir import PARTIAL, live_writer

Log = Callable[[str], None]
POLL_S = 0.2


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


# -- locks ------------------------------------------------------------------------------------
def run_lock_path(out_dir: Path) -> Path:
    """``runs/v5a/target/.seed0.lock`` for ``runs/v5a/target/seed0``."""
    return out_dir.parent / f".{out_dir.name}.lock"


def acquire_lock(out_dir: Path) -> bool:
    """Take the run's lock for this process; False if a live process holds it."""
    path = run_lock_path(out_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = lock_pid(path)
            if pid == os.getpid():
                return True
            if pid and pid_alive(pid):
                return False
            path.unlink(missing_ok=True)  # stale: its runner is gone
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return True
    return False


def release_lock(out_dir: Path) -> None:
    path = run_lock_path(out_dir)
    if lock_pid(path) == os.getpid():
        path.unlink(missing_ok=True)


# -- what each run needs ------------------------------------------------------------------------
def partial_path(out_dir: Path) -> Path:
    return out_dir.with_name(out_dir.name + PARTIAL)


def _config_diff(run_dir: Path, config: TransferConfig, seed: int) -> list[str]:
    """Fields where the run directory's resolved config differs from the recipe's."""
    import yaml

    try:
        stored = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
    except (OSError, yaml.YAMLError):
        return ["config.yaml"]
    wanted = {"seed": seed, **config.resolved()}
    return sorted(k for k in wanted if stored.get(k) != wanted[k])


@dataclasses.dataclass
class Job:
    spec: RunSpec
    mode: str  # "start" or "resume"
    log_path: Path
    process: subprocess.Popen | None = None
    started: float = 0.0


def plan(specs: list[RunSpec], log: Log = _stderr) -> tuple[list[Job], dict[str, int]]:
    """Decide per run: skip (finished or locked), resume, or start. Takes the locks of the
    runs it will do; the caller releases them."""
    jobs: list[Job] = []
    counts = {"finished": 0, "locked": 0, "resume": 0, "start": 0}
    for spec in specs:
        out, partial = spec.out_dir, partial_path(spec.out_dir)
        if (out / "summary.json").exists():
            counts["finished"] += 1
            diff = _config_diff(out, spec.config, spec.seed)
            if diff:
                log(f"note: {spec.label} is finished with other settings ({', '.join(diff)}); "
                    f"kept as is; delete {out} to rerun it")
            continue
        if not acquire_lock(out):
            counts["locked"] += 1
            log(f"skip {spec.label}: locked by a running process (pid "
                f"{lock_pid(run_lock_path(out))})")
            continue
        inner_pid = live_writer(partial) if partial.exists() else 0
        if inner_pid:
            release_lock(out)
            counts["locked"] += 1
            log(f"skip {spec.label}: {partial} is being written by pid {inner_pid}")
            continue
        mode = "start"
        if partial.exists():
            diff = _config_diff(partial, spec.config, spec.seed)
            if (partial / "checkpoint.safetensors").exists() and not diff:
                mode = "resume"
            else:
                why = f"its settings differ ({', '.join(diff)})" if diff else "no checkpoint"
                log(f"restart {spec.label}: {partial} has {why}")
                shutil.rmtree(partial)
        counts[mode] += 1
        jobs.append(Job(spec, mode, out.parent / f"{out.name}.log"))
    return jobs, counts


def check_algorithms(jobs: list[Job]) -> None:
    """Fail before anything starts if a run's algorithm module is not in this checkout."""
    import importlib.util

    from rc_offline.transfer.single import ALGORITHMS

    for algorithm in sorted({j.spec.config.algorithm for j in jobs}):
        module = ALGORITHMS[algorithm].split(":")[0]
        if importlib.util.find_spec(module) is None:
            names = sorted({j.spec.variant for j in jobs if j.spec.config.algorithm == algorithm})
            raise RcOfflineError(f"algorithm {algorithm!r} (variants {', '.join(names)}) needs "
                                 f"{module}, which is not in this checkout yet")


# -- datasets ---------------------------------------------------------------------------------
def _dataset_mismatch(spec: DatasetSpec, path: Path) -> str | None:
    meta_path = path / "meta" / "rc_offline.json"
    if not meta_path.exists():
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError):
        return f"{meta_path} is unreadable"
    have = {"robot": (meta.get("robot") or {}).get("name"),
            "task": (meta.get("task") or {}).get("name"), "policy": meta.get("policy"),
            "episodes": meta.get("episodes"), "seed": meta.get("seed")}
    want = dataclasses.asdict(spec)
    wrong = [f"{k} {have[k]!r} (recipe: {want[k]!r})" for k in want
             if have[k] is not None and have[k] != want[k]]
    return ", ".join(wrong) or None


def ensure_datasets(loaded: LoadedRecipe, needed: set[str], datasets_dir: str | Path = "datasets",
                    log: Log = _stderr) -> list[Path]:
    """Collect the recipe's source datasets in ``needed`` (paths) that are not on disk yet."""
    collected = []
    for spec, path in loaded.datasets(datasets_dir):
        if str(path) not in needed:
            continue
        if path.exists():
            wrong = _dataset_mismatch(spec, path)
            if wrong:
                raise RcOfflineError(f"{path}: exists but differs from recipe {loaded.id}'s "
                                     f"source: {wrong}; move it away to collect it again")
            continue
        from rc_offline.data.lerobot_io import write_dataset, writer_lock
        from rc_offline.envs.rollout import rollout_transitions

        start = time.perf_counter()
        log(f"collecting {path} ({spec.robot}/{spec.task}, {spec.policy}, {spec.episodes} "
            f"episodes, seed {spec.seed})")
        with writer_lock(path):
            if not path.exists():  # another runner may have written it meanwhile
                write_dataset(rollout_transitions(spec.robot, spec.task, spec.policy,
                                                  spec.episodes, seed=spec.seed), path)
        log(f"collected {path} in {time.perf_counter() - start:.0f} s")
        collected.append(path)
    return collected


# -- processes --------------------------------------------------------------------------------
def transfer_argv(config: TransferConfig, seed: int, out: Path) -> list[str]:
    """``rc-offline transfer`` flags reproducing ``config`` exactly."""
    argv = ["--seed", str(seed), "--out", str(out)]
    for f in dataclasses.fields(TransferConfig):
        value, flag = getattr(config, f.name), "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, list):
            if value:
                argv += [flag, *map(str, value)]
        else:
            argv += [flag, repr(value) if isinstance(value, float) else str(value)]
    return argv


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               PYTHONUNBUFFERED="1")
    env.setdefault("HF_HUB_OFFLINE", "1")
    return env


def command(job: Job) -> list[str]:
    base = [sys.executable, "-m", "rc_offline.cli", "transfer"]
    if job.mode == "resume":
        return [*base, "--resume", str(partial_path(job.spec.out_dir)), "--quiet"]
    config = dataclasses.replace(job.spec.config, threads=1)
    return [*base, *transfer_argv(config, job.spec.seed, job.spec.out_dir), "--quiet"]


def _launch(job: Job) -> None:
    job.log_path.parent.mkdir(parents=True, exist_ok=True)
    with job.log_path.open("w") as fh:
        job.process = subprocess.Popen(command(job), stdout=fh, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, env=child_env())
    job.started = time.perf_counter()


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


@dataclasses.dataclass
class RunResult:
    spec: RunSpec
    ok: bool
    wall_s: float
    summary: dict | None = None
    error: str = ""


@dataclasses.dataclass
class RecipeResult:
    recipe_id: str
    counts: dict[str, int]
    results: list[RunResult]

    @property
    def failed(self) -> list[RunResult]:
        return [r for r in self.results if not r.ok]


def run_recipe(loaded: LoadedRecipe, runs_dir: str | Path = "runs", seeds: int | None = None,
               jobs: int = 1, updates: int | None = None, datasets_dir: str | Path = "datasets",
               log: Log = _stderr, variants: list[str] | None = None) -> RecipeResult:
    """Run (or resume) every variant x seed of ``loaded``; returns what happened."""
    if jobs < 1:
        raise RcOfflineError(f"--jobs must be >= 1, got {jobs}")
    specs = loaded.expand(runs_dir, seeds=seeds, updates=updates, variants=variants)
    todo, counts = plan(specs, log)
    results: list[RunResult] = []
    try:
        check_algorithms(todo)
        needed = {p for j in todo if j.spec.config.baseline != "target"
                  for p in j.spec.config.source}
        ensure_datasets(loaded, needed, datasets_dir, log)
        log(f"{loaded.id}: {len(specs)} runs: {counts['finished']} finished, "
            f"{counts['locked']} locked, {counts['resume']} to resume, {counts['start']} to "
            f"start; {min(jobs, max(len(todo), 1))} at a time")
        results = _execute(todo, jobs, log)
    finally:
        for job in todo:
            release_lock(job.spec.out_dir)
    return RecipeResult(loaded.id, counts, results)


def _execute(todo: list[Job], jobs: int, log: Log) -> list[RunResult]:
    pending, running, results = deque(todo), [], []
    total = len(todo)
    try:
        while pending or running:
            while pending and len(running) < jobs:
                job = pending.popleft()
                _launch(job)
                running.append(job)
            time.sleep(POLL_S)
            for job in [j for j in running if j.process.poll() is not None]:
                running.remove(job)
                results.append(_finish(job))
                log(_progress_line(results[-1], len(results), total))
    except BaseException:
        for job in running:  # leave .partial checkpoints behind for the next `run`
            job.process.terminate()
        for job in running:
            try:
                job.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                job.process.kill()
                job.process.wait()
        raise
    return results


def _finish(job: Job) -> RunResult:
    wall = time.perf_counter() - job.started
    summary_path = job.spec.out_dir / "summary.json"
    if job.process.returncode == 0 and summary_path.exists():
        return RunResult(job.spec, True, wall, json.loads(summary_path.read_text()))
    return RunResult(job.spec, False, wall,
                     error=f"exit {job.process.returncode}: {_last_line(job.log_path)}")


def _progress_line(result: RunResult, k: int, total: int) -> str:
    head = f"[{k}/{total}] {result.spec.variant} seed {result.spec.seed}"
    if not result.ok:
        return f"{head}: FAILED after {result.wall_s:.0f} s ({result.error}); log {result.spec.out_dir}.log"
    s = result.summary

    def num(key: str, digits: int) -> str:
        value = s.get(key)
        return "n/a" if value is None else f"{float(value):.{digits}f}"

    return (f"{head}: score {num('final_score', 1)}, success {num('final_success', 2)}, "
            f"target steps {s.get('target_steps_used')}, {result.wall_s:.0f} s")
