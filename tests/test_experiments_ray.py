"""``rc-offline run --backend ray`` on a real Ray cluster (``ray start --head``, 2 CPUs).

A tiny recipe (one 2-episode source dataset, a target-only run, a single transfer that reads
the dataset, and a longer target-only run to kill) is run once with the local backend; the
Ray backend must give the same metrics for the same seeds, collect the dataset in its own
task before the run that reads it, skip finished runs on a second call, retry a run whose
worker is SIGKILLed mid-run so that it resumes to the uninterrupted result and budget, and
fail a user error once, in one line, without stopping the other runs.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from safetensors.torch import load_file

from rc_offline.cli import main

WALL_COLUMNS = ["updates_per_s", "wall_s"]
LONG_UPDATES, LONG_BUDGET, LONG_EVERY = 600, 60, 150
RECIPE = {
    "id": "tiny", "title": "tiny", "description": "Ray backend smoke recipe",
    "algorithm": "single", "targets": [{"robot": "arm2", "task": "manhattan"}],
    "sources": [{"robot": "arm1", "task": "euclid", "policy": "random", "episodes": 2,
                 "seed": 1}],
    "budgets": {"low_r": 20, "high_r": 40},
    "config": {"updates": 20, "eval_every": 10, "eval_episodes": 2, "batch_size": 32,
               "start_updates": 5, "classifier_warmup": 5, "device": "cpu"},
    "seeds": 1,
    "variants": {
        "target": {"baseline": "target", "budget": "low_r"},
        "algo": {"budget": "low_r"},  # reads the source dataset: waits for its collection
        "long": {"baseline": "target", "budget": LONG_BUDGET, "updates": LONG_UPDATES,
                 "eval_every": LONG_EVERY, "checkpoint_every": LONG_EVERY},
    },
}


@pytest.fixture(scope="module")
def recipe(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("recipe") / "tiny.yaml"
    path.write_text(yaml.safe_dump(RECIPE, sort_keys=False))
    return path


def _run(recipe: Path, root: Path, *flags: str) -> int:
    return main(["run", str(recipe), "--runs-dir", str(root / "runs"),
                 "--datasets-dir", str(root / "datasets"), *flags])


def _metrics(run: Path) -> pd.DataFrame:
    return pd.read_csv(run / "metrics.csv").drop(columns=WALL_COLUMNS)


def _run_dir(root: Path, variant: str) -> Path:
    return root / "runs" / "tiny" / variant / "seed0"


@pytest.fixture(scope="module")
def local(recipe, tmp_path_factory) -> Path:
    """Every run of the recipe through the default local backend (a process per run)."""
    root = tmp_path_factory.mktemp("local")
    assert _run(recipe, root, "--jobs", "2") == 0
    return root


@pytest.fixture(scope="module")
def on_ray(recipe, ray_address, tmp_path_factory):
    root = tmp_path_factory.mktemp("ray")
    flags = ["--backend", "ray", "--address", ray_address, "--variants", "target", "algo"]
    code = _run(recipe, root, *flags)
    return root, flags, code


def test_ray_backend_gives_the_local_backends_results(local, on_ray, capfd):
    root, _, code = on_ray
    assert code == 0
    assert (root / "datasets" / "arm1-euclid-random-2-s1" / "meta" / "info.json").exists()
    for variant in ("target", "algo"):
        ray_run, local_run = _run_dir(root, variant), _run_dir(local, variant)
        assert (ray_run / "summary.json").exists(), variant
        log = (ray_run.parent / "seed0.log").read_text()
        assert log.startswith("ray attempt 1 on "), log  # it ran in a Ray worker
        pd.testing.assert_frame_equal(_metrics(ray_run), _metrics(local_run),
                                      check_exact=True, obj=variant)
        ours, theirs = (json.loads((r / "summary.json").read_text())
                        for r in (ray_run, local_run))
        for key in ("final_score", "final_return", "target_steps_used", "updates"):
            assert ours[key] == theirs[key], (variant, key)
        mine, other = (yaml.safe_load((r / "config.yaml").read_text())
                       for r in (ray_run, local_run))
        assert {k: v for k, v in mine.items() if k != "source"} == \
            {k: v for k, v in other.items() if k != "source"}
    assert not list((root / "runs").rglob(".*.lock")) and not list((root / "runs").rglob(
        "*.partial"))


def test_second_call_skips_finished_runs(recipe, on_ray, capfd):
    root, flags, code = on_ray
    assert code == 0
    capfd.readouterr()
    before = {p: p.stat().st_mtime_ns for p in (root / "runs").rglob("*") if p.is_file()}
    start = time.perf_counter()
    assert _run(recipe, root, *flags) == 0
    out, err = capfd.readouterr()
    assert "tiny: 0 runs finished now, 2 were already finished" in out, out
    assert "2 finished, 0 locked, 0 to resume, 0 to start" in err, err
    after = {p: p.stat().st_mtime_ns for p in (root / "runs").rglob("*") if p.is_file()}
    assert after == before  # nothing rewritten
    assert time.perf_counter() - start < 20  # and no cluster round trip needed


def _kill_after_first_checkpoint(partial: Path, killed: dict, *others: Path) -> None:
    """SIGKILL the Ray worker writing ``partial`` once its first checkpoint is on disk (and
    the same checkpoint of the ``others`` it steps together with)."""
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        try:
            meta = json.loads((partial / "checkpoint.json").read_text())
            pid = int((partial / ".lock").read_text())
            together = [json.loads((p / "checkpoint.json").read_text())["updates"]
                        for p in others]
        except (OSError, ValueError):
            time.sleep(0.01)
            continue
        if any(u != meta["updates"] for u in together):
            time.sleep(0.01)
            continue
        title = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        if pid == os.getpid() or "ray::" not in title:
            killed["error"] = f"pid {pid} ({title!r}) is not a Ray worker"
            return
        os.kill(pid, signal.SIGKILL)
        killed.update(pid=pid, updates=meta["updates"])
        return
    killed["error"] = f"no checkpoint in {partial} within 180 s"


def test_sigkilled_worker_is_retried_and_resumes_to_the_uninterrupted_run(
        local, recipe, ray_address, tmp_path, capfd):
    run = _run_dir(tmp_path, "long")
    killed: dict = {}
    killer = threading.Thread(target=_kill_after_first_checkpoint,
                              args=(run.with_name("seed0.partial"), killed), daemon=True)
    killer.start()
    assert _run(recipe, tmp_path, "--backend", "ray", "--address", ray_address,
                "--variants", "long") == 0
    killer.join(timeout=5)
    out, err = capfd.readouterr()
    assert "error" not in killed and killed.get("pid"), (killed, err[-3000:])
    assert LONG_EVERY <= killed["updates"] < LONG_UPDATES  # mid-run, after a checkpoint
    log = (run.parent / "seed0.log").read_text()
    assert "ray attempt 1 on " in log and "ray attempt 2 on " in log, log
    assert f"(pid {killed['pid']}): start" in log and "): resume" in log, log
    row = next(ln for ln in out.splitlines() if ln.startswith("tiny/long/seed0"))
    assert row.split()[1:2] == ["ok"] and row.split()[-1] == "2", row  # attempts
    pd.testing.assert_frame_equal(_metrics(run), _metrics(_run_dir(local, "long")),
                                  check_exact=True)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["target_steps_used"] == LONG_BUDGET == summary["target_budget"]
    assert summary["updates"] == LONG_UPDATES
    final = load_file(str(run / "checkpoint.safetensors"))
    assert final["target_buffer.obs"].shape[0] == LONG_BUDGET  # exactly the budget
    assert "Traceback" not in out + err


def test_a_group_of_seeds_is_one_task_and_resumes_together(recipe, ray_address, tmp_path,
                                                           capfd):
    """--seeds-per-process 2 on Ray: both seeds of a variant in one task, stepped together
    as in the local backend's process; its worker SIGKILLed after their first checkpoint,
    the retry resumes the group to the uninterrupted group's result, exactly."""
    local = tmp_path / "local"
    group = ["--variants", "long", "--seeds", "2", "--seeds-per-process", "2"]
    assert _run(recipe, local, *group, "--threads", "1") == 0
    assert (_run_dir(local, "long").parent / "seed1.log").resolve().name == "seeds_0_1.log"
    capfd.readouterr()
    root = tmp_path / "ray"
    seed0, seed1 = _run_dir(root, "long"), _run_dir(root, "long").with_name("seed1")
    killed: dict = {}
    killer = threading.Thread(target=_kill_after_first_checkpoint, daemon=True, args=(
        seed0.with_name("seed0.partial"), killed, seed1.with_name("seed1.partial")))
    killer.start()
    assert _run(recipe, root, "--backend", "ray", "--address", ray_address, *group) == 0
    killer.join(timeout=5)
    out, err = capfd.readouterr()
    assert "error" not in killed and killed.get("pid"), (killed, err[-3000:])
    log = (seed0.parent / "seed1.log").read_text()  # both seeds' log: one task's
    assert (seed0.parent / "seed1.log").resolve().name == "seeds_0_1.log"
    assert f"(pid {killed['pid']}): start" in log and "ray attempt 2 on " in log, log
    assert "): resume" in log, log
    for seed, run in enumerate((seed0, seed1)):
        row = next(ln for ln in out.splitlines() if ln.startswith(f"tiny/long/seed{seed}"))
        assert row.split()[1:2] == ["ok"] and row.split()[-1] == "2", row  # attempts
        reference = _run_dir(local, "long").with_name(f"seed{seed}")
        pd.testing.assert_frame_equal(_metrics(run), _metrics(reference), check_exact=True)
    assert not _metrics(seed0).equals(_metrics(seed1))  # two seeds, not one twice


def test_bad_recipe_fails_cleanly(recipe, ray_address, tmp_path, capfd):
    from test_reliability_support import one_line_error

    # a recipe that does not validate: one line, nothing written, no cluster used
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**RECIPE, "config": {**RECIPE["config"], "updatez": 3}}))
    assert _run(bad, tmp_path, "--backend", "ray", "--address", ray_address) == 2
    one_line_error(capfd.readouterr().err, str(bad), "unknown TransferConfig field 'updatez'")
    assert not (tmp_path / "runs").exists()
    # a run that fails for a user error (its source is not a dataset) fails once, in one line,
    # and the other run still finishes
    (tmp_path / "datasets" / "arm1-euclid-random-2-s1").mkdir(parents=True)
    assert _run(recipe, tmp_path, "--backend", "ray", "--address", ray_address,
                "--variants", "target", "algo") == 2
    out, err = capfd.readouterr()
    assert (_run_dir(tmp_path, "target") / "summary.json").exists()
    assert not _run_dir(tmp_path, "algo").exists()
    last = one_line_error(err.strip().splitlines()[-1], "1 run(s) failed, e.g. tiny/algo/seed0",
                          "exit 2: rc-offline transfer: error: ", "not a LeRobot dataset")
    assert last.startswith("rc-offline run: error: ")
    row = next(ln for ln in out.splitlines() if ln.startswith("tiny/algo/seed0"))
    assert row.split()[1] == "FAILED" and row.split()[-1] == "1", row  # no retry
    log = (_run_dir(tmp_path, "algo").parent / "seed0.log").read_text()
    assert log.count("ray attempt") == 1, log
    assert "Traceback" not in out + err + log


def test_backend_ray_without_ray_says_how_to_install(recipe, tmp_path, monkeypatch, capfd):
    from test_reliability_support import one_line_error

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    assert _run(recipe, tmp_path, "--backend", "ray") == 2
    one_line_error(capfd.readouterr().err, "needs Ray", "pip install 'rc-offline[ray]'")
    assert not (tmp_path / "runs").exists()


def test_a_learner_is_pretrained_by_its_own_task_before_the_runs_that_start_from_it(
        ray_address, tmp_path, capfd):
    """``init: pretrained`` on Ray: the dataset's collection, then its learner's
    pretraining, then the run that starts from it, each its own task."""
    data = {**RECIPE, "id": "tiny-init",
            "config": {**RECIPE["config"], "init": "pretrained"},
            "pretrain": {"updates": 10, "eval_every": 10, "eval_episodes": 1,
                         "score_episodes": 1, "batch_size": 32, "checkpoint_every": 10},
            "variants": {"algo": {"budget": "low_r", "select_steps": 5}}}
    path = tmp_path / "tiny-init.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--datasets-dir",
                 str(tmp_path / "datasets"), "--learners-dir", str(tmp_path / "learners"),
                 "--backend", "ray", "--address", ray_address])
    err = capfd.readouterr().err
    assert code == 0, err
    learner = tmp_path / "learners" / "arm1-euclid-random-2-s1"
    assert "pretraining " + str(learner) in err
    summary = json.loads((tmp_path / "runs" / "tiny-init" / "algo" / "seed0" /
                          "summary.json").read_text())
    assert summary["init"]["learner"] == str(learner)
    assert summary["selection"]["steps_used"] == 10


def test_a_source_run_is_trained_by_its_own_task_before_the_dataset_collected_from_it(
        ray_address, tmp_path, capfd):
    """``source_runs`` on Ray: the training, then the collection from it, then the run."""
    out = tmp_path / "sources" / "hc-tiny"
    data = {**RECIPE, "id": "tiny-source",
            "targets": [{"robot": "halfcheetah-gravity-0.5", "task": "halfcheetah-forward"}],
            "sources": [{"robot": "halfcheetah-v5", "task": "halfcheetah-forward",
                         "policy": f"run-stochastic:{out}", "episodes": 1}],
            "source_runs": [{"out": str(out), "robot": "halfcheetah-v5",
                             "task": "halfcheetah-forward", "budget": 60, "updates": 30,
                             "start_updates": 10, "eval_every": 30, "eval_episodes": 1,
                             "checkpoint_every": 30}],
            "config": {**RECIPE["config"], "eval_episodes": 1, "eval_every": 20},
            "variants": {"algo": {"budget": "low_r"}}}
    path = tmp_path / "tiny-source.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    code = main(["run", str(path), "--runs-dir", str(tmp_path / "runs"), "--datasets-dir",
                 str(tmp_path / "datasets"), "--backend", "ray", "--address", ray_address])
    err = capfd.readouterr().err
    assert code == 0, err
    assert "first 1 source run(s) to train and 1 dataset(s) to collect" in err
    assert f"trained {out} in" in err
    dataset = tmp_path / "datasets" / "halfcheetah-v5-halfcheetah-forward-run-stochastic-hc-tiny-1"
    assert err.index(f"trained {out} in") < err.index(f"collected {dataset} in")
    assert (out / "summary.json").exists()
    assert (tmp_path / "runs" / "tiny-source" / "algo" / "seed0" / "summary.json").exists()
