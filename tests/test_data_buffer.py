"""Loading datasets as whole columns: contents, sampling, several datasets, validation."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from rc_offline.data import buffer as buffer_mod
from rc_offline.data.buffer import TransitionBatch, load_dataset
from rc_offline.errors import RcOfflineError

DATA = "data/chunk-000/file-000.parquet"


def test_load_matches_written_transitions(make_transitions, tmp_path):
    from rc_offline.data.lerobot_io import write_dataset

    t = make_transitions(episodes=3, seed=4)
    buf = load_dataset(write_dataset(t, tmp_path / "d"))
    assert len(buf) == 150 and buf.observation.dtype == torch.float32
    np.testing.assert_array_equal(buf.observation.numpy(), t.observation.astype(np.float32))
    np.testing.assert_array_equal(buf.next_observation.numpy(),
                                  t.next_observation.astype(np.float32))
    np.testing.assert_array_equal(buf.action.numpy(), t.action.astype(np.float32))
    np.testing.assert_array_equal(buf.reward.numpy(), t.reward.astype(np.float32))
    np.testing.assert_array_equal(buf.truncated.numpy(), t.truncated)
    assert buf.done.dtype == torch.bool and not buf.done.any()
    np.testing.assert_array_equal(buf.episode_index.numpy(), t.episode_index)
    assert buf.robot.name == "arm1" and buf.task.name == "euclid"
    assert buf.sources[0].policy == "random" and buf.sources[0].fps == 50
    np.testing.assert_allclose(buf.episode_returns().numpy(), t.episode_returns(), rtol=1e-5)


def test_sample_and_to(small_dataset):
    buf = load_dataset(small_dataset)
    a = buf.sample(64, torch.Generator().manual_seed(3))
    b = buf.sample(64, torch.Generator().manual_seed(3))
    assert isinstance(a, TransitionBatch)
    assert a.observation.shape == (64, 10) and a.action.shape == (64, 2)
    assert a.reward.shape == (64,) and a.done.dtype == torch.bool
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)  # same generator seed -> same batch
    # each sampled row is a real row of the buffer
    rows = {tuple(r) for r in buf.observation.tolist()}
    assert all(tuple(r) in rows for r in a.observation.tolist())
    moved = buf.to("cpu")
    assert moved is not buf and torch.equal(moved.reward, buf.reward)


def test_several_datasets_are_tagged(make_dataset):
    d1 = make_dataset("a", episodes=2, robot="arm1", task="euclid")
    d2 = make_dataset("b", episodes=3, robot="arm2", task="manhattan")
    d3 = make_dataset("c", episodes=1, robot="arm1", task="manhattan")
    buf = load_dataset([d1, d2, d3])
    assert len(buf) == 300
    assert buf.robots == ["arm1", "arm2"] and buf.tasks == ["euclid", "manhattan"]
    np.testing.assert_array_equal(buf.dataset_id.numpy(), np.repeat([0, 1, 2], [100, 150, 50]))
    np.testing.assert_array_equal(buf.robot_id.numpy(), np.repeat([0, 1, 0], [100, 150, 50]))
    np.testing.assert_array_equal(buf.task_id.numpy(), np.repeat([0, 1, 1], [100, 150, 50]))
    assert buf.episode_returns().shape == (6,)
    with pytest.raises(ValueError, match="mixes robots"):
        _ = buf.robot
    batch = buf.sample(32)
    assert batch.dataset_id.shape == (32,) and batch.robot_id.max() <= 1


def test_repo_id_resolves_to_local_copy(small_dataset, monkeypatch):
    monkeypatch.setattr(buffer_mod, "DATASETS_DIR", small_dataset.parent)
    assert len(load_dataset(f"someone/{small_dataset.name}")) == 300
    with pytest.raises(RcOfflineError, match="no local copy.*rc-offline pull someone/nope"):
        load_dataset("someone/nope")


@pytest.fixture
def copy(small_dataset, tmp_path):
    """A private copy of the shared dataset, to break."""
    return shutil.copytree(small_dataset, tmp_path / "broken")


def _edit_info(root, fn):
    path = root / "meta/info.json"
    info = json.loads(path.read_text())
    fn(info)
    path.write_text(json.dumps(info))


def _rewrite_data(root, fn):
    table = pq.read_table(root / DATA)
    pq.write_table(fn(table), root / DATA)


def _set_column(table, name, array):
    return table.set_column(table.schema.get_field_index(name), name, array)


def _nan_reward(table):
    r = table.column("next.reward").to_numpy().copy()
    r[7] = np.nan
    return _set_column(table, "next.reward", pa.array(r, pa.float32()))


def _wide_action(table):
    a = np.zeros((table.num_rows, 3), np.float32)
    return _set_column(table, "action", pa.FixedSizeListArray.from_arrays(
        pa.array(a.reshape(-1)), 3))


def _f64_obs(table):
    o = np.zeros((table.num_rows, 10), np.float64)
    return _set_column(table, "observation.state", pa.FixedSizeListArray.from_arrays(
        pa.array(o.reshape(-1)), 10))


@pytest.mark.parametrize("breakage, message", [
    (lambda r: shutil.rmtree(r / "meta"), "not a LeRobot dataset"),
    (lambda r: (r / "meta/info.json").unlink(), "meta/info.json: missing"),
    (lambda r: (r / "meta/info.json").write_text("{nope"), "not valid JSON"),
    (lambda r: _edit_info(r, lambda i: i.update(codebase_version="v2.1")),
     "codebase_version is 'v2.1', expected 'v3.0'"),
    (lambda r: _edit_info(r, lambda i: i["features"].pop("next.truncated")),
     "missing feature 'next.truncated'"),
    (lambda r: _edit_info(r, lambda i: i["features"]["action"].update(shape=[3])),
     "feature 'action' is float32 of shape \\[3\\], expected float32 of shape \\[2\\]"),
    (lambda r: _edit_info(r, lambda i: i["features"]["next.reward"].update(dtype="int64")),
     "feature 'next.reward' is int64"),
    (lambda r: _edit_info(r, lambda i: i["features"]["observation.state"].update(
        names=[f"x{k}" for k in range(10)])), "observation layout .* differs from the target"),
    (lambda r: _rewrite_data(r, _nan_reward), "'next.reward' holds NaN or inf \\(first at frame 7"),
    (lambda r: _rewrite_data(r, _wide_action), "column 'action' has type"),
    (lambda r: _rewrite_data(r, _f64_obs), "column 'observation.state' is float64"),
    (lambda r: (r / DATA).write_bytes(b"PAR1 garbage" * 10), "corrupt or unreadable parquet"),
    (lambda r: (r / DATA).unlink(), "no parquet files"),
    (lambda r: _rewrite_data(r, lambda t: t.slice(0, 100)), "total_frames is 300 but"),
    (lambda r: (r / "meta/rc_offline.json").unlink(), "rc_offline.json: missing"),
])
def test_validation_errors_are_one_line(copy, breakage, message):
    breakage(copy)
    with pytest.raises(RcOfflineError, match=message) as info:
        load_dataset(copy)
    assert "\n" not in str(info.value) and str(copy) in str(info.value)


def test_missing_path_is_one_line(tmp_path):
    with pytest.raises(RcOfflineError, match="no such dataset directory"):
        load_dataset(tmp_path / "absent")


def test_layout_check_can_be_disabled(copy):
    _edit_info(copy, lambda i: i["features"]["observation.state"].update(
        names=[f"x{k}" for k in range(10)]))
    assert len(load_dataset(copy, observation_names=None)) == 300
