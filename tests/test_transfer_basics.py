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
