"""CLI smoke: collect, datasets, export, import, push --dry-run, through rc_offline.cli.main."""

from __future__ import annotations

import json

from rc_offline.cli import main
from rc_offline.data.buffer import load_dataset


def test_collect_export_import_list(rollout_or_random, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["collect", "--episodes", "3", "--policy", "random", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    ds = tmp_path / "datasets" / "arm1-euclid-random"
    assert "collected 3 episodes, 150 frames" in out and "mean return" in out
    assert str(ds) in out
    meta = json.loads((ds / "meta/rc_offline.json").read_text())
    assert meta["policy"] == "random" and meta["seed"] == 2 and meta["episodes"] == 3

    # refuses an existing output unless --overwrite; errors exit 2 with one line
    assert main(["collect", "--episodes", "3", "--policy", "random"]) == 2
    err = capsys.readouterr().err
    assert "already exists; pass --overwrite" in err and err.count("\n") == 1
    assert main(["collect", "--episodes", "2", "--policy", "random", "--overwrite"]) == 0
    assert load_dataset(ds).sources[0].episodes == 2

    assert main(["export", str(ds), "--format", "mcap", "run.mcap"]) == 0
    assert main(["import", "run.mcap", "--out", "datasets/back"]) == 0
    assert len(load_dataset("datasets/back")) == 100

    capsys.readouterr()
    assert main(["datasets"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split() == ["name", "robot", "task", "policy", "episodes", "frames",
                                "mean_return"]
    assert [r.split()[:6] for r in table[1:]] == [
        ["arm1-euclid-random", "arm1", "euclid", "random", "2", "100"],
        ["back", "arm1", "euclid", "random", "2", "100"]]

    assert main(["push", str(ds), "--repo-id", "me/arm1-euclid-random", "--dry-run"]) == 0
    assert "dataset card" in capsys.readouterr().out
    assert main(["pull", "me/elsewhere"]) == 2  # offline: one line, exit 2
    assert "HF_HUB_OFFLINE" in capsys.readouterr().err


def test_collect_defaults(rollout_or_random):
    from rc_offline.cli import build_parser

    args = build_parser().parse_args(["collect"])
    assert (args.robot, args.task, args.policy, args.episodes, args.seed) == \
        ("arm1", "euclid", "mixed", 1000, 0)
    assert args.out is None and args.repo_id is None and not args.overwrite
    assert rollout_or_random.default_name("arm1", "euclid", "mixed") == "arm1-euclid-mixed"
    assert rollout_or_random.default_name("arm1", "euclid", "checkpoint:runs/a/sac.pt") == \
        "arm1-euclid-checkpoint-sac"


def test_datasets_empty(tmp_path, capsys):
    assert main(["datasets", "--root", str(tmp_path)]) == 0
    assert "no datasets" in capsys.readouterr().out
