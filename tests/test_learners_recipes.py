"""Recipes with ``init: pretrained``: each source dataset's learner is pretrained once (a job
of the recipe), reused by every variant and seed, found again on a second call, and refused
in one line when it is not the recipe's (another dataset by fingerprint, other settings)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from rc_offline.errors import RcOfflineError
from rc_offline.experiments import runner
from rc_offline.experiments.recipes import load_recipe
from rc_offline.learners.folder import dataset_fingerprint, read_learner

RECIPE = {
    "id": "tiny-init", "title": "tiny", "description": "transfers from a pretrained start",
    "algorithm": "single", "targets": [{"robot": "arm2", "task": "manhattan"}],
    "sources": [{"robot": "arm1", "task": "euclid", "policy": "random", "episodes": 4,
                 "dataset": "arm1-random"}],
    "budgets": {"low_r": 40, "high_r": 80},
    "config": {"updates": 20, "eval_every": 10, "eval_episodes": 2, "batch_size": 32,
               "start_updates": 5, "classifier_warmup": 5, "init": "pretrained"},
    "pretrain": {"updates": 20, "eval_every": 20, "eval_episodes": 1, "score_episodes": 2,
                 "batch_size": 32, "checkpoint_every": 10},
    "seeds": 2,
    "variants": {"algo": {"budget": "low_r", "select_steps": 10},
                 "target": {"baseline": "target", "budget": "low_r", "init": ""}},
}


def load(tmp_path: Path, **changes):
    data = {**RECIPE, **changes}
    path = tmp_path / f"{data['id']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_recipe(path, datasets_dir=tmp_path / "datasets",
                       learners_dir=tmp_path / "learners")


def test_a_recipe_pretrains_each_source_once_and_every_variant_starts_from_it(tmp_path):
    loaded = load(tmp_path)
    learner = tmp_path / "learners" / "arm1-random"
    assert set(loaded.learners) == {str(learner)}
    assert loaded.configs["algo"].init == str(learner) and loaded.configs["target"].init == ""
    runs, lines = tmp_path / "runs", []
    result = runner.run_recipe(loaded, runs, jobs=2, log=lines.append,
                               datasets_dir=tmp_path / "datasets")
    assert all(r.ok for r in result.results), [r.error for r in result.results]
    assert sum(ln.startswith("pretraining ") for ln in lines) == 1, lines
    info = read_learner(learner)
    assert info.config["updates"] == 20
    assert info.config["dataset"]["fingerprint"] == dataset_fingerprint(
        tmp_path / "datasets" / "arm1-random")
    for seed in (0, 1):
        summary = json.loads((runs / "tiny-init" / "algo" / f"seed{seed}" /
                              "summary.json").read_text())
        assert summary["init"]["learner"] == str(learner)
    target = json.loads((runs / "tiny-init" / "target" / "seed0" / "summary.json").read_text())
    assert "init" not in target
    # a second call finds the learner: nothing is pretrained again
    lines.clear()
    more = load(tmp_path, variants={**RECIPE["variants"], "more": {"budget": "high_r"}})
    todo, _ = runner.plan(more.expand(runs), lines.append)
    try:
        runner.ensure_learners(todo, more, lines.append)
    finally:
        for job in todo:
            runner.release_lock(job.spec.out_dir)
    assert [j.spec.variant for j in todo] == ["more", "more"]
    assert not any(ln.startswith("pretraining ") for ln in lines), lines
    # another recipe's settings for the same dataset's learner: refused, before any run
    other = load(tmp_path, id="other", pretrain={**RECIPE["pretrain"], "updates": 30})
    with pytest.raises(RcOfflineError, match="not this recipe's learner.*updates"):
        runner.run_recipe(other, runs, jobs=1, log=lines.append,
                          datasets_dir=tmp_path / "datasets")
    assert not any((runs / "other").rglob("summary.json"))
    # the same folder name for other data: the fingerprint tells
    from conftest import random_transitions

    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.experiments.jobs import learner_mismatch
    from rc_offline.experiments.recipes import LearnerSpec

    elsewhere = write_dataset(random_transitions(2, seed=7), tmp_path / "elsewhere")
    spec = LearnerSpec(str(elsewhere), str(learner), tuple(sorted(RECIPE["pretrain"].items())))
    assert "another dataset" in learner_mismatch(spec)
    # a learner written before LayerNorm critics existed was made without them
    own = str(tmp_path / "datasets" / "arm1-random")
    config_file = learner / "config.json"
    written = json.loads(config_file.read_text())
    del written["pretrain"]["critic_layer_norm"]
    config_file.write_text(json.dumps(written))
    assert learner_mismatch(LearnerSpec(own, str(learner), spec.settings)) is None
    with_norm = tuple(sorted({**RECIPE["pretrain"], "critic_layer_norm": True}.items()))
    assert "critic_layer_norm" in learner_mismatch(LearnerSpec(own, str(learner), with_norm))


def test_a_recipe_refuses_pretrained_without_one_source_and_unknown_settings(tmp_path):
    with pytest.raises(RcOfflineError, match="'pretrained' is the learner of the variant's "
                                             "one source"):
        load(tmp_path, sources=[], variants={"x": {"budget": "low_r"}})
    with pytest.raises(RcOfflineError, match="field 'pretrain': unknown setting 'updatez'"):
        load(tmp_path, pretrain={"updatez": 3})
    with pytest.raises(RcOfflineError, match="'start_learners': 'clone': unknown setting"):
        load(tmp_path, start_learners={"clone": {"bc_wieght": 2.5}})


def test_a_recipe_pretrains_its_named_start_learners_once_and_runs_start_from_the_best(
        tmp_path):
    """``start_learners: {clone: ...}`` and a variant's ``start_candidates: [clone]``: the
    dataset's second learner (learners/<dataset>-clone) is pretrained once, with its own
    settings, and each run chooses its start between the two."""
    clone = {**RECIPE["pretrain"], "bc_weight": 2.5, "updates": 10}
    loaded = load(tmp_path, start_learners={"clone": clone},
                  variants={"algo": {"budget": "low_r", "select_steps": 10,
                                     "start_candidates": ["clone"]}})
    main, second = (str(tmp_path / "learners" / n) for n in ("arm1-random", "arm1-random-clone"))
    assert loaded.configs["algo"].start_candidates == [second]
    assert set(loaded.learners) == {main, second}
    lines = []
    result = runner.run_recipe(loaded, tmp_path / "runs", jobs=1, log=lines.append,
                               datasets_dir=tmp_path / "datasets")
    assert all(r.ok for r in result.results), [r.error for r in result.results]
    assert sum(ln.startswith("pretraining ") for ln in lines) == 2, lines
    assert read_learner(second).config["pretrain"]["bc_weight"] == 2.5
    assert read_learner(second).config["updates"] == 10
    summary = json.loads((tmp_path / "runs" / "tiny-init" / "algo" / "seed0" /
                          "summary.json").read_text())
    assert summary["selection"]["start_learners"] == [main, second]
    assert summary["selection"]["steps_used"] == 30  # two starts and the final policy


def test_a_recipe_starts_from_the_policy_that_wrote_its_data(tmp_path, monkeypatch):
    """``start_learners: {policy: {from_run: RUN}}`` and ``init: policy``: the recipe trains
    the source run, collects its dataset from it, makes the run's policy a learner
    (learners/<dataset>-policy, no update) and starts the variant from it; the learner is
    refused once the run is trained again."""
    monkeypatch.chdir(tmp_path)  # the source run's path is relative, as in the recipes
    run = "runs/sources/arm1-sac"
    loaded = load(tmp_path, sources=[{"robot": "arm1", "task": "euclid", "episodes": 3,
                                      "policy": f"run-stochastic:{run}",
                                      "dataset": "arm1-sac"}],
                  source_runs=[{"out": run, "robot": "arm1", "task": "euclid", "budget": 60,
                                "updates": 20, "start_updates": 5, "eval_every": 10,
                                "eval_episodes": 1, "checkpoint_every": 10}],
                  start_learners={"policy": {"from_run": run, "score_episodes": 2}},
                  variants={"algo": {"budget": "low_r", "select_steps": 10,
                                     "init": "policy"}}, seeds=1)
    learner = str(tmp_path / "learners" / "arm1-sac-policy")
    assert loaded.configs["algo"].init == learner and set(loaded.learners) == {learner}
    lines = []
    result = runner.run_recipe(loaded, tmp_path / "runs", jobs=1, log=lines.append,
                               datasets_dir=tmp_path / "datasets")
    assert all(r.ok for r in result.results), [r.error for r in result.results]
    assert [ln.split()[0] for ln in lines if ln.split()[0] in ("training", "making")] == [
        "training", "making"], lines
    info = read_learner(learner)
    assert info.config["run"]["path"] == run and info.config["updates"] == 20
    summary = json.loads((tmp_path / "runs" / "tiny-init" / "algo" / "seed0" /
                          "summary.json").read_text())
    assert summary["init"]["learner"] == learner
    from rc_offline.experiments.jobs import learner_mismatch

    spec = loaded.learners[learner]
    assert learner_mismatch(spec) is None
    checkpoint = Path(run) / "checkpoint.safetensors"
    checkpoint.write_bytes(checkpoint.read_bytes() + b" ")  # the run as trained again
    assert "trained again" in learner_mismatch(spec)
    with pytest.raises(RcOfflineError, match="'pretrained' is the name"):
        load(tmp_path, start_learners={"pretrained": {"updates": 3}})
