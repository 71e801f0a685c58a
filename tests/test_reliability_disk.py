"""Writes the file system refuses: one line naming the path and what to do, nothing half-written.

Two ways to make a real write fail, both through the real CLI:

- a **small tmpfs** (``mount -t tmpfs -o size=...``; needs root with CAP_SYS_ADMIN, skipped
  where mounting is impossible): a real ``ENOSPC`` from pyarrow while ``collect`` writes, and
  from safetensors at a transfer's second checkpoint; a remount makes it read-only (``EROFS``)
  or bigger, so the same run then resumes to its full budget;
- a **file-size limit** (``RLIMIT_FSIZE``, what ``ulimit -f`` sets; any user, any machine):
  the kernel refuses to grow a file past it with ``EFBIG``, so the dataset's parquet and the
  3 MB checkpoint fail while the small files of a run still fit. These run everywhere;
  so does a report to a path below a regular file (``ENOTDIR``).

The runner's local backend and a real local Ray instance (``--backend ray``) run a recipe
onto the small tmpfs; Ray's in-worker path also runs under the file-size limit.
"""

from __future__ import annotations

import contextlib
import resource
import shutil
import signal
import subprocess
from pathlib import Path

import pytest
import yaml
from test_reliability_support import one_line_error, snapshot

from rc_offline.cli import main

# a target-baseline run (no source dataset): 3 checkpoints of ~3 MB, metrics rows 0, 10, 20
RUN = ["--baseline", "target", "--robot", "arm2", "--task", "manhattan", "--updates", "20",
       "--budget", "40", "--batch-size", "32", "--eval-every", "10", "--eval-episodes", "2",
       "--checkpoint-every", "10", "--start-updates", "5", "--device", "cpu", "--quiet",
       "--no-video"]
CHECKPOINT_MB = 3  # the run's checkpoint.safetensors is 3.08 MB: one fits in 5 MB, two do not


@contextlib.contextmanager
def tmpfs(where: Path, size: str):
    """A tmpfs of ``size`` mounted at ``where`` (skips the test where that is impossible);
    always unmounted again."""
    where.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip() or 'mount failed'})")
    try:
        yield where
    finally:
        if subprocess.run(["umount", str(where)]).returncode != 0:
            subprocess.run(["umount", "-l", str(where)])  # busy: detach it anyway


def remount(where: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(where)], check=True)


@contextlib.contextmanager
def file_size_limit(max_bytes: int):
    """This process may not grow a file past ``max_bytes`` (soft RLIMIT_FSIZE; writes past it
    fail with EFBIG instead of SIGXFSZ killing the process); restored on leaving."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    previous = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, previous)


@pytest.fixture
def fails(tmp_path, monkeypatch, capsys):
    """``fails(argv, *needles)``: the CLI exits 2 with one error line holding the needles."""
    monkeypatch.chdir(tmp_path)

    def run(argv: list, *needles: str) -> str:
        capsys.readouterr()
        code = main([str(a) for a in argv])
        err = capsys.readouterr().err
        assert code == 2, err
        return one_line_error(err, *needles)

    return run


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


# -- collect ------------------------------------------------------------------------------------
def test_collect_on_a_full_tmpfs_is_one_line_and_leaves_nothing(fails, tmp_path):
    with tmpfs(tmp_path / "small", "128k") as fs:
        fails(["collect", "--episodes", "20", "--out", fs / "datasets" / "ds"],
              f"{fs / 'datasets' / 'ds'}: cannot write (No space left on device, ENOSPC)",
              "free space on that file system", "run the command again")
        assert _files(fs) == [], "collect left files behind on the full disk"
        # and no open file of the failed write keeps the space taken (this is one process)
        assert shutil.disk_usage(fs).used == 0
        # read-only: refused before the rollout, same style of line
        remount(fs, "ro")
        fails(["collect", "--episodes", "1", "--out", fs / "ds"],
              f"{fs / 'ds'}: cannot write in {fs} (Read-only file system); choose a "
              "writable --out")
        remount(fs, "rw")
        assert _files(fs) == []


def test_collect_past_the_file_size_limit_is_one_line_and_leaves_nothing(fails, tmp_path):
    before = snapshot(tmp_path)
    with file_size_limit(32 * 1024):  # the 20-episode parquet is ~200 kB
        fails(["collect", "--episodes", "20", "--out", tmp_path / "ds"],
              f"{tmp_path / 'ds'}: cannot write (File too large, EFBIG)",
              "raise the limit or write elsewhere")
    assert snapshot(tmp_path) == before, "collect left files behind"


# -- transfer -----------------------------------------------------------------------------------
def test_full_tmpfs_at_a_checkpoint_keeps_the_last_one_and_resumes(fails, tmp_path, capsys):
    from rc_offline.transfer.rundir import load_checkpoint

    with tmpfs(tmp_path / "small", f"{CHECKPOINT_MB + 2}m") as fs:
        partial = fs / "run.partial"
        fails(["transfer", *RUN, "--out", fs / "run"],
              f"{partial / 'checkpoint.safetensors'}: cannot write (No space left on device, "
              "ENOSPC); free space on that file system",
              f"continue from its last checkpoint with rc-offline transfer --resume {partial}")
        # the first checkpoint (update 10) survived whole; no temp file; no finished run
        assert not (fs / "run").exists()
        assert not list(partial.glob("*.tmp"))
        _, meta = load_checkpoint(partial)
        assert meta["updates"] == 10
        # more space, then --resume ends the run with exactly its budget
        remount(fs, f"size={3 * CHECKPOINT_MB + 2}m")
        capsys.readouterr()
        assert main(["transfer", "--resume", str(partial), "--quiet", "--no-video"]) == 0
        summary = yaml.safe_load((fs / "run" / "summary.json").read_text())
        assert summary["updates"] == 20 and summary["target_steps_used"] == 40
        rows = (fs / "run" / "metrics.csv").read_text().splitlines()
        assert [r.split(",")[0] for r in rows] == ["updates", "0", "10", "20"]


def test_checkpoint_past_the_file_size_limit_is_one_line_and_leaves_nothing(fails, tmp_path):
    before = snapshot(tmp_path)
    with file_size_limit(1024 * 1024):  # config and metrics fit, the 3 MB checkpoint does not
        fails(["transfer", *RUN, "--out", tmp_path / "run"],
              f"{tmp_path / 'run.partial' / 'checkpoint.safetensors'}: cannot write (File "
              "too large, EFBIG)", "run the same transfer again (no checkpoint")
    assert snapshot(tmp_path) == before, "the failed run left files behind"


def _finished_runs(root: Path) -> Path:
    from test_experiments_report import make_run

    for variant, baseline in (("algo", "none"), ("target", "target")):
        make_run(root / "runs" / "syn", variant, 0, baseline, 100)
    return root / "runs"


def test_report_below_a_file_is_one_line(fails, tmp_path):
    """Path below a file (ENOTDIR): fails the same way for any user on any machine."""
    blocker = tmp_path / "a-file"
    blocker.write_text("I am a file\n")
    runs = _finished_runs(tmp_path)
    before = snapshot(tmp_path)
    fails(["report", runs, "--out", blocker / "reports"],
          f"{blocker / 'reports'}: cannot write (Not a directory, ENOTDIR)",
          "run rc-offline report again")
    assert snapshot(tmp_path) == before


def test_report_on_a_full_tmpfs_keeps_the_old_report(fails, tmp_path):
    runs = _finished_runs(tmp_path)
    with tmpfs(tmp_path / "small", "48k") as fs:  # results.md fits, the figures do not
        (fs / "results.md").write_text("the last report\n")
        fails(["report", runs, "--out", fs],
              f"{fs}: cannot write (No space left on device, ENOSPC)",
              "run rc-offline report again (the report there is unchanged)")
        assert _files(fs) == ["results.md"]
        assert (fs / "results.md").read_text() == "the last report\n"


# -- the runner's two backends ------------------------------------------------------------------
RECIPE = {
    "id": "disk", "title": "disk", "description": "full-disk recipe", "algorithm": "single",
    "targets": [{"robot": "arm2", "task": "manhattan"}],
    "sources": [{"robot": "arm1", "task": "euclid", "policy": "random", "episodes": 2}],
    "budgets": {"low_r": 40, "high_r": 80}, "seeds": 1,
    "config": {"updates": 20, "eval_every": 10, "eval_episodes": 2, "batch_size": 32,
               "start_updates": 5, "checkpoint_every": 10, "device": "cpu"},
    "variants": {"target": {"baseline": "target", "budget": "low_r"}},
}


def _recipe(tmp_path: Path) -> Path:
    path = tmp_path / "disk.yaml"
    path.write_text(yaml.safe_dump(RECIPE, sort_keys=False))
    return path


def test_local_runner_on_a_full_tmpfs_fails_the_run_once_with_its_line(tmp_path, capsys):
    with tmpfs(tmp_path / "small", f"{CHECKPOINT_MB + 2}m") as fs:
        run = fs / "runs" / "disk" / "target" / "seed0.partial"
        capsys.readouterr()
        assert main(["run", str(_recipe(tmp_path)), "--runs-dir", str(fs / "runs")]) == 2
        plan, progress, last = capsys.readouterr().err.splitlines()  # the driver's 3 lines
        assert "FAILED" in progress and "Traceback" not in progress
        one_line_error(last, "rc-offline run: error: 1 run(s) failed, e.g. disk/target/seed0: "
                       "exit 2: rc-offline transfer: error: "
                       f"{run / 'checkpoint.safetensors'}: cannot write (No space left on "
                       "device, ENOSPC)", f"--resume {run}")
        assert (run / "checkpoint.safetensors").exists()  # the last good one, for `run` again


def test_ray_task_path_fails_the_run_once_with_its_line(tmp_path, monkeypatch):
    """What a Ray task runs (``runner.run_in_this_process``, the CLI's main in the worker):
    the write error is a failed :class:`RunResult` with the one line, not an exception Ray
    would see (and the task's ``retry_exceptions=False`` would not retry anyway)."""
    from rc_offline.experiments.recipes import load_recipe
    from rc_offline.experiments.runner import Job, decide_mode, run_in_this_process

    monkeypatch.chdir(tmp_path)
    (spec,) = load_recipe(_recipe(tmp_path), datasets_dir=tmp_path / "datasets").expand(
        tmp_path / "runs")
    job = Job(spec, decide_mode(spec), spec.out_dir.parent / f"{spec.out_dir.name}.log")
    with file_size_limit(1024 * 1024):
        (result,) = run_in_this_process(job, ["attempt 1"])
    assert not result.ok
    assert result.error.startswith("exit 2: rc-offline transfer: error: "), result.error
    assert "checkpoint.safetensors: cannot write (File too large, EFBIG)" in result.error
    assert "\n" not in result.error
    assert not spec.out_dir.exists() and not Path(f"{spec.out_dir}.partial").exists()
    shutil.rmtree(tmp_path / "runs", ignore_errors=True)


def test_ray_backend_on_a_full_tmpfs_fails_the_run_once_with_its_line(tmp_path, capfd):
    """A real local Ray instance (started and stopped by the command, one CPU): the run's
    task ends with exit 2, so Ray does not retry it, and the driver's summary holds its
    line."""
    pytest.importorskip("ray")
    with tmpfs(tmp_path / "small", f"{CHECKPOINT_MB + 2}m") as fs:
        run = fs / "runs" / "disk" / "target" / "seed0.partial"
        capfd.readouterr()
        assert main(["run", str(_recipe(tmp_path)), "--runs-dir", str(fs / "runs"),
                     "--backend", "ray", "--jobs", "1"]) == 2
        out, err = capfd.readouterr()
        one_line_error(err.strip().splitlines()[-1], "rc-offline run: error: 1 run(s) failed, "
                       "e.g. disk/target/seed0: exit 2: rc-offline transfer: error: "
                       f"{run / 'checkpoint.safetensors'}: cannot write (No space left on "
                       "device, ENOSPC)", f"--resume {run}")
        row = next(ln for ln in out.splitlines() if ln.startswith("disk/target/seed0 "))
        assert row.split()[1] == "FAILED" and row.split()[-1] == "1", row  # not retried
        log = (run.parent / "seed0.log").read_text()
        assert log.count("ray attempt") == 1 and "Traceback" not in out + err + log
        assert (run / "checkpoint.safetensors").exists()
