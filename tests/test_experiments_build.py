"""A recipe builds what it lacks: the source run its dataset is collected from is trained first
(a tiny SAC training on HalfCheetah-v5 here, resumed when interrupted), and a recipe may name
a dataset that exists elsewhere instead: a local Minari id (Gymnasium's ``mujoco/*`` sets need
no cards), a Hub repo id (pulled once; offline, one line), a folder (read where it is)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import gymnasium_minari

from rc_offline.cli import main
from rc_offline.data.buffer import load_dataset
from rc_offline.errors import RcOfflineError
from rc_offline.experiments.jobs import Job, child_env, transfer_args
from rc_offline.experiments.recipes import load_recipe

TARGET = {"robot": "halfcheetah-gravity-0.5", "task": "halfcheetah-forward"}
# a run of the recipe reads the source dataset: 20 updates, one 1000-step evaluation
CONFIG = {"updates": 20, "eval_every": 20, "eval_episodes": 1, "batch_size": 32,
          "start_updates": 5, "classifier_warmup": 5, "checkpoint_every": 20, "device": "cpu"}
SOURCE_RUN = {"robot": "halfcheetah-v5", "task": "halfcheetah-forward", "budget": 160,
              "updates": 80, "stop_score": None, "seed": 3, "start_updates": 20,
              "eval_every": 40, "eval_episodes": 1, "checkpoint_every": 20}


def recipe(tmp_path: Path, sources: list[dict], source_runs: list[dict] | None = None,
           name: str = "build") -> Path:
    data = {"id": name, "title": name, "description": "a recipe that builds what it lacks",
            "algorithm": "single", "targets": [TARGET], "sources": sources,
            "source_runs": source_runs or [], "config": CONFIG, "seeds": 1,
            "variants": {"algo": {"budget": 40}}}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run(path: Path, tmp_path: Path, *flags: str) -> int:
    return main(["run", str(path), "--runs-dir", str(tmp_path / "runs"),
                 "--datasets-dir", str(tmp_path / "datasets"), *flags])


def with_source_run(tmp_path: Path) -> tuple[Path, Path]:
    out = tmp_path / "sources" / "halfcheetah-tiny"
    sources = [{"robot": "halfcheetah-v5", "task": "halfcheetah-forward",
                "policy": f"run-stochastic:{out}", "episodes": 1, "dataset": "hc-tiny"}]
    return recipe(tmp_path, sources, [{"out": str(out), **SOURCE_RUN}]), out


def interrupt_after_first_checkpoint(path: Path) -> None:
    """Start the recipe's source training as a user would, Ctrl-C it once it checkpointed."""
    job = Job(load_recipe(path).source_runs()[0], "start", Path())
    partial = job.spec.out_dir.with_name(job.spec.out_dir.name + ".partial")
    child = subprocess.Popen([sys.executable, "-m", "rc_offline.cli", *transfer_args(job)],
                             env=child_env(1), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (partial / "checkpoint.safetensors").exists() and time.monotonic() < deadline:
        assert child.poll() is None, "the source training ended before its first checkpoint"
        time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    assert child.wait(timeout=60) == 130
    assert (partial / "checkpoint.safetensors").exists()


def test_a_missing_source_run_is_trained_then_the_dataset_collected_from_it(tmp_path, capfd):
    path, out = with_source_run(tmp_path)
    # dry run: what the recipe will make first, and nothing made
    assert main(["run", str(path), "--dry-run", "--datasets-dir",
                 str(tmp_path / "datasets")]) == 0
    shown = capfd.readouterr().out
    assert f"first: train {out} (halfcheetah-v5/halfcheetah-forward, up to 80 updates" in shown
    assert f"first: collect {tmp_path / 'datasets' / 'hc-tiny'}" in shown
    assert not out.exists() and not (tmp_path / "datasets").exists()
    interrupt_after_first_checkpoint(path)
    assert run(path, tmp_path) == 0
    err = capfd.readouterr().err
    assert f"resuming source run {out}" in err and f"trained {out}" in err
    metrics = (out / "metrics.csv").read_text().splitlines()
    assert metrics[-1].split(",")[0] == "80"  # the resumed training ran to its last update
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert (config["baseline"], config["seed"], config["budget"]) == ("target", 3, 160)
    meta = json.loads((tmp_path / "datasets" / "hc-tiny" / "meta" / "rc_offline.json")
                      .read_text())
    assert meta["policy"] == f"run-stochastic:{out}" and meta["episodes"] == 1
    assert (tmp_path / "runs" / "build" / "algo" / "seed0" / "summary.json").exists()
    # a second call: the training and the dataset are there, the run finished
    assert run(path, tmp_path) == 0
    err = capfd.readouterr().err
    assert "training source run" not in err and "collecting" not in err


def test_a_dataset_from_a_run_the_recipe_does_not_train_says_how(tmp_path, capfd):
    out = tmp_path / "sources" / "untrained"
    path = recipe(tmp_path, [{"robot": "halfcheetah-v5", "task": "halfcheetah-forward",
                              "policy": f"run:{out}", "episodes": 1}])
    assert run(path, tmp_path) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "add it to the recipe's 'source_runs'" in err[0], err
    assert not (tmp_path / "runs" / "build").exists() or not any(
        (tmp_path / "runs").rglob("summary.json"))


def test_a_recipe_names_a_minari_id_and_needs_no_cards(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    gymnasium_minari("mujoco/halfcheetah/medium-v0", "HalfCheetah-v5", steps=40)
    path = recipe(tmp_path, [{"minari": "mujoco/halfcheetah/medium-v0"}])
    loaded = load_recipe(path, datasets_dir=tmp_path / "datasets")
    imported = tmp_path / "datasets" / "mujoco-halfcheetah-medium-v0"
    assert loaded.configs["algo"].source == [str(imported)]
    assert run(path, tmp_path) == 0
    assert f"importing {imported} (the local Minari dataset mujoco/halfcheetah/medium-v0)" in \
        capfd.readouterr().err
    buffer = load_dataset(imported)
    assert (buffer.robot.name, buffer.task.name) == ("halfcheetah-v5", "halfcheetah-forward")
    assert len(buffer) == 80
    summary = json.loads((tmp_path / "runs" / "build" / "algo" / "seed0" / "summary.json")
                         .read_text())
    assert summary["target_steps_used"] <= 40


def test_a_missing_minari_id_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    path = recipe(tmp_path, [{"minari": "mujoco/halfcheetah/expert-v0"}])
    assert run(path, tmp_path) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err[-1].startswith("rc-offline run: error: ") and \
        "minari download mujoco/halfcheetah/expert-v0" in err[-1], err
    assert not any("Traceback" in line for line in err)
    assert not list((tmp_path / "datasets").glob("mujoco-*"))


def test_a_recipe_names_a_repo_id_or_a_folder(tmp_path, make_dataset, capfd, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    dataset = make_dataset(episodes=2)  # arm1/euclid
    arm = {"targets": [{"robot": "arm2", "task": "manhattan"}]}

    def arm_recipe(sources: list[dict], name: str) -> Path:
        path = recipe(tmp_path, sources, name=name)
        data = {**yaml.safe_load(path.read_text()), **arm}
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        return path

    # a folder is read where it is
    path = arm_recipe([{"folder": str(dataset)}], "by-folder")
    assert load_recipe(path).configs["algo"].source == [str(dataset)]
    assert run(path, tmp_path) == 0
    # a repo id with no local copy is pulled: offline, one line and no folder left behind
    path = arm_recipe([{"repo_id": "someone/arm1-data"}], "by-repo")
    assert run(path, tmp_path) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert "someone/arm1-data: cannot pull: HF_HUB_OFFLINE is set" in err[-1], err
    assert not (tmp_path / "datasets" / "arm1-data").exists()
    # ... and one pulled before (datasets/<name>) is used without the Hub
    import shutil

    shutil.copytree(dataset, tmp_path / "datasets" / "arm1-data")
    assert run(path, tmp_path) == 0
    assert "pulling" not in capfd.readouterr().err


@pytest.mark.parametrize(("source", "needle"), [
    ({"minari": "mujoco/halfcheetah/medium-v0", "robot": "halfcheetah-v5"},
     "names its own robot and task cards"),
    ({"minari": "mujoco/x-v0", "folder": "datasets/x"}, "give one of minari, repo_id and folder"),
    ({"policy": "random"}, "give 'robot' and 'task'"),
    ({"minari": "no version"}, "Minari dataset id 'no version' is not valid"),
    ({"repo_id": "../etc"}, "repo id '../etc' is not valid"),
])
def test_bad_dataset_origins_fail_when_the_recipe_is_read(tmp_path, source, needle):
    with pytest.raises(RcOfflineError, match=needle) as err:
        load_recipe(recipe(tmp_path, [source]))
    assert "field 'sources'[0]" in str(err.value) and "\n" not in str(err.value)


def test_bad_source_runs_fail_when_the_recipe_is_read(tmp_path):
    out = str(tmp_path / "s")
    for change, needle in (({"budget": "lots"}, "field 'budget'"),
                           ({"robot": "halfcheetah-v9"}, "unknown robot 'halfcheetah-v9'"),
                           ({"updates": 0}, "field 'updates' must be >= 1")):
        with pytest.raises(RcOfflineError, match=needle):
            load_recipe(recipe(tmp_path, [{"robot": "arm1", "task": "euclid"}],
                               [{"out": out, **SOURCE_RUN, **change}]))
    with pytest.raises(RcOfflineError, match="lists the same run twice"):
        load_recipe(recipe(tmp_path, [{"robot": "arm1", "task": "euclid"}],
                           [{"out": out, **SOURCE_RUN}, {"out": out, **SOURCE_RUN}]))


def test_the_odrl_recipes_train_the_runs_their_datasets_come_from():
    """Every shipped recipe whose dataset is collected from a run says how to train it, with
    the settings of the run the published figures come from."""
    for name in ("odrl-halfcheetah-gravity", "odrl-hopper-morph", "odrl-hopper-gravity-replay"):
        loaded = load_recipe(name)
        runs = {str(r.out_dir): r for r in loaded.source_runs()}
        for spec, _ in loaded.datasets():
            assert str(Path(spec.run_policy)) in runs, (name, spec.policy)
        (only,) = runs.values()
        assert only.config.baseline == "target" and only.config.stop_score == 33.0
