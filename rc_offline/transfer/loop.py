"""The run loop every algorithm shares, and the run directories it writes.

An algorithm's run (Algorithm 1 :class:`~rc_offline.transfer.single.TransferRun`, Algorithm 2
:class:`~rc_offline.transfer.cotrain.CoTrainRun`, Algorithm 3
:class:`~rc_offline.transfer.multi.MultiTransferRun`) is composed of its parts (source data,
compensators, learners, target worlds) and answers the questions of the :class:`Run`
interface: one update as step requests, an evaluation, its tensors for a checkpoint, its
summary. None of them derives from another. This module does the rest, the same for all:

- :func:`open_run`: the seed, threads, device and random generator a run starts from
  (:class:`RunContext`);
- :class:`RunLoop`: progress bar, evaluation and checkpoint schedule, ``--stop-score``, the
  metrics CSV, wall time;
- :func:`run_together`: K runs of one seed group to their end, every update one stacked
  update (:mod:`.seeds`);
- :func:`run_transfer_seeds` / :func:`resume_transfers`: a run as a pure function of
  (config, seed) that writes one run directory, and its continuation after an interruption.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from rc_offline.agents.allocator import keep_freed_memory
from rc_offline.agents.sac import metrics_to_floats
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.rundir import RunDirectory, final_policy_video
from rc_offline.transfer.seeds import (
    SeedGroup,
    SeedSlot,
    SeedStreams,
    StepRequests,
    active,
    alone,
    lockstep,
)
from rc_offline.transfer.threads import NeighbourWatch

METRIC_COLUMNS = (
    "updates", "target_steps", "eval_return", "eval_score", "eval_success",
    "eval_final_distance", "classifier_loss", "acc_sa", "acc_sas", "delta_r_dynamics",
    "delta_r_task", "delta_r_clipped", "alpha", "critic_loss", "actor_loss", "alpha_loss",
    "q_mean", "entropy", "bc_loss", "reward_model_loss", "theta", "dyn_rank_corr",
    "acc_sas_clean", "model_loss", "model_cut_fraction", "model_penalty", "updates_per_s",
    "wall_s")

# config.algorithm -> the run class; each is a :class:`Run`
ALGORITHMS = {
    "single": "rc_offline.transfer.single:TransferRun",
    "cotrain": "rc_offline.transfer.cotrain:CoTrainRun",
    "multi": "rc_offline.transfer.multi:MultiTransferRun",
}


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise RcOfflineError("--device cuda: no CUDA device is available; use --device cpu")
    return torch.device(name)


@dataclass
class RunContext:
    """What every part of a run shares: its settings, seed, directory, device, random
    generator (source sampling, relabelling) and its place in a seed group."""

    config: TransferConfig
    seed: int
    rundir: RunDirectory
    show_progress: bool
    seed_slot: SeedSlot
    device: torch.device
    generator: torch.Generator


def open_run(config: TransferConfig, seed: int, rundir: RunDirectory, progress: bool = True,
             seeds: SeedSlot | None = None) -> RunContext:
    """A run's starting point. ``seeds``: its place among seeds stepped together
    (:mod:`.seeds`); None for a run alone. Seeds the global torch RNG: the parts a run
    builds next draw their initial weights from it, in the order they are built."""
    torch.set_num_threads(config.threads)
    keep_freed_memory()  # speed must not hang on how glibc's malloc adapted so far
    torch.manual_seed(seed)
    device = resolve_device(config.device)
    generator = torch.Generator(device=device).manual_seed(seed)
    return RunContext(config, seed, rundir, progress, seeds or alone(), device, generator)


class Run:
    """The interface the loop drives, and the entry points every run has.

    A run has ``ctx`` (:class:`RunContext`), ``updates`` (done so far), ``wall_s``, ``target``
    (its primary :class:`~rc_offline.transfer.budget.TargetWorld`), ``agent``, ``robot`` and
    ``task`` (the primary target's learner and world, for the final video), and implements:

    - ``step_requests()``: one update as a generator of ``(learner, input)`` requests
      (:func:`.seeds.lockstep`), returning the update's metrics;
    - ``evaluate()``: the evaluation columns of a metrics row;
    - ``checkpoint_tensors()`` / ``checkpoint_meta()`` / ``load_checkpoint(tensors, meta)``:
      its parts' state (the RNG, update count and wall time are saved here);
    - ``final_summary(latest)``: the summary after the last update (final diagnostics
      included), ``latest`` being the last metrics row.
    """

    extra_metric_columns: tuple[str, ...] = ()  # CSV columns after METRIC_COLUMNS

    ctx: RunContext
    updates: int
    wall_s: float

    # settings every part reads
    @property
    def config(self) -> TransferConfig:
        return self.ctx.config

    @property
    def seed(self) -> int:
        return self.ctx.seed

    @property
    def rundir(self) -> RunDirectory:
        return self.ctx.rundir

    @property
    def device(self) -> torch.device:
        return self.ctx.device

    @property
    def generator(self) -> torch.Generator:
        return self.ctx.generator

    def run(self) -> dict:
        """Run to the end alone; returns the summary."""
        return run_together([self], None)[0]

    def step(self) -> dict[str, torch.Tensor]:
        """One update of this run alone."""
        return lockstep([self.step_requests()], None)[0]

    def step_requests(self) -> StepRequests:
        raise NotImplementedError

    def save_checkpoint(self) -> None:
        tensors = self.checkpoint_tensors()
        tensors["rng.torch"] = torch.get_rng_state()
        if self.device.type == "cuda":  # SAC's and the classifiers' randn_like draw from it
            tensors["rng.cuda"] = torch.cuda.get_rng_state(self.device)
        tensors["rng.generator"] = self.generator.get_state()
        meta = {"updates": self.updates, "seed": self.seed, "wall_s": self.wall_s,
                **self.checkpoint_meta()}
        self.rundir.save_checkpoint(tensors, meta)

    def restore(self) -> None:
        """Continue exactly where the run directory's checkpoint stopped."""
        tensors, meta = self.rundir.load_checkpoint()
        self.load_checkpoint(tensors, meta)
        torch.set_rng_state(tensors["rng.torch"])
        if "rng.cuda" in tensors and self.device.type == "cuda":
            torch.cuda.set_rng_state(tensors["rng.cuda"], self.device)
        self.generator.set_state(tensors["rng.generator"])
        self.updates, self.wall_s = int(meta["updates"]), float(meta["wall_s"])
        self.rundir.truncate_metrics(self.updates)


class RunLoop:
    """What follows each update of a run in this process: progress bar, evaluations and
    metrics rows, checkpoints, the ``--stop-score`` rule."""

    def __init__(self, run: Run):
        self.run = run
        self.stopped = False  # --stop-score reached (set at each evaluation)

    def begin(self) -> None:
        """Before the first update of this process: progress bar, the update-0 evaluation."""
        run = self.run
        self.bar = _progress(run.config.updates, run.updates, run.ctx.show_progress)
        # resumed from the final checkpoint (killed while finishing): no update runs, so the
        # summary takes the last logged evaluation
        self.latest: dict = run.rundir.last_metrics() if run.updates else {}
        self._check_stop_score()  # a resumed run that had stopped stays stopped
        self.last_time, self.last_updates = time.perf_counter(), run.updates
        if run.updates == 0:
            self.latest = self._log({"updates": 0, **run.evaluate()}, self.last_time,
                                    self.last_updates)
        # latest value of every training metric (some are not computed on every update)
        self.metrics: dict[str, torch.Tensor] = {}

    @property
    def finished(self) -> bool:
        return self.run.updates >= self.run.config.updates or self.stopped

    def _check_stop_score(self) -> None:
        """``stop_score``: an evaluation after an update scored at least that much (a source
        policy stopped part-way, as D4RL's 'medium' datasets were collected)."""
        score, stop = self.latest.get("eval_score"), self.run.config.stop_score
        self.stopped = (stop is not None and self.run.updates > 0 and isinstance(score, float)
                        and score >= stop)

    def after_update(self, metrics: dict[str, torch.Tensor]) -> None:
        """Progress, evaluation and log row, checkpoint: what follows each update."""
        run, cfg = self.run, self.run.config
        self.metrics.update(metrics)
        self.bar.update(1)
        if run.updates % cfg.eval_every == 0 or run.updates == cfg.updates:
            row = {"updates": run.updates, **metrics_to_floats(self.metrics), **run.evaluate()}
            self.latest = self._log(row, self.last_time, self.last_updates)
            self._check_stop_score()
            self.last_time, self.last_updates = time.perf_counter(), run.updates
            self.bar.set_postfix(target_steps=run.target.used,
                                 score=_shown(self.latest["eval_score"], ".1f"),
                                 ups=_shown(self.latest["updates_per_s"], ".0f"))
        if (run.updates % cfg.checkpoint_every == 0 or run.updates == cfg.updates
                or self.stopped):
            run.save_checkpoint()

    def end(self) -> dict:
        """After the last update: the run's summary (with its final diagnostics)."""
        self.bar.close()
        return self.run.final_summary(self.latest)

    def _log(self, row: dict, since: float, since_updates: int) -> dict:
        run = self.run
        elapsed = time.perf_counter() - since
        run.wall_s += elapsed
        ordered = {"updates": row.pop("updates"), "target_steps": run.target.used, **row,
                   "updates_per_s": (run.updates - since_updates) / max(elapsed, 1e-9),
                   "wall_s": run.wall_s}
        ordered = {k: _csv_value(ordered.get(k))
                   for k in (*METRIC_COLUMNS, *run.extra_metric_columns)}
        run.rundir.append_metrics(ordered)
        return ordered


def _shown(value: str | float, fmt: str) -> str:
    """A logged number for the progress bar; a score without a reference is 'nan'."""
    return format(value, fmt) if isinstance(value, float) else str(value)


def _csv_value(value) -> str | float:
    if value is None:
        return ""
    if isinstance(value, torch.Tensor):
        value = float(value)
    if isinstance(value, bool | int):
        return int(value)
    return float(value) if isinstance(value, float) and math.isfinite(value) else str(value)


def note(line: str) -> None:
    """A line on stderr above the progress bar, not through it."""
    from tqdm.auto import tqdm

    tqdm.write(line, file=sys.stderr)


def _progress(total: int, initial: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit="upd",
                desc="transfer", dynamic_ncols=True, leave=True, mininterval=1.0)


def run_class(algorithm: str) -> type[Run]:
    import importlib

    module, name = ALGORITHMS[algorithm].split(":")
    return getattr(importlib.import_module(module), name)


def run_together(runs: list[Run], streams: SeedStreams | None) -> list[dict]:
    """Run K runs of one :class:`.seeds.SeedGroup` (whose ``streams`` these are) to their
    end, every update of theirs one stacked update; each run's own work happens in its
    seed's stream. Returns the summaries."""
    if len({run.updates for run in runs}) > 1:
        raise ValueError("runs stepped together must be at the same update")
    loops = [RunLoop(run) for run in runs]
    for k, loop in enumerate(loops):
        with active(streams, k):
            loop.begin()
    # several threads: give them back if another process takes a core meanwhile
    watch = NeighbourWatch(runs[0].config.threads, log=note)
    while not loops[0].finished:
        metrics = lockstep([run.step_requests() for run in runs], streams)
        for k, loop in enumerate(loops):
            with active(streams, k):
                loop.after_update(metrics[k])
        watch.check()
    summaries = []
    for k, loop in enumerate(loops):
        with active(streams, k):
            summaries.append(loop.end())
    return summaries


def seed_group(seeds: list[int], device: str) -> SeedGroup:
    """The group K seeds are stepped in (one seed alone: no streams to swap)."""
    streams = SeedStreams(seeds, resolve_device(device)) if len(seeds) > 1 else None
    return SeedGroup(len(seeds), streams)


def _finish(rundir: RunDirectory, run: Run, summary: dict, video: bool) -> tuple[Path, dict]:
    from rc_offline.transfer.plots import plot_learning_curve

    plot_learning_curve(rundir.metrics_path, rundir.path / "learning_curve.png", summary)
    if video:  # the final policy on a few evaluation episodes: policy-ROBOT-TASK.mp4/.png
        final_policy_video(rundir, run, summary)
    return rundir.finish(summary), summary


def _drop_unresumable(rundirs: list[RunDirectory]) -> None:
    """After a failure: a partial directory stays for --resume only if it has a checkpoint."""
    import shutil

    for rundir in rundirs:
        if not (rundir.path / "checkpoint.safetensors").exists():
            shutil.rmtree(rundir.path, ignore_errors=True)


def run_transfer(config: TransferConfig, seed: int, out: Path, overwrite: bool = False,
                 progress: bool = True, video: bool = True) -> tuple[Path, dict]:
    """A run as a pure function of (config, seed): writes one run directory, returns it."""
    return run_transfer_seeds(config, [seed], [out], overwrite, progress, video)[0]


def run_transfer_seeds(config: TransferConfig, seeds: list[int], outs: list[Path],
                       overwrite: bool = False, progress: bool = True,
                       video: bool = True) -> list[tuple[Path, dict]]:
    """K runs of one config in this process, stepped together (the seed axis): each seed
    writes the run directory it would write alone, with the same results up to fp32
    round-off of the stacked matmuls."""
    if config.stop_score is not None and len(seeds) > 1:
        raise RcOfflineError("--stop-score ends each seed at its own update, and stacked seeds "
                             "update together: run one seed per process (--seeds-per-process 1)")
    if config.init:  # a learner that cannot start this run is refused before any directory
        from rc_offline.learners.folder import check_starts

        check_starts(config.init, config.start_candidates, config.robot, config.task)
    group = seed_group(seeds, config.device)
    streams = group.streams
    rundirs: list[RunDirectory] = []
    runs: list[Run] = []
    try:
        for k, (seed, out) in enumerate(zip(seeds, outs, strict=True)):
            rundir = RunDirectory.create(out, overwrite=overwrite)
            rundirs.append(rundir)
            rundir.write_config({"seed": seed, **config.resolved()})
            with active(streams, k):
                runs.append(run_class(config.algorithm)(config, seed, rundir,
                                                        progress and k == 0, group.slot(k)))
        summaries = run_together(runs, streams)
    except BaseException:
        _drop_unresumable(rundirs)
        raise
    return [_finish(d, r, s, video) for d, r, s in zip(rundirs, runs, summaries, strict=True)]


def _reopen(path: Path) -> tuple[RunDirectory, TransferConfig, int, int]:
    """A partial run's directory, config, seed and the update its checkpoint is at."""
    rundir = RunDirectory.reopen(path)
    data = rundir.read_config()
    seed = data.pop("seed", None)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise RcOfflineError(f"{rundir.path / 'config.yaml'}: field 'seed' must be an integer, "
                             f"got {seed!r}; the run directory is damaged")
    config = TransferConfig.from_dict(data, str(rundir.path / "config.yaml"))
    updates = 0
    if (rundir.path / "checkpoint.safetensors").exists():
        from rc_offline.transfer.rundir import load_checkpoint_meta

        updates = int(load_checkpoint_meta(rundir.path)["updates"])  # the header only
    return rundir, config, seed, updates


def resume_transfer(path: Path, progress: bool = True, video: bool = True) -> tuple[Path, dict]:
    return resume_transfers([path], progress, video)[0]


def resume_transfers(paths: list[Path], progress: bool = True,
                     video: bool = True) -> list[tuple[Path, dict]]:
    """Continue interrupted runs of one config from their checkpoints, stepped together;
    runs whose checkpoints are at different updates continue in one group per update."""
    entries: list[tuple[RunDirectory, TransferConfig, int, int]] = []
    try:
        for path in paths:
            entries.append(_reopen(Path(path)))
        if any(e[1] != entries[0][1] for e in entries):
            raise RcOfflineError("transfer --resume: runs resumed together must share their "
                                 "settings (all but the seed); resume them one at a time")
    except BaseException:
        for rundir, *_ in entries:  # nothing ran: the runs are as they were
            (rundir.path / ".lock").unlink(missing_ok=True)
        raise
    results: dict[Path, tuple[Path, dict]] = {}
    for updates in sorted({e[3] for e in entries}):
        part = [e for e in entries if e[3] == updates]
        config = part[0][1]
        group = seed_group([e[2] for e in part], config.device)
        streams = group.streams
        runs = []
        for k, (rundir, _, seed, _) in enumerate(part):
            with active(streams, k):
                run = run_class(config.algorithm)(config, seed, rundir,
                                                  progress and k == 0, group.slot(k))
                if (rundir.path / "checkpoint.safetensors").exists():
                    run.restore()
            runs.append(run)
        summaries = run_together(runs, streams)
        for (rundir, *_), run, summary in zip(part, runs, summaries, strict=True):
            results[rundir.path] = _finish(rundir, run, summary, video)
    return [results[e[0].path] for e in entries]
