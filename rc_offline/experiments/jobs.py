"""The job model of a recipe run, shared by both backends: what a run is (:class:`Job`, a
process of stacked seeds :class:`JobGroup`), its lock, start or resume (:func:`decide_mode`),
its command line (:func:`transfer_args`, :func:`config_argv`), its threads
(:func:`thread_share`), running it in this process (:func:`run_in_this_process`, what a Ray
worker does), its :class:`RunResult` and the :class:`Progress` lines. ``runner`` (the local
backend and the dispatch) and ``ray_backend`` both build on it; it imports neither.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from rc_offline.errors import RcOfflineError
from rc_offline.experiments.recipes import DatasetSpec, LearnerSpec, LoadedRecipe, RunSpec
from rc_offline.locks import lock_pid, pid_alive
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.rundir import PARTIAL, live_writer
from rc_offline.transfer.threads import busy_between, cores_taken, cpu_jiffies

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
    return sorted(k for k in wanted
                  if k not in HOW_NOT_WHAT and not _same_setting(k, stored.get(k), wanted[k]))


# how a run was executed, not what it computes: a run started with two threads in a process
# of several seeds resumes (and counts as finished) for a recipe that says one
HOW_NOT_WHAT = {"threads"}


# settings whose default changed to a value meaning the same: (old default, new default)
# (a run older than a setting stores no value for it: None)
LEGACY_DEFAULTS = {"source_robot": ("arm1", ""), "source_task": ("euclid", ""),
                   "init": (None, ""), "select_steps": (None, 0),
                   "inverse_warmup": (None, 500), "inverse_max_disagreement": (None, 0.1),
                   "actor_average": (None, 0.0), "select_margin": (None, 0.0),
                   "critic_layer_norm": (None, False)}


def _same_setting(key: str, stored, wanted) -> bool:
    return stored == wanted or LEGACY_DEFAULTS.get(key) == (stored, wanted)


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
        mode = decide_mode(spec, log)
        counts[mode] += 1
        jobs.append(Job(spec, mode, out.parent / f"{out.name}.log"))
    return jobs, counts


def decide_mode(spec: RunSpec, log: Log = _stderr) -> str:
    """"resume" a ``.partial`` run with a checkpoint and the recipe's settings, else "start"
    (clearing what a start would refuse). The caller holds the run's lock; the Ray backend
    calls it again in the worker, where a retried run finds its last checkpoint."""
    partial = partial_path(spec.out_dir)
    if not partial.exists():
        return "start"
    diff = _config_diff(partial, spec.config, spec.seed)
    if (partial / "checkpoint.safetensors").exists() and not diff:
        return "resume"
    why = f"its settings differ ({', '.join(diff)})" if diff else "no checkpoint"
    log(f"restart {spec.label}: {partial} has {why}")
    shutil.rmtree(partial)
    return "start"


def check_algorithms(jobs: list[Job]) -> None:
    """Fail before anything starts if a run's algorithm module is not in this checkout."""
    import importlib.util

    from rc_offline.transfer.loop import ALGORITHMS

    for algorithm in sorted({j.spec.config.algorithm for j in jobs}):
        module = ALGORITHMS[algorithm].split(":")[0]
        if importlib.util.find_spec(module) is None:
            names = sorted({j.spec.variant for j in jobs if j.spec.config.algorithm == algorithm})
            raise RcOfflineError(f"algorithm {algorithm!r} (variants {', '.join(names)}) needs "
                                 f"{module}, which is not in this checkout yet")


# -- datasets ---------------------------------------------------------------------------------
def _dataset_mismatch(spec: DatasetSpec, path: Path) -> str | None:
    meta_path = path / "meta" / "rc_offline.json"
    if spec.origin != "collect" or not meta_path.exists():  # brought in: it is what it is
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError):
        return f"{meta_path} is unreadable"
    have = {"robot": (meta.get("robot") or {}).get("name"),
            "task": (meta.get("task") or {}).get("name"), "policy": meta.get("policy"),
            "episodes": meta.get("episodes"), "seed": meta.get("seed")}
    want = {k: v for k, v in dataclasses.asdict(spec).items() if k in have}
    if spec.replay_run is not None:  # a training's buffer: its own episodes, no policy name
        want = {k: want[k] for k in ("robot", "task")}
    wrong = [f"{k} {have[k]!r} (recipe: {want[k]!r})" for k in want
             if have[k] is not None and have[k] != want[k]]
    return ", ".join(wrong) or None


def missing_datasets(loaded: LoadedRecipe, needed: set[str],
                     datasets_dir: str | Path = "datasets") -> list[tuple[DatasetSpec, Path]]:
    """The recipe's source datasets in ``needed`` (paths) that are not on disk yet; one on
    disk that differs from the recipe is an error, before anything runs."""
    missing = []
    for spec, path in loaded.datasets(datasets_dir):
        if str(path) not in needed:
            continue
        if spec.origin == "folder" and not path.exists():
            raise RcOfflineError(f"{path}: recipe {loaded.id} reads this dataset folder, which "
                                 "does not exist; fix 'folder' or collect it there")
        if path.exists():
            wrong = _dataset_mismatch(spec, path)
            if wrong:
                raise RcOfflineError(f"{path}: exists but differs from recipe {loaded.id}'s "
                                     f"source: {wrong}; move it away to collect it again")
            continue
        missing.append((spec, path))
    return missing


def collect_dataset(spec: DatasetSpec, path: Path, log: Log = _stderr) -> None:
    """Collect one source dataset (under its writer lock: another runner may be at it), or
    bring in one that exists elsewhere (a Minari id, a Hub repo id)."""
    from rc_offline.data.lerobot_io import write_dataset, writer_lock
    from rc_offline.envs.rollout import rollout_transitions

    if spec.origin != "collect":
        _bring_in(spec, path, log)
        return
    _check_source_run(spec, path)
    start = time.perf_counter()
    if spec.replay_run is not None:
        log(f"exporting {path} (the replay buffer of {spec.replay_run})")
    else:
        log(f"collecting {path} ({spec.robot}/{spec.task}, {spec.policy}, {spec.episodes} "
            f"episodes, seed {spec.seed})")
    with writer_lock(path):
        if not path.exists():  # another runner may have written it meanwhile
            if spec.replay_run is not None:
                from rc_offline.transfer.replay import replay_transitions

                write_dataset(replay_transitions(spec.replay_run), path)
            else:
                from rc_offline.transfer.rundir import load_policy  # for run:PATH policies

                write_dataset(rollout_transitions(spec.robot, spec.task, spec.policy,
                                                  spec.episodes, seed=spec.seed,
                                                  load_run=load_policy), path)
    log(f"collected {path} in {time.perf_counter() - start:.0f} s")


def _bring_in(spec: DatasetSpec, path: Path, log: Log) -> None:
    """A recipe's Minari or Hub dataset, written into ``path`` once (never half-written)."""
    start = time.perf_counter()
    if spec.origin == "minari":
        from rc_offline.data.minari_io import import_minari

        log(f"importing {path} (the local Minari dataset {spec.minari})")
        import_minari(spec.minari, path)
        log(f"imported {path} in {time.perf_counter() - start:.0f} s")
    else:
        from rc_offline.data.hub import pull

        log(f"pulling {path} (the Hub dataset {spec.repo_id})")
        pull(spec.repo_id, out=path)
        log(f"pulled {path} in {time.perf_counter() - start:.0f} s")


def _check_source_run(spec: DatasetSpec, path: Path) -> None:
    """A dataset made from a trained run needs that run: say how to train it."""
    run = spec.run_policy
    if run is None or (Path(run) / "checkpoint.safetensors").exists():
        return
    raise RcOfflineError(
        f"{path}: missing, and its source run {run} is not trained yet; add it to the "
        "recipe's 'source_runs' (robot, task, budget, updates, stop_score) or train it first "
        f"(rc-offline transfer --baseline target --robot {spec.robot} --task {spec.task} "
        f"--budget 240k --updates 300000 --stop-score 33 --out {run}; docs/RESULTS.md, "
        "'Source policies and D4RL-style datasets')")


# -- source runs --------------------------------------------------------------------------
def needed_source_runs(loaded: LoadedRecipe, missing: list[tuple[DatasetSpec, Path]],
                       learners: list[LearnerSpec] = ()) -> list[RunSpec]:
    """The recipe's source runs that a missing dataset is collected from, or a missing
    learner is made of (``from_run``), finished or not."""
    from rc_offline.learners.folder import is_learner

    wanted = {str(Path(spec.run_policy)) for spec, _ in missing if spec.run_policy}
    wanted |= {str(Path(spec.from_run)) for spec in learners
               if spec.from_run and not is_learner(spec.path)}
    return [run for run in loaded.source_runs() if str(run.out_dir) in wanted]


def plan_source_runs(loaded: LoadedRecipe, missing: list[tuple[DatasetSpec, Path]],
                     log: Log = _stderr, learners: list[LearnerSpec] = ()) -> list[Job]:
    """Jobs for the needed source runs not finished yet (their locks taken: release them).
    One another runner is training is waited for."""
    specs, plan_log = needed_source_runs(loaded, missing, learners), log
    while True:
        todo, counts = plan(specs, plan_log)
        if not counts["locked"]:
            return todo
        for job in todo:  # try again once the other runner is done
            release_lock(job.spec.out_dir)
        if plan_log is log:  # the plan's lines and the wait are said once
            log(f"waiting for {counts['locked']} source run(s) another runner is training")
            plan_log = _silent
        time.sleep(5)


def _silent(line: str) -> None:
    pass


def train_source_run(job: Job, log: Log = _stderr) -> None:
    """Train (or resume) one source run in a child process whose progress bar is this
    terminal's; a failure is one line (the child's own error is printed above it)."""
    run, config = job.spec.out_dir, job.spec.config
    stop = f", until score {config.stop_score:g}" if config.stop_score is not None else ""
    log(f"{'resuming' if job.mode == 'resume' else 'training'} source run {run} "
        f"({config.robot}/{config.task}, up to {config.updates} updates{stop}; the datasets "
        "are collected from it)")
    start = time.perf_counter()
    argv = [a for a in transfer_args(job) if a != "--quiet"]
    child = subprocess.Popen([sys.executable, "-m", "rc_offline.cli", *argv],
                             env=child_env(1), stdin=subprocess.DEVNULL)
    try:
        code = child.wait()
    except BaseException:  # Ctrl-C (the child got it too) or a kill: let it checkpoint
        child.send_signal(signal.SIGINT)
        try:
            child.wait(timeout=60)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        raise
    if code or not (run / "summary.json").exists():
        raise RcOfflineError(f"source run {run} failed (exit {code}, its error above); "
                             "rc-offline run again resumes it from its last checkpoint")
    log(f"trained {run} in {time.perf_counter() - start:.0f} s")


def ensure_datasets(loaded: LoadedRecipe, needed: set[str], datasets_dir: str | Path = "datasets",
                    log: Log = _stderr) -> list[Path]:
    """Collect the recipe's source datasets in ``needed`` (paths) that are not on disk yet."""
    collected = []
    for spec, path in missing_datasets(loaded, needed, datasets_dir):
        collect_dataset(spec, path, log)
        collected.append(path)
    return collected


def needed_sources(todo: list[Job], loaded: LoadedRecipe | None = None) -> set[str]:
    """Dataset paths the runs in ``todo`` read, and those their learners pretrain on."""
    needed = {p for j in todo if j.spec.config.baseline != "target" for p in j.spec.config.source}
    return needed | {spec.source for spec in needed_learners(todo, loaded)}


# -- pretrained learners ---------------------------------------------------------------------
def needed_learners(todo: list[Job], loaded: LoadedRecipe | None) -> list[LearnerSpec]:
    """The recipe's learners (``init: pretrained``, ``start_candidates``) that runs in
    ``todo`` may start from."""
    if loaded is None:
        return []
    wanted = {path for j in todo for path in (j.spec.config.init, *j.spec.config.start_candidates)}
    return [spec for path, spec in sorted(loaded.learners.items()) if path in wanted]


def learner_mismatch(spec: LearnerSpec) -> str | None:
    """Why the learner folder on disk is not the one ``spec`` pretrains (another dataset,
    by fingerprint, or other settings); None if it is."""
    from rc_offline.learners.folder import dataset_fingerprint, read_learner
    from rc_offline.transfer.pretrain import TRAINING_SETTINGS

    info = read_learner(spec.path)
    if info.config["dataset"]["fingerprint"] != dataset_fingerprint(Path(spec.source)):
        return f"it was pretrained on another dataset than {spec.source} (fingerprints differ)"
    stored, wanted = info.config.get("pretrain", {}), dataclasses.asdict(spec.pretrain_spec())
    if spec.from_run:
        return _run_learner_mismatch(info, spec.from_run)
    # a learner older than a setting stores none: LEGACY_DEFAULTS reads it as the old value
    wrong = [k for k in TRAINING_SETTINGS if not _same_setting(k, stored.get(k), wanted[k])]
    wrong += ["from_run"] * bool(stored.get("from_run"))
    return f"its settings differ ({', '.join(wrong)})" if wrong else None


def _run_learner_mismatch(info, run: str) -> str | None:
    """Why a learner made ``--from-run`` is not the final policy of ``run`` as it is now."""
    from rc_offline.learners.folder import file_sha256

    made_from = info.config.get("run") or {}
    if Path(made_from.get("path", "")) != Path(run):
        return f"it is not made from the run {run}"
    checkpoint = Path(run) / "checkpoint.safetensors"
    if checkpoint.exists() and file_sha256(checkpoint) != made_from.get("checkpoint_sha256"):
        return f"the run {run} was trained again after it was made (checkpoints differ)"
    return None


def ensure_learner(spec: LearnerSpec, log: Log = _stderr, progress: bool = False) -> None:
    """Pretrain ``spec``'s learner unless it is on disk (continuing an interrupted
    pretraining), under its writer lock: another runner may be at it."""
    from rc_offline.data.lerobot_io import writer_lock
    from rc_offline.learners.folder import is_learner
    from rc_offline.transfer.pretrain import pretrain, resume_pretrain, training_dir

    path = Path(spec.path)
    with writer_lock(path):
        if not is_learner(path):
            start = time.perf_counter()
            partial = training_dir(path).with_name(training_dir(path).name + PARTIAL)
            if partial.exists() or training_dir(path).exists():
                log(f"resuming the pretraining of {path} on {spec.source}")
                resume_pretrain(path, progress=progress)
            elif spec.from_run:
                log(f"making {path} from the policy of {spec.from_run} "
                    "(no update; scored on its dataset's world)")
                pretrain(spec.source, path, spec.pretrain_spec(), progress=progress,
                         command=f"rc-offline pretrain --source {spec.source} --from-run "
                         f"{spec.from_run} --out {path}")
            else:
                log(f"pretraining {path} on {spec.source} "
                    f"({spec.pretrain_spec().updates} updates; every variant with init: "
                    "pretrained starts from it)")
                pretrain(spec.source, path, spec.pretrain_spec(), progress=progress,
                         command=f"rc-offline pretrain --source {spec.source} --out {path}")
            log(f"pretrained {path} in {time.perf_counter() - start:.0f} s")
    wrong = learner_mismatch(spec)
    if wrong:
        raise RcOfflineError(f"{path}: exists but is not this recipe's learner: {wrong}; "
                             "move it away to pretrain it again")


def ensure_learners(todo: list[Job], loaded: LoadedRecipe, log: Log = _stderr) -> None:
    """Pretrain (once) the learners the runs in ``todo`` start from."""
    for spec in needed_learners(todo, loaded):
        ensure_learner(spec, log, progress=True)


# -- processes --------------------------------------------------------------------------------
def transfer_argv(config: TransferConfig, seed: int, out: Path) -> list[str]:
    """``rc-offline transfer`` flags reproducing ``config`` exactly, for one seed."""
    return ["--seed", str(seed), "--out", str(out), *config_argv(config)]


def config_argv(config: TransferConfig) -> list[str]:
    """The flags of every ``TransferConfig`` field."""
    argv = []
    for f in dataclasses.fields(TransferConfig):
        value, flag = getattr(config, f.name), "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, list):
            if value:
                argv += [flag, *map(str, value)]
        elif value is None:  # an optional setting left unset: its default, no flag
            continue
        else:
            argv += [flag, repr(value) if isinstance(value, float) else str(value)]
    return argv


# one BLAS/OpenMP thread per run and unbuffered logs: a child process's or a Ray worker's
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                  "PYTHONUNBUFFERED": "1"}


def child_env(threads: int = 1) -> dict[str, str]:
    env = {**os.environ, **ONE_THREAD_ENV}
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[key] = str(threads)
    env.setdefault("HF_HUB_OFFLINE", "1")
    return env


def transfer_args(job: Job) -> list[str]:
    """What a run is: the ``rc-offline transfer`` arguments of ``job`` (one torch thread)."""
    if job.mode == "resume":
        return ["transfer", "--resume", str(partial_path(job.spec.out_dir)), "--quiet"]
    config = dataclasses.replace(job.spec.config, threads=1)
    return ["transfer", *transfer_argv(config, job.spec.seed, job.spec.out_dir), "--quiet"]


@dataclasses.dataclass
class JobGroup:
    """Runs of one variant, one mode and one config done by one process (the seed axis)."""

    jobs: list[Job]
    threads: int = 1
    process: subprocess.Popen | None = None
    started: float = 0.0

    @property
    def log_path(self) -> Path:
        """The process's log: ``seed<k>.log`` for one run, ``seeds_0_1_2.log`` for several
        (each run's ``seed<k>.log`` then links to it)."""
        if len(self.jobs) == 1:
            return self.jobs[0].log_path
        first = self.jobs[0].spec.out_dir
        return first.parent / f"seeds_{'_'.join(str(j.spec.seed) for j in self.jobs)}.log"


def group_args(group: JobGroup) -> list[str]:
    """The ``rc-offline transfer`` arguments of a group: ``--seeds`` into the variant's
    folder, or ``--resume`` of every partial run."""
    if len(group.jobs) == 1 and group.threads == 1:
        return transfer_args(group.jobs[0])
    if group.jobs[0].mode == "resume":  # threads: as each run was started
        return ["transfer", "--resume",
                *[str(partial_path(j.spec.out_dir)) for j in group.jobs], "--quiet"]
    first = group.jobs[0].spec
    config = dataclasses.replace(first.config, threads=group.threads)
    seeds = ",".join(str(j.spec.seed) for j in group.jobs)
    return ["transfer", *config_argv(config), "--seeds", seeds, "--out",
            str(first.out_dir.parent), "--quiet"]


def busy_cores(interval: float = 0.3) -> float:
    """How many cores other processes keep busy now: the machine's non-idle CPU time over
    ``interval`` seconds (``/proc/stat``), in cores; 0.0 where that cannot be read."""
    first = cpu_jiffies()
    time.sleep(interval)
    second = cpu_jiffies()
    return 0.0 if first is None or second is None else busy_between(first, second)


def thread_share(jobs: int, processes: int, busy: float = 0.0) -> int:
    """Torch threads for each of ``min(jobs, processes)`` concurrent processes: the free
    cores split evenly, a core counted as taken when others keep it at least half busy."""
    free = (os.cpu_count() or 1) - cores_taken(busy)
    return max(1, free // max(1, min(jobs, processes)))


def group_jobs(todo: list[Job], seeds_per_process: int | None, jobs: int,
               threads: int | None = None, busy: float = 0.0) -> list[JobGroup]:
    """Put the runs of one variant (same mode, same config) into processes of
    ``seeds_per_process`` seeds. None: as many as keep ``jobs`` processes busy (all seeds of
    a variant when there are at least ``jobs`` variants). Each process gets its share of the
    free cores as threads (``busy``: cores other processes keep busy, counted when at least
    half busy): a stacked update is large enough to use a second thread (measured in
    docs/BENCHMARKS.md), a single run's is not (one thread, as before), and two threads
    beside a busy neighbour collapse. ``threads`` sets the threads of every process
    instead."""
    buckets: dict[tuple, list[Job]] = {}
    for job in todo:
        key = (str(job.spec.out_dir.parent), job.mode)
        if job.spec.out_dir.name != f"seed{job.spec.seed}":
            key = (*key, job.spec.label)  # not the recipe layout: a process of its own
        buckets.setdefault(key, []).append(job)
    groups = []
    for bucket in buckets.values():
        size = seeds_per_process
        if size is None:
            processes = max(1, -(-jobs // len(buckets)))
            size = -(-len(bucket) // processes)
        for i in range(0, len(bucket), size):
            groups.append(JobGroup(bucket[i:i + size]))
    share = thread_share(jobs, len(groups), busy)
    for group in groups:
        group.threads = threads or (share if len(group.jobs) > 1 else 1)
    return groups


def command(job: Job | JobGroup) -> list[str]:
    """The local backend's child process: ``rc-offline transfer`` in a fresh interpreter."""
    argv = transfer_args(job) if isinstance(job, Job) else group_args(job)
    return [sys.executable, "-m", "rc_offline.cli", *argv]


def link_logs(group: JobGroup) -> None:
    """Make the group's log folder; each run's own log name leads to its process's log."""
    group.log_path.parent.mkdir(parents=True, exist_ok=True)
    for job in group.jobs:
        if job.log_path != group.log_path:
            job.log_path.unlink(missing_ok=True)
            job.log_path.symlink_to(group.log_path.name)


def run_in_this_process(job: Job | JobGroup, header: list[str] | None = None,
                        append: bool = False) -> list[RunResult]:
    """The same run (or group of runs) as :func:`command`, in this process (a Ray worker):
    the CLI's own ``main`` on the same arguments, its output into the log the child's would
    go to. A user error is exit 2 and its one line, as in the child; an unexpected
    exception's traceback goes to the log (exit 1), not to the driver's screen. One result
    per run."""
    import traceback

    from rc_offline.cli import main
    from rc_offline.errors import as_write_error

    group = job if isinstance(job, JobGroup) else JobGroup([job])
    start = time.perf_counter()
    try:
        link_logs(group)
        fh = group.log_path.open("a" if append else "w")
    except OSError as err:  # a full or read-only runs dir: fail the runs once, with one line
        failed = as_write_error(err, group.log_path, "run rc-offline run again")
        if failed is None:
            raise
        return [RunResult(j.spec, False, 0.0, error=str(failed)) for j in group.jobs]
    tee = _LastLine(fh)
    with contextlib.closing(tee), contextlib.redirect_stdout(tee), \
            contextlib.redirect_stderr(tee):
        for line in header or []:
            print(line, flush=True)
        try:
            code = main(group_args(group))
        except SystemExit as stop:  # argparse: a user error, exit 2 as in a child process
            code = stop.code if isinstance(stop.code, int) else 2
        except Exception:
            traceback.print_exc()
            code = 1
    results = []
    for j in group.jobs:
        result = run_result(j.spec, code, time.perf_counter() - start, group.log_path)
        if not result.ok and tee.lost and tee.last:  # the log missed the error line: say it
            result = dataclasses.replace(result, error=f"exit {code}: {tee.last}")
        results.append(result)
    return results


class _LastLine(io.TextIOBase):
    """An in-process run's stdout and stderr: into its log, and the last line kept here, so
    the driver still gets the run's one-line error when the disk is too full to log it."""

    def __init__(self, fh) -> None:
        self.fh, self.last, self.lost = fh, "", False

    def write(self, text: str) -> int:
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        if lines:
            self.last = lines[-1]
        if not self.lost:
            try:
                self.fh.write(text)
                self.fh.flush()
            except OSError:
                self.lost = True  # a refused log write must not become the run's error
        return len(text)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.fh.close()
        super().close()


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
    attempts: int = 1  # > 1: Ray retried it after its worker died


def run_result(spec: RunSpec, returncode: int, wall_s: float, log_path: Path) -> RunResult:
    """A run succeeded if it exited 0 and left ``summary.json``; else the log's last line."""
    summary_path = spec.out_dir / "summary.json"
    if returncode == 0 and summary_path.exists():
        return RunResult(spec, True, wall_s, json.loads(summary_path.read_text()))
    return RunResult(spec, False, wall_s, error=f"exit {returncode}: {_last_line(log_path)}")


class Progress:
    """The driver's line per finished run, with done / running / failed / left and an ETA
    from the mean wall time of the runs finished so far (both backends print it)."""

    def __init__(self, total: int, slots: int, log: Log):
        self.total, self.slots, self.log = total, max(slots, 1), log
        self.results: list[RunResult] = []

    def finished(self, result: RunResult, running: int, left: int) -> None:
        self.results.append(result)
        self.log(f"{_progress_line(result, len(self.results), self.total)} | "
                 f"{self.status(running, left)}")

    def status(self, running: int, left: int) -> str:
        failed = sum(not r.ok for r in self.results)
        done = len(self.results) - failed
        return (f"done {done}, running {running}, failed {failed}, left {left}, "
                f"ETA {self.eta(running + left)}")

    def eta(self, remaining: int) -> str:
        walls = [r.wall_s for r in self.results if r.ok]
        if not remaining:
            return "0 s"
        if not walls:
            return "n/a"
        # runs go `slots` at a time; each takes about as long as the ones done so far
        seconds = math.ceil(remaining / self.slots) * sum(walls) / len(walls)
        return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def _progress_line(result: RunResult, k: int, total: int) -> str:
    head = f"[{k}/{total}] {result.spec.variant} seed {result.spec.seed}"
    retried = f", attempt {result.attempts}" if result.attempts > 1 else ""
    if not result.ok:
        return (f"{head}: FAILED after {result.wall_s:.0f} s{retried} ({result.error}); "
                f"log {result.spec.out_dir}.log")
    s = result.summary

    def num(key: str, digits: int) -> str:
        value = s.get(key)
        return "n/a" if value is None else f"{float(value):.{digits}f}"

    return (f"{head}: score {num('final_score', 1)}, success {num('final_success', 2)}, "
            f"target steps {s.get('target_steps_used')}, {result.wall_s:.0f} s{retried}")
