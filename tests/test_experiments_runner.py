"""The recipe runner: real transfer processes, skipping, locks, resume planning, datasets."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from rc_offline.errors import RcOfflineError
from rc_offline.experiments import runner
from rc_offline.experiments.recipes import load_recipe
from rc_offline.locks import lock_pid

TINY = {
    "id": "tiny", "title": "tiny", "description": "target-only smoke recipe",
    "algorithm": "single", "targets": [{"robot": "arm2", "task": "manhattan"}],
    "budgets": {"low_r": 20, "high_r": 40},
    "config": {"updates": 20, "eval_every": 10, "eval_episodes": 2, "batch_size": 32},
    "seeds": 1,
    "variants": {"target": {"baseline": "target", "budget": "low_r"},
                 "done": {"baseline": "target", "budget": "high_r"}},
}


def tiny(tmp_path: Path, **changes):
    data = {**TINY, **changes}
    path = tmp_path / f"{data['id']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_recipe(path, datasets_dir=tmp_path / "datasets")


def fake_finished(spec) -> None:
    spec.out_dir.mkdir(parents=True)
    (spec.out_dir / "config.yaml").write_text(
        yaml.safe_dump({"seed": spec.seed, **spec.config.resolved()}))
    (spec.out_dir / "summary.json").write_text(json.dumps({"final_score": 1.0}))


def test_run_skips_finished_and_runs_the_rest(tmp_path, monkeypatch):
    loaded = tiny(tmp_path)
    runs = tmp_path / "runs"
    specs = {s.variant: s for s in loaded.expand(runs)}
    fake_finished(specs["done"])
    launched = []
    real_launch = runner._launch
    monkeypatch.setattr(runner, "_launch", lambda group: (
        launched.extend(j.spec.variant for j in group.jobs), real_launch(group)))
    lines: list[str] = []
    result = runner.run_recipe(loaded, runs, jobs=2, log=lines.append)
    assert launched == ["target"]  # no process for the finished run
    assert result.counts == {"finished": 1, "locked": 0, "resume": 0, "start": 1}
    (only,) = result.results
    assert only.ok, only.error
    out = specs["target"].out_dir
    summary = json.loads((out / "summary.json").read_text())
    assert summary["target_steps_used"] == 20 and summary["updates"] == 20
    stored = yaml.safe_load((out / "config.yaml").read_text())
    assert stored == {"seed": 0, **specs["target"].config.resolved()}  # flags round-trip
    assert not runner.run_lock_path(out).exists()  # lock released
    assert any(ln.startswith("[1/1] target seed 0: score ") and
               ln.endswith("| done 1, running 0, failed 0, left 0, ETA 0 s") for ln in lines), lines
    # a second run starts nothing
    launched.clear()
    again = runner.run_recipe(loaded, runs, jobs=2, log=lines.append)
    assert launched == [] and again.counts["finished"] == 2 and again.results == []


def test_plan_locks_resume_and_restart(tmp_path):
    loaded = tiny(tmp_path, variants={v: {"baseline": "target"} for v in ("a", "b", "c", "d")})
    specs = {s.variant: s for s in loaded.expand(tmp_path / "runs")}
    # a: locked by another live process
    lock = runner.run_lock_path(specs["a"].out_dir)
    lock.parent.mkdir(parents=True)
    lock.write_text(str(os.getppid()))
    # b: interrupted with a checkpoint -> resume; c: without -> restart; d: stale lock -> start
    for v in ("b", "c"):
        partial = runner.partial_path(specs[v].out_dir)
        partial.mkdir(parents=True)
        (partial / "config.yaml").write_text(
            yaml.safe_dump({"seed": 0, **specs[v].config.resolved()}))
    (runner.partial_path(specs["b"].out_dir) / "checkpoint.safetensors").write_bytes(b"x")
    stale = runner.run_lock_path(specs["d"].out_dir)
    stale.parent.mkdir(parents=True)
    stale.write_text("999999999")
    lines: list[str] = []
    jobs, counts = runner.plan(list(specs.values()), lines.append)
    try:
        assert {j.spec.variant: j.mode for j in jobs} == {"b": "resume", "c": "start",
                                                         "d": "start"}
        assert counts == {"finished": 0, "locked": 1, "resume": 1, "start": 2}
        assert any("skip tiny/a/seed0: locked" in ln for ln in lines)
        assert not runner.partial_path(specs["c"].out_dir).exists()  # cleared for a fresh start
        assert runner.command(jobs[0])[-3:] == ["--resume", str(runner.partial_path(
            specs["b"].out_dir)), "--quiet"]
        # a second planner (another `run`) now sees b, c, d locked by this process's runner
        assert lock_pid(runner.run_lock_path(specs["b"].out_dir)) == os.getpid()
    finally:
        for j in jobs:
            runner.release_lock(j.spec.out_dir)
    assert lock.read_text() == str(os.getppid())  # someone else's lock is left alone


def test_transfer_argv_round_trips():
    import argparse
    import dataclasses

    from rc_offline.transfer.config import add_config_flags, config_from_args

    config = load_recipe("v6").configs["v6_vica_high_r_algo"]
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--out")
    # an optional field unset (stop_score None: no flag) and set
    for cfg in (config, dataclasses.replace(config, stop_score=33.0)):
        args = parser.parse_args(runner.transfer_argv(cfg, 3, Path("runs/x")))
        assert config_from_args(args) == cfg and args.seed == 3


def test_missing_algorithm_module_is_one_line(tmp_path, monkeypatch):
    from rc_offline.transfer import loop

    monkeypatch.setitem(loop.ALGORITHMS, "cotrain", "rc_offline.transfer.not_here:Run")
    loaded = tiny(tmp_path, variants={"tiny_low_r_algo": {"algorithm": "cotrain",
                                                           "baseline": "target"}})
    monkeypatch.setattr(runner, "_launch", lambda group: pytest.fail("must not start"))
    with pytest.raises(RcOfflineError, match=r"^algorithm 'cotrain' \(variants tiny_low_r_algo\) "
                       r"needs rc_offline.transfer.not_here, which is not in this checkout"):
        runner.run_recipe(loaded, tmp_path / "runs", log=lambda s: None)
    assert not list((tmp_path / "runs").rglob(".*.lock"))


def test_datasets_collected_once_and_checked(tmp_path):
    src = [{"robot": "arm1", "task": "euclid", "policy": "random", "episodes": 2, "seed": 1}]
    variants = {"tiny_low_r_algo": {"budget": "low_r"}}
    loaded = tiny(tmp_path, sources=src, variants=variants)
    (spec, path), = loaded.datasets(tmp_path / "datasets")
    assert path == tmp_path / "datasets" / "arm1-euclid-random-2-s1"
    assert loaded.configs["tiny_low_r_algo"].source == [str(path)]
    lines: list[str] = []
    assert runner.ensure_datasets(loaded, {str(path)}, tmp_path / "datasets", lines.append) == [path]
    from rc_offline.data.buffer import load_dataset

    assert len(load_dataset([path])) == 2 * 50
    assert runner.ensure_datasets(loaded, {str(path)}, tmp_path / "datasets", lines.append) == []
    # the same name with other contents is refused
    other = tiny(tmp_path, sources=[{**src[0], "seed": 1, "episodes": 2}], variants=variants)
    meta = path / "meta" / "rc_offline.json"
    data = json.loads(meta.read_text())
    meta.write_text(json.dumps({**data, "policy": "expert"}))
    with pytest.raises(RcOfflineError, match="policy 'expert' \\(recipe: 'random'\\)"):
        runner.ensure_datasets(other, {str(path)}, tmp_path / "datasets", lines.append)


def test_progress_counts_eta_and_final_table(tmp_path):
    loaded = tiny(tmp_path, variants={v: {"baseline": "target"} for v in ("a", "b", "c", "d")})
    a, b, c, _ = loaded.expand(tmp_path / "runs")
    lines: list[str] = []
    progress = runner.Progress(total=4, slots=2, log=lines.append)
    assert progress.eta(4) == "n/a"  # nothing finished yet: no estimate
    ok = runner.RunResult(a, True, 30.0, {"final_score": 51.25, "final_success": 0.5,
                                          "target_steps_used": 20})
    progress.finished(ok, running=2, left=1)  # 3 left, 2 at a time: 2 rounds of 30 s
    assert lines[-1].endswith("| done 1, running 2, failed 0, left 1, ETA 60 s"), lines
    failed = runner.RunResult(b, False, 5.0, error="exit 2: rc-offline transfer: error: x",
                              attempts=2)
    progress.finished(failed, running=1, left=0)
    assert "FAILED after 5 s, attempt 2 (exit 2: rc-offline transfer: error: x)" in lines[-1]
    assert lines[-1].endswith("| done 1, running 1, failed 1, left 0, ETA 30 s"), lines
    progress.finished(runner.RunResult(c, True, 270.0, {"final_score": 1.0}), 0, 0)
    assert progress.eta(11) == "15 min"  # 6 rounds x the mean 150 s of the runs done
    table = runner.results_table(progress.results).splitlines()
    assert table[0].split() == ["run", "status", "score", "success", "target", "steps",
                                "wall", "s", "attempts"]
    assert table[1].split() == ["tiny/a/seed0", "ok", "51.2", "0.50", "20", "30", "1"]
    assert table[2].split() == ["tiny/b/seed0", "FAILED", "-", "-", "-", "5", "2"]
    assert table[-1] == "tiny/b/seed0: exit 2: rc-offline transfer: error: x"


def test_a_run_written_with_the_old_source_card_defaults_still_matches(tmp_path):
    """source_robot/source_task defaulted to arm1/euclid before "" (the dataset's own cards)
    meant the same: such a run directory is no run with other settings."""
    from rc_offline.experiments.jobs import _config_diff
    from rc_offline.transfer.config import TransferConfig

    config = TransferConfig(updates=40)
    stored = {"seed": 0, **config.resolved(), "source_robot": "arm1", "source_task": "euclid"}
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(stored))
    assert _config_diff(tmp_path, config, 0) == []
    stored["source_robot"] = "arm2"
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(stored))
    assert _config_diff(tmp_path, config, 0) == ["source_robot"]
