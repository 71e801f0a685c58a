"""Interrupted transfers resume to the same result; same seed, same CPU => same numbers.

A tiny Algorithm-1 run (120 updates, checkpoint and evaluation every 40, budget 60) is run
once uninterrupted in this process, and in subprocesses (``python -m rc_offline.cli
transfer``-equivalent: ``rc_offline.cli.main`` with a slowed-down loop so the signal lands
mid-way) killed by SIGKILL between checkpoints, by SIGKILL after a metrics row but before its
checkpoint, and by SIGINT. Each is then resumed with ``transfer --resume`` and must end with
the uninterrupted run's metrics (wall-clock columns aside), the same target transitions,
and never more target steps than the budget.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
from safetensors.torch import load_file

from rc_offline.cli import main

WALL_COLUMNS = ["updates_per_s", "wall_s"]
BUDGET = 60
FLAGS = ["--robot", "arm2", "--task", "manhattan", "--updates", "120", "--budget", str(BUDGET),
         "--batch-size", "32", "--eval-every", "40", "--eval-episodes", "2",
         "--checkpoint-every", "40", "--start-updates", "10", "--classifier-warmup", "10",
         "--device", "cpu", "--quiet", "--no-video"]

# The child runs the real CLI; hooks only print where the loop is and slow it down after
# the first checkpoint, so the parent's signal lands where each scenario wants it.
_CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    import conftest  # offline env, one torch thread
    from rc_offline.transfer import loop, single
    from rc_offline.cli import main

    mode = {mode!r}
    real_step, real_save, real_log = (single.TransferRun.step_requests,
                                      single.TransferRun.save_checkpoint, loop.RunLoop._log)

    def step(self):
        if self.updates >= 40:
            time.sleep(0.01)
        return (yield from real_step(self))

    def save(self):
        real_save(self)
        print("CHECKPOINT", self.updates, flush=True)
        if self.updates == 40:
            sys.stdin.readline()  # wait for the parent's go, then run on slowly

    def log(self, row, *a):
        out = real_log(self, row, *a)
        if mode == "after-row" and out["updates"] == 80:
            print("ROW", 80, flush=True)  # the row is on disk, its checkpoint is not
            time.sleep(30)
        return out

    single.TransferRun.step_requests, single.TransferRun.save_checkpoint = step, save
    loop.RunLoop._log = log
    sys.exit(main(["transfer", "--source", {source!r}, "--seed", "0", "--out", {out!r},
                   *{flags!r}]))
""")


def _wait_for(proc: subprocess.Popen, wanted: str, name: str) -> None:
    for line in proc.stdout:
        if line.strip() == wanted:
            return
    pytest.fail(f"{name}: child ended before {wanted!r}: {proc.stderr.read()[-2000:]}")


def _metrics(run: Path) -> pd.DataFrame:
    return pd.read_csv(run / "metrics.csv").drop(columns=WALL_COLUMNS)


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    from conftest import random_transitions

    from rc_offline.data.lerobot_io import write_dataset

    return write_dataset(random_transitions(4, seed=0),
                         tmp_path_factory.mktemp("resume") / "arm1-euclid-random")


@pytest.fixture(scope="module")
def uninterrupted(source, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("whole") / "run"
    assert main(["transfer", "--source", str(source), "--seed", "0", "--out", str(out),
                 *FLAGS]) == 0
    return out


def test_killed_transfer_resumes_to_the_uninterrupted_result(source, uninterrupted, tmp_path):
    scenarios = {  # name: (signal, line to wait for, delay after it)
        "kill-mid": (signal.SIGKILL, "CHECKPOINT 40", 0.25),
        "kill-after-row": (signal.SIGKILL, "ROW 80", 0.0),
        "int-mid": (signal.SIGINT, "CHECKPOINT 40", 0.25),
    }
    procs = {}
    for name in scenarios:  # all at once: the imports dominate
        child = _CHILD.format(tests=str(Path(__file__).parent), source=str(source),
                              out=str(tmp_path / name), flags=FLAGS,
                              mode="after-row" if "row" in name else "mid")
        procs[name] = subprocess.Popen(
            [sys.executable, "-c", child], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"})
    try:
        for name, (sig, wait_for, delay) in scenarios.items():
            proc = procs[name]
            _wait_for(proc, "CHECKPOINT 40", name)  # the child pauses there until told
            proc.stdin.write("go\n")
            proc.stdin.flush()
            if wait_for != "CHECKPOINT 40":
                _wait_for(proc, wait_for, name)
            time.sleep(delay)
            proc.send_signal(sig)
        for name, (sig, _, _) in scenarios.items():
            _, err = procs[name].communicate(timeout=60)
            if sig == signal.SIGKILL:
                assert procs[name].returncode == -signal.SIGKILL, name
            else:  # Ctrl-C: the CLI says so and exits 130, keeping the checkpoint
                assert procs[name].returncode == 130, err[-2000:]
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    expected = _metrics(uninterrupted)
    whole = load_file(str(uninterrupted / "checkpoint.safetensors"))
    for name in scenarios:
        partial = tmp_path / f"{name}.partial"
        assert not (tmp_path / name).exists() and (partial / "checkpoint.safetensors").exists()
        meta = json.loads((partial / "checkpoint.json").read_text())
        assert meta["updates"] == 40 and meta["target"]["used"] <= BUDGET, name
        logged = list(pd.read_csv(partial / "metrics.csv")["updates"])
        assert logged == ([0, 40, 80] if "row" in name else [0, 40]), (name, logged)
        assert main(["transfer", "--no-video", "--resume", str(partial), "--quiet"]) == 0, name
        run = tmp_path / name
        assert not partial.exists() and (run / "summary.json").exists()
        pd.testing.assert_frame_equal(_metrics(run), expected, check_exact=True, obj=name)
        summary = json.loads((run / "summary.json").read_text())
        assert summary["target_steps_used"] == BUDGET == summary["target_budget"]
        final = load_file(str(run / "checkpoint.safetensors"))
        assert final["target_buffer.obs"].shape[0] == BUDGET  # the budget, not more
        for key in whole:  # same policy, critics, classifiers and target transitions
            if key.startswith(("agent.", "classifiers.", "target_buffer.")):
                assert torch.equal(final[key], whole[key]), (name, key)


def test_same_seed_same_metrics_other_seed_differs(source, uninterrupted, tmp_path):
    again, other = tmp_path / "again", tmp_path / "other"
    base = ["transfer", "--source", str(source), *FLAGS]
    assert main([*base, "--seed", "0", "--out", str(again)]) == 0
    assert main([*base, "--seed", "1", "--out", str(other)]) == 0
    pd.testing.assert_frame_equal(_metrics(again), _metrics(uninterrupted), check_exact=True)
    a, b = _metrics(other), _metrics(uninterrupted)
    assert not a["eval_return"].equals(b["eval_return"])
    assert not a["critic_loss"].equals(b["critic_loss"])


def test_kill_between_checkpoint_files_resumes_consistently(source, uninterrupted, tmp_path,
                                                            monkeypatch):
    from rc_offline.transfer import single

    real_replace, real_save = os.replace, single.TransferRun.save_checkpoint
    saving = []

    def save(self):
        saving.append(self.updates)
        real_save(self)

    def replace(src, dst):  # "killed" right after checkpoint 80's tensors are in place
        real_replace(src, dst)
        if saving and saving[-1] == 80 and Path(dst).name == "checkpoint.safetensors":
            raise KeyboardInterrupt

    monkeypatch.setattr(single.TransferRun, "save_checkpoint", save)
    monkeypatch.setattr(os, "replace", replace)
    out = tmp_path / "run"
    argv = ["transfer", "--source", str(source), "--seed", "0", "--out", str(out), *FLAGS]
    assert main(argv) == 130
    monkeypatch.setattr(os, "replace", real_replace)
    assert main(["transfer", "--no-video", "--resume", str(out.with_name("run.partial")),
                 "--quiet"]) == 0
    pd.testing.assert_frame_equal(_metrics(out), _metrics(uninterrupted), check_exact=True)
    final = load_file(str(out / "checkpoint.safetensors"))
    assert final["target_buffer.obs"].shape[0] == BUDGET


def test_killed_after_the_final_checkpoint_resumes_to_the_finished_summary(uninterrupted,
                                                                           tmp_path):
    """A run killed after its last checkpoint but before ``summary.json`` resumes with no
    update left to run; its summary still carries the final evaluation."""
    import shutil

    partial = tmp_path / "run.partial"
    shutil.copytree(uninterrupted, partial)
    (partial / "summary.json").unlink()
    assert main(["transfer", "--no-video", "--resume", str(partial), "--quiet"]) == 0
    resumed = json.loads((tmp_path / "run" / "summary.json").read_text())
    whole = json.loads((uninterrupted / "summary.json").read_text())
    for key in ("final_return", "final_score", "final_success", "target_steps_used"):
        assert resumed[key] == whole[key] and resumed[key] is not None, key
