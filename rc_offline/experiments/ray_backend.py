"""``rc-offline run --backend ray``: every (variant, seed) run is a Ray task, or with
``--seeds-per-process K`` every group of K seeds of a variant (stepped together, the seed
axis).

What a run is lives in ``jobs.py``: a run task calls :func:`jobs.run_in_this_process`,
the same ``rc-offline transfer`` arguments (:func:`jobs.group_args`) the local backend's
child process gets, through the CLI's own ``main``, in the Ray worker (one CPU, one torch
thread; ``gpus_per_run`` of a GPU when the run's device is ``cuda``).

Faults. Ray re-runs a task whose worker died (SIGKILL, OOM killer, node removed) up to
:data:`MAX_RETRIES` times; the task asks :func:`jobs.decide_mode` again when it starts, so
a retry resumes from the run's last checkpoint in its ``.partial`` directory, which resumes
to the uninterrupted result (``tests/test_reliability_resume.py``); a group's runs whose
checkpoints stand at the same update resume together. A user error is not an
exception here: the CLI turns it into exit 2 and one line, the task returns that as a failed
:class:`RunResult`, and nothing else is retried either (``retry_exceptions=False``).

Datasets. A missing source dataset is collected by its own task; each run that reads it gets
the collection's ObjectRef as an argument, so Ray starts the run only once the dataset is on
disk (and fails it with the collection's error if collecting failed).

Source runs. A dataset collected from a source policy the recipe trains (``source_runs``)
waits for that training, its own task (a run like any other: resumed from its checkpoint when
its worker dies).

Learners. A learner the runs start from (``init: pretrained``) is pretrained by its own task,
after its dataset's collection where that is missing too; the runs get its ObjectRef as
their datasets' (a pretraining killed with its worker resumes from its checkpoint).

Locks and paths. The driver holds every run's lock (``jobs.plan``) for the whole call, so
no other ``rc-offline run`` on the driver's machine starts the same run; the task runs in the
driver's working directory, so ``--runs-dir``, ``--datasets-dir`` and the recipe's dataset
paths name the same files on every node where that directory is a shared filesystem mounted
at the same path (docs/SCALE.md).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import socket
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from rc_offline.errors import RcOfflineError, os_error_line
from rc_offline.experiments.jobs import (
    ONE_THREAD_ENV,
    POLL_S,
    Job,
    JobGroup,
    Log,
    Progress,
    RunResult,
    collect_dataset,
    decide_mode,
    ensure_learner,
    group_jobs,
    partial_path,
    run_in_this_process,
    run_result,
)
from rc_offline.experiments.recipes import DatasetSpec, LearnerSpec
from rc_offline.locks import lock_pid

INSTALL_HINT = "pip install 'rc-offline[ray]'"
MAX_RETRIES = 3  # worker deaths per run before it counts as failed
HEARTBEAT_S = 60.0  # a status line at least this often while runs are going
# what jobs.child_env gives the local backend's processes


def require_ray() -> ModuleType:
    """The ``ray`` module, or the one line that says how to install it."""
    try:
        import ray
    except ImportError as err:
        if err.name == "ray":
            raise RcOfflineError("--backend ray needs Ray, which is not installed; install it "
                                 f"with {INSTALL_HINT}") from None
        raise RcOfflineError(f"--backend ray: Ray does not import ({err}); reinstall it with "
                             f"{INSTALL_HINT}") from None
    return ray


def _one_line(err: BaseException) -> str:
    cause = getattr(err, "cause", None)  # RayTaskError wraps the task's own exception
    text = f"{type(cause).__name__}: {cause}" if cause is not None else str(err)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return (lines[0] if lines else type(err).__name__)[:300]


@contextlib.contextmanager
def connected(ray: ModuleType, address: str | None, jobs: int | None) -> Iterator[None]:
    """Connect to the cluster at ``address``, or start a local instance (``jobs`` CPUs,
    default all) that is shut down on leaving; a connection made by the caller is reused."""
    if ray.is_initialized():
        yield
        return
    env = {**ONE_THREAD_ENV, "HF_HUB_OFFLINE": os.environ.get("HF_HUB_OFFLINE", "1")}
    # each run's output goes to its own log file, not to the driver's screen
    common = {"log_to_driver": False, "logging_level": logging.WARNING,
              "runtime_env": {"env_vars": env}}
    try:
        if address:
            ray.init(address=address, **common)
        else:
            # num_cpus=None lets Ray count the CPUs itself (it reads cgroup limits)
            ray.init(address="local", num_cpus=jobs, include_dashboard=False, **common)
    except (ConnectionError, ValueError, RuntimeError, TimeoutError) as err:
        if not address:
            raise RcOfflineError(f"cannot start a local Ray instance ({_one_line(err)})") \
                from None
        auth = "" if os.environ.get("RAY_AUTH_MODE") else (
            "; a cluster with token authentication needs RAY_AUTH_MODE=token here")
        raise RcOfflineError(f"--address {address}: cannot connect to Ray ({_one_line(err)}); "
                             f"check the address (`ray status` on the head node){auth}") \
            from None
    try:
        with _sigterm_as_interrupt():
            yield
    finally:
        ray.shutdown()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (a batch system's stop, `timeout`) would kill the driver without shutting down
    the local instance it started or cancelling its tasks: make it unwind like Ctrl-C."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


class RunBoard:
    """Which runs have started, how often: the driver's `running` count, a task's attempt."""

    def __init__(self) -> None:
        self.attempts: dict[str, int] = {}

    def started(self, label: str) -> int:
        self.attempts[label] = self.attempts.get(label, 0) + 1
        return self.attempts[label]

    def snapshot(self) -> dict[str, int]:
        return dict(self.attempts)


def _attempt(board, label: str) -> int:
    """1 for the first attempt of this run, 2 for Ray's first retry, ...; 0 if unknown."""
    import ray

    try:
        return int(ray.get(board.started.remote(label), timeout=60))
    except ray.exceptions.RayError:
        return 0


# -- tasks (run in Ray workers) ------------------------------------------------------------------
def train_task(group: JobGroup, cwd: str, board) -> str:
    """Train one source run (a dataset's behaviour policy); "" when it finished, else the
    one-line reason."""
    failed = [r for r in run_task(group, cwd, board) if not r.ok]
    return f"source run {failed[0].spec.out_dir}: {failed[0].error}" if failed else ""


def collect_task(spec: DatasetSpec, path: str, cwd: str, *trainings: str) -> str:
    """Collect one source dataset (after the training of its source run, if any); "" when it
    is on disk, else the one-line reason."""
    failed = [t for t in trainings if t]
    if failed:
        return failed[0]
    try:
        os.chdir(cwd)
        collect_dataset(spec, Path(path), log=lambda line: None)
    except RcOfflineError as err:
        return f"source dataset {path}: {err}"
    except OSError as err:  # what write_dataset did not translate: still one line
        return f"source dataset {path}: {os_error_line(err) or err}"
    return ""


def pretrain_task(spec: LearnerSpec, cwd: str, *datasets: str) -> str:
    """Pretrain one learner (after its dataset's collect task, if any); "" when it is on
    disk, else the one-line reason."""
    failed = [d for d in datasets if d]
    if failed:
        return failed[0]
    try:
        os.chdir(cwd)
        ensure_learner(spec, log=lambda line: None)
    except RcOfflineError as err:
        return f"learner {spec.path}: {err}"
    except OSError as err:
        return f"learner {spec.path}: {os_error_line(err) or err}"
    return ""


def run_task(group: JobGroup, cwd: str, board, *datasets: str) -> list[RunResult]:
    """One run, or a group of seeds stepped together, in this worker; ``datasets`` are the
    results of its sources' collect tasks. One result per run."""
    host = socket.gethostname()
    try:
        os.chdir(cwd)
    except OSError:
        return _failed(group, f"{cwd} does not exist on node {host}; mount the shared "
                       "filesystem at the same path on every node")
    attempt = _attempt(board, group_label(group))
    failed = [d for d in datasets if d]
    if failed:
        return _failed(group, failed[0], attempt)
    start = time.perf_counter()
    results, todo, notes = [], [], []
    for job in group.jobs:
        if (job.spec.out_dir / "summary.json").exists():  # the last attempt finished it
            results.append(dataclasses.replace(run_result(job.spec, 0, 0.0, job.log_path),
                                               attempts=max(attempt, 1)))
            continue
        lock = partial_path(job.spec.out_dir) / ".lock"
        if attempt > 1:
            # Ray retries only after the last attempt's worker died, and the driver's run
            # lock keeps other runners out: the pid in .lock (maybe another node's) is that
            # attempt's
            lock.unlink(missing_ok=True)
        todo.append(dataclasses.replace(job, mode=decide_mode(job.spec, notes.append)))
    # the seeds of a group left at different points (a retry) go on as one process per mode
    for mode in ("start", "resume"):
        part = [job for job in todo if job.mode == mode]
        if not part:
            continue
        header = [f"ray attempt {attempt or '?'} on {host} (pid {os.getpid()}): {mode}", *notes]
        ran = run_in_this_process(JobGroup(part, group.threads), header,
                                  append=attempt != 1)  # unknown (0): keep earlier logs
        wall = time.perf_counter() - start
        results += [dataclasses.replace(r, wall_s=wall, attempts=max(attempt, 1)) for r in ran]
    for job in todo:
        lock = partial_path(job.spec.out_dir) / ".lock"
        if lock_pid(lock) == os.getpid():
            # this worker outlives the run: its pid in .lock must not look like a live writer
            lock.unlink(missing_ok=True)
    return results


def group_label(group: JobGroup) -> str:
    """The label a group's attempts are counted under: its run's, or its runs' joined."""
    return "+".join(job.spec.label for job in group.jobs)


def _failed(group: JobGroup, error: str, attempt: int = 0) -> list[RunResult]:
    return [RunResult(job.spec, False, 0.0, error=error, attempts=max(attempt, 1))
            for job in group.jobs]


# -- driver ------------------------------------------------------------------------------------
def execute(todo: list[Job], missing: list[tuple[DatasetSpec, Path]], *, address: str | None,
            jobs: int | None, gpus_per_run: float, log: Log,
            seeds_per_process: int = 1,
            learners: list[LearnerSpec] | None = None,
            trainings: list[Job] | None = None) -> list[RunResult]:
    """Run ``todo`` as Ray tasks after collecting ``missing`` datasets; results in the order
    they finished. With ``address``, ``jobs`` caps the tasks in flight. A task holds
    ``seeds_per_process`` seeds of one variant, stepped together on its one CPU."""
    ray = require_ray()
    if not todo:
        return []  # nothing to do: no cluster needed
    with connected(ray, address, jobs):
        resources = ray.cluster_resources()
        cuda = sorted(j.spec.label for j in todo if j.spec.config.device == "cuda")
        if cuda and not resources.get("GPU"):  # the tasks would wait for a GPU forever
            raise RcOfflineError(f"{len(cuda)} run(s) on cuda (e.g. {cuda[0]}), but the Ray "
                                 "cluster has no GPU; add GPU nodes or use --device cpu")
        cpus = int(resources.get("CPU", 1))
        cap = jobs if address else None
        # one torch thread per task: Ray packs tasks onto every CPU, so none is left over
        groups = group_jobs(todo, seeds_per_process, cpus, threads=1)
        return _drive(ray, groups, missing, min(cpus, cap or cpus), cap, gpus_per_run, log,
                      learners or [], trainings or [])


def _drive(ray: ModuleType, groups: list[JobGroup], missing: list[tuple[DatasetSpec, Path]],
           slots: int, cap: int | None, gpus_per_run: float, log: Log,
           learners: list[LearnerSpec], trainings: list[Job]) -> list[RunResult]:
    cwd = os.getcwd()
    board = ray.remote(num_cpus=0)(RunBoard).remote()
    collect = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(
        collect_task)
    run = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(run_task)
    train = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(train_task)
    made = {str(job.spec.out_dir): train.remote(JobGroup([job]), cwd, board) for job in trainings}
    # what a preparing task makes (a source run, a dataset, a learner) -> (path, start, verb)
    collecting = {ref: (path, time.perf_counter(), "train") for path, ref in made.items()}
    for path in made:
        log(f"training source run {path} (its own Ray task; the datasets collected from it "
            "wait for it)")

    def trained(spec: DatasetSpec) -> list:
        run_dir = str(Path(spec.run_policy)) if spec.run_policy else None
        return [made[run_dir]] if run_dir in made else []

    datasets = {str(path): collect.remote(spec, str(path), cwd, *trained(spec))
                for spec, path in missing}
    collecting.update({ref: (path, time.perf_counter(), "collect")
                       for path, ref in datasets.items()})
    for path in datasets:
        log(f"collecting {path} (its own Ray task; the runs that read it wait for it)")
    pretrainer = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(
        pretrain_task)
    for spec in learners:  # a source's learner waits for its dataset, the runs for both
        deps = [datasets[spec.source]] if spec.source in datasets else []
        deps += [made[str(Path(spec.from_run))]] if str(Path(spec.from_run)) in made else []
        datasets[spec.path] = pretrainer.remote(spec, cwd, *deps)
        collecting[datasets[spec.path]] = (spec.path, time.perf_counter(), "pretrain")
        log(f"pretraining {spec.path} (its own Ray task; the runs that start from it wait "
            "for it)")
    queue, in_flight = deque(groups), {}
    total = _runs(groups)
    per_task = max((len(g.jobs) for g in groups), default=1)
    progress, results = Progress(total, slots * per_task, log), []
    last_line = time.perf_counter()
    try:
        while queue or in_flight:
            while queue and (cap is None or len(in_flight) < cap):
                group = queue.popleft()
                config = group.jobs[0].spec.config  # a group's runs share it
                deps = [datasets[p] for p in (*config.source, config.init,
                                              *config.start_candidates) if p in datasets]
                gpus = {"num_gpus": gpus_per_run} if config.device == "cuda" else {}
                ref = run.options(**gpus).remote(group, cwd, board, *deps)
                in_flight[ref] = (group, time.perf_counter())
            ready, _ = ray.wait([*in_flight, *collecting], num_returns=1, timeout=5 * POLL_S)
            for ref in ready:
                if ref in collecting:
                    _log_collected(ray, ref, collecting.pop(ref), log)
                    continue
                group, since = in_flight.pop(ref)
                done = _get(ray, ref)
                started = _started(ray, board)
                if not isinstance(done, list):  # Ray could not run it to the end
                    attempts = (started or {}).get(group_label(group), 0)
                    done = [RunResult(job.spec, False, time.perf_counter() - since, error=done,
                                      attempts=attempts) for job in group.jobs]
                running = _running(in_flight, started, slots)
                waiting = _waiting(queue, in_flight, running)
                for result in done:
                    results.append(result)
                    progress.finished(result, running, waiting)
                last_line = time.perf_counter()
            if in_flight and time.perf_counter() - last_line > HEARTBEAT_S:
                running = _running(in_flight, _started(ray, board), slots)
                waiting = _waiting(queue, in_flight, running)
                log(f"[{len(results)}/{total}] {progress.status(running, waiting)}")
                last_line = time.perf_counter()
        for ref, what in collecting.items():  # done before the last run that read them
            _log_collected(ray, ref, what, log)
    except BaseException:
        # Ctrl-C: a cancelled run gets KeyboardInterrupt, keeps its checkpoint and exits 130
        for ref in in_flight:
            ray.cancel(ref)
        if in_flight:
            ray.wait(list(in_flight), num_returns=len(in_flight), timeout=10)
        raise
    return results


def _log_collected(ray: ModuleType, ref, what: tuple[str, float, str], log: Log) -> None:
    path, since, verb = what
    why = _get(ray, ref)
    log(f"{verb}ed {path} in {time.perf_counter() - since:.0f} s" if not why
        else f"{verb}ing {path} FAILED: {why}")


def _get(ray: ModuleType, ref):
    """The task's return value, or the one line of why Ray could not run it."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayError as err:  # retries used up, node gone, dependency failed
        return _one_line(err)


def _started(ray: ModuleType, board) -> dict[str, int] | None:
    """Attempts per run label that has started; None if the board cannot be reached."""
    try:
        return ray.get(board.snapshot.remote(), timeout=10)
    except ray.exceptions.RayError:
        return None


def _runs(groups) -> int:
    return sum(len(g.jobs) for g in groups)


def _waiting(queue: deque, in_flight: dict, running: int) -> int:
    """Runs not started yet: queued, or in flight but waiting for a CPU or a dataset."""
    return _runs(queue) + _runs(g for g, _ in in_flight.values()) - running


def _running(in_flight: dict, started: dict[str, int] | None, slots: int) -> int:
    """In-flight runs whose task has started (the rest wait for a CPU or a dataset)."""
    tasks = [g for g, _ in in_flight.values()]
    if started is None:
        return min(_runs(tasks), slots * max((len(g.jobs) for g in tasks), default=1))
    return _runs(g for g in tasks if group_label(g) in started)
