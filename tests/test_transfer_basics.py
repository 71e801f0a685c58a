"""Budget accounting, budget parsing, run directories and safe checkpoint loading."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from rc_offline.errors import RcOfflineError
from rc_offline.transfer.budget import BudgetExceeded, TargetWorld
from rc_offline.transfer.config import TransferConfig, parse_budget
from rc_offline.transfer.rundir import RunDirectory, load_checkpoint


@pytest.mark.parametrize("text, steps", [("1k", 1000), ("1000", 1000), ("50k", 50_000),
                                         ("1e3", 1000), ("2.5k", 2500), (0, 0)])
def test_parse_budget(text, steps):
    assert parse_budget(text) == steps


@pytest.mark.parametrize("text, message", [("-1", ">= 0"), ("abc", "not a number"),
                                           ("0.5", "whole number"), ("1e400", "whole number")])
def test_parse_budget_rejects(text, message):
    with pytest.raises(RcOfflineError, match=message):
        parse_budget(text)


def test_target_world_spends_exactly_the_budget():
    world = TargetWorld("arm2", "manhattan", target_budget=120, seed=0)
    for _ in range(120):
        world.step(np.zeros(2))
    assert world.used == 120 and world.remaining == 0
    with pytest.raises(BudgetExceeded):
        world.step(np.zeros(2))
    assert world.used == 120


def test_target_world_restore_continues_identically():
    a = TargetWorld("arm1", "euclid", 200, seed=3)
    actions = np.random.default_rng(0).uniform(-1, 1, (130, 2))
    for act in actions[:75]:
        a.step(act)
    b = TargetWorld("arm1", "euclid", 200, seed=3)
    b.restore(json.loads(json.dumps(a.state())))
    for act in actions[75:]:
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[1], rb[1])
        assert ra[2] == rb[2]
    assert a.used == b.used == 130


def test_config_rejects_unknown_and_bad_fields():
    with pytest.raises(RcOfflineError, match="unknown field 'budgett'"):
        TransferConfig.from_dict({"budgett": 3})
    with pytest.raises(RcOfflineError, match="field 'target_fraction' must be <= 1.0"):
        TransferConfig.from_dict({"target_fraction": 2.0})


def test_every_config_field_is_in_exactly_one_flag_group():
    """A new TransferConfig field fails here until FLAG_GROUPS (transfer/config.py) places it
    in the group of its concern; the mapping names no field that does not exist."""
    import collections
    import dataclasses

    from rc_offline.transfer.config import FLAG_GROUPS

    fields = [f.name for f in dataclasses.fields(TransferConfig)]
    placed = collections.Counter(name for names in FLAG_GROUPS.values() for name in names)
    assert not [n for n in fields if n not in placed], "place these fields in FLAG_GROUPS"
    assert not [n for n, count in placed.items() if count > 1], "in more than one group"
    assert not [n for n in placed if n not in fields], "FLAG_GROUPS names unknown fields"
    for title in FLAG_GROUPS:  # the config's docs name the same groups
        assert f"**{title}**" in TransferConfig.__doc__


def test_transfer_help_groups_flags_by_concern(monkeypatch):
    """``transfer --help`` prints the titled groups in order, the command's own flags in
    theirs; a field no group names yet is shown under 'other', not refused."""
    import argparse

    from rc_offline.transfer import config
    from rc_offline.transfer.commands import add_commands

    def help_text() -> str:
        sub = argparse.ArgumentParser(prog="rc-offline").add_subparsers()
        add_commands(sub)
        return sub.choices["transfer"].format_help()

    text = help_text()
    titles = [line[:-1] for line in text.splitlines() if line.endswith(":") and
              not line.startswith(" ")]
    assert titles == ["options"] + list(config.FLAG_GROUPS)
    execution = text.split("\nexecution:\n")[1]
    assert "--seed SEED" in execution and "--threads" in execution
    assert "--out OUT" in text.split("\nevaluation and output:\n")[1].split("\nexecution:")[0]
    groups = {title: tuple(n for n in names if n != "threads")
              for title, names in config.FLAG_GROUPS.items()}
    monkeypatch.setattr(config, "FLAG_GROUPS", groups)
    assert "\nother:\n  --threads THREADS" in help_text()


def test_run_directory_refuses_existing_and_is_atomic(tmp_path):
    run = RunDirectory.create(tmp_path / "r1")
    assert run.path.name == "r1.partial" and not (tmp_path / "r1").exists()
    run.write_config({"a": 1})
    final = run.finish({"done": True})
    assert final == tmp_path / "r1" and (final / "summary.json").exists()
    with pytest.raises(RcOfflineError, match="run directory exists; use --overwrite"):
        RunDirectory.create(tmp_path / "r1")


def test_checkpoint_refuses_pickle(tmp_path):
    run = RunDirectory.create(tmp_path / "evil")
    payload = pickle.dumps({"weights": torch.zeros(2)})
    (run.path / "checkpoint.safetensors").write_bytes(payload)
    with pytest.raises(RcOfflineError, match="not a safetensors checkpoint"):
        load_checkpoint(run.path)


def test_checkpoint_round_trip(tmp_path):
    run = RunDirectory.create(tmp_path / "ok")
    run.save_checkpoint({"w": torch.arange(4.0)}, {"updates": 7})
    tensors, meta = load_checkpoint(run.path)
    assert torch.equal(tensors["w"], torch.arange(4.0)) and meta == {"updates": 7}
