"""Two writers never share one output: datasets (collect), recipe runs (run --jobs), run
directories (transfer --resume / --overwrite).

The dataset writer's own lock is unit-tested in
``tests/test_data_lerobot_io.py::test_second_writer_refused_by_lock`` and the runner's plan
against a foreign lock in ``tests/test_experiments_runner.py::test_plan_locks_resume_and_restart``;
here the same guarantees are checked across real processes and through the CLI.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from test_reliability_support import one_line_error, snapshot

from rc_offline.cli import main
from rc_offline.data.lerobot_io import lock_path
from rc_offline.transfer.config import TransferConfig


@pytest.fixture
def sleeper():
    """A live process that is not us (its pid goes into lock files)."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield proc
    proc.kill()
    proc.wait()


def test_second_collect_is_refused_while_the_first_writes(sleeper, tmp_path, monkeypatch,
                                                         capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "datasets" / "arm1-euclid-random"
    out.parent.mkdir()
    lock_path(out.absolute()).write_text(str(sleeper.pid))  # the first collect, mid-write
    before = snapshot(tmp_path)
    assert main(["collect", "--policy", "random", "--episodes", "1", "--out", str(out)]) == 2
    one_line_error(capsys.readouterr().err, str(out), f"another writer (pid {sleeper.pid})",
                   "wait for it to finish")
    assert snapshot(tmp_path) == before  # the first writer's lock is left alone


RECIPE = {"id": "tiny", "title": "t", "description": "d", "algorithm": "single",
          "targets": [{"robot": "arm2", "task": "manhattan"}], "seeds": 2,
          "budgets": {"low_r": 20, "high_r": 40},
          "config": {"updates": 20, "eval_every": 10, "eval_episodes": 2, "batch_size": 32},
          "variants": {"a": {"baseline": "target", "budget": "low_r"},
                       "b": {"baseline": "target", "budget": "high_r"}}}

_PLANNER = textwrap.dedent("""
    import sys
    from rc_offline.experiments.recipes import load_recipe
    from rc_offline.experiments.runner import plan, release_lock
    loaded = load_recipe({recipe!r}, datasets_dir={datasets!r})
    jobs, counts = plan(loaded.expand({runs!r}), log=lambda line: None)
    print("PLANNED", counts["start"], flush=True)
    sys.stdin.readline()
    for job in jobs:
        release_lock(job.spec.out_dir)
""")


def test_two_runners_never_take_the_same_run(tmp_path):
    """A second ``rc-offline run`` of the same recipe (another process) skips every run the
    first one holds, and gets them once the first lets go."""
    from rc_offline.experiments.recipes import load_recipe
    from rc_offline.experiments.runner import plan, release_lock

    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(RECIPE))
    runs, datasets = tmp_path / "runs", tmp_path / "datasets"
    first = subprocess.Popen(
        [sys.executable, "-c", _PLANNER.format(recipe=str(path), datasets=str(datasets),
                                               runs=str(runs))],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().split() == ["PLANNED", "4"], first.stderr.read()
        loaded = load_recipe(path, datasets_dir=datasets)
        lines: list[str] = []
        jobs, counts = plan(loaded.expand(runs), log=lines.append)
        assert jobs == [] and counts["locked"] == 4 and counts["start"] == 0
        assert all(f"(pid {first.pid})" in ln for ln in lines) and len(lines) == 4
        first.communicate("go\n", timeout=30)
        assert first.returncode == 0
        jobs, counts = plan(loaded.expand(runs), log=lines.append)
        assert counts["start"] == 4
        for job in jobs:
            release_lock(job.spec.out_dir)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()


def test_one_run_directory_per_job_in_every_shipped_recipe():
    """``run --jobs N`` launches one process per RunSpec; every spec of every shipped recipe
    has its own run directory, so no two jobs of one ``run`` write one directory."""
    from rc_offline.experiments.recipes import list_recipes, load_recipe

    for name in list_recipes():
        specs = load_recipe(name).expand("runs")
        dirs = [s.out_dir.resolve() for s in specs]
        assert len(set(dirs)) == len(dirs), name
        partials = {d.with_name(d.name + ".partial") for d in dirs}
        assert not partials & set(dirs), name


def _partial_run(root: Path, pid: int) -> Path:
    """A run directory in progress whose ``.lock`` names ``pid``."""
    run = root / "live.partial"
    run.mkdir(parents=True)
    config = TransferConfig(baseline="target", source=[], robot="arm1", task="euclid",
                            updates=20, budget=20, batch_size=32, eval_every=10,
                            eval_episodes=2, device="cpu")
    (run / "config.yaml").write_text(yaml.safe_dump({"seed": 0, **config.resolved()}))
    (run / ".lock").write_text(str(pid))
    return run


def test_resume_refuses_a_run_another_process_is_writing(sleeper, tmp_path, capsys):
    run = _partial_run(tmp_path, sleeper.pid)
    before = snapshot(tmp_path)
    assert main(["transfer", "--resume", str(run), "--quiet"]) == 2
    one_line_error(capsys.readouterr().err, str(run), f"pid {sleeper.pid}")
    assert snapshot(tmp_path) == before


def test_overwrite_refuses_a_run_another_process_is_writing(sleeper, tmp_path, capsys):
    run = _partial_run(tmp_path, sleeper.pid)
    before = snapshot(tmp_path)
    argv = ["transfer", "--no-video", "--baseline", "target", "--robot", "arm1", "--task", "euclid",
            "--updates", "20", "--budget", "20", "--batch-size", "32", "--eval-every", "10",
            "--eval-episodes", "2", "--out", str(tmp_path / "live"), "--overwrite", "--quiet"]
    assert main(argv) == 2
    one_line_error(capsys.readouterr().err, str(run), f"pid {sleeper.pid}")
    assert snapshot(tmp_path) == before


def test_a_stale_lock_does_not_block_resume(tmp_path):
    """The lock of a crashed (dead) writer is not a reason to refuse."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    run = _partial_run(tmp_path, dead.pid)
    assert main(["transfer", "--no-video", "--resume", str(run), "--quiet"]) == 0
    assert (tmp_path / "live" / "summary.json").exists() and not run.exists()
    assert os.getpid() != dead.pid
