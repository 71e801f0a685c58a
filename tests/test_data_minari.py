"""Minari export/import through minari's own API, on real Minari datasets written under
``tmp_path`` (``MINARI_DATASETS_PATH``; nothing is ever downloaded)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from conftest import gymnasium_minari

from rc_offline.cli import main
from rc_offline.data.buffer import load_dataset
from rc_offline.data.minari_io import export_minari, import_minari

ID = "rc-offline/arm1-euclid-random-v0"


@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root



def gym_reacher_minari(dataset_id: str, episodes: int = 2, steps: int = 50,
                       observation_dim: int = 10, with_env: bool = True):
    """A Minari dataset of Gymnasium Reacher-v5 rollouts; returns (dataset, seen)."""
    return gymnasium_minari(dataset_id, "Reacher-v5", episodes, steps, observation_dim,
                            with_env)


def test_round_trip_is_exact(small_dataset, tmp_path, minari_root):
    import minari

    out = export_minari(small_dataset, ID)
    assert out == minari_root / ID and not list(minari_root.glob(".*"))
    # what a d3rlpy/CORL user sees through minari's own API
    ds = minari.load_dataset(ID)
    assert ds.total_episodes == 6 and ds.total_steps == 300
    episode = ds[1]
    assert episode.observations.shape == (51, 10) and episode.observations.dtype == np.float32
    assert episode.truncations[-1] and not episode.terminations.any()
    world = ds.recover_environment()
    assert world.unwrapped.robot.name == "arm1" and world.unwrapped.task.name == "euclid"
    src = load_dataset(small_dataset)
    np.testing.assert_array_equal(episode.actions, src.action[50:100].numpy())
    # and back
    back = import_minari(ID, tmp_path / "back")
    a, b = src, load_dataset(back)
    for name in a._TENSORS:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert a.sources[0].metadata == b.sources[0].metadata  # cards, policy, seed, returns
    assert json.loads((small_dataset / "meta/stats.json").read_text()) == \
        json.loads((back / "meta/stats.json").read_text())


def test_cli_export_and_import_by_id_and_folder(small_dataset, tmp_path, capsys, minari_root):
    assert main(["export", str(small_dataset), "--format", "minari", ID]) == 0
    assert ID in capsys.readouterr().out
    assert main(["import", ID, "--out", str(tmp_path / "by-id")]) == 0
    assert main(["import", str(minari_root / ID), "--out", str(tmp_path / "by-folder")]) == 0
    a, b = load_dataset(tmp_path / "by-id"), load_dataset(tmp_path / "by-folder")
    assert torch.equal(a.observation, b.observation) and len(a) == 300
    assert main(["export", str(small_dataset), "--format", "minari", ID, "--overwrite"]) == 0


def test_gymnasium_reacher_minari_dataset_imports(tmp_path):
    """A Minari dataset recorded in Gymnasium's Reacher-v5 (not by rc-offline): its cards
    come from the environment id."""
    _, seen = gym_reacher_minari("mujoco/reacher/random-v0")
    out = import_minari("mujoco/reacher/random-v0", tmp_path / "reacher")
    buf = load_dataset(out)
    assert buf.robot.name == "reacher-v5" and buf.task.name == "reacher-v5"
    obs = np.concatenate([o[:-1] for o in seen["obs"]]).astype(np.float32)
    nxt = np.concatenate([o[1:] for o in seen["obs"]]).astype(np.float32)
    np.testing.assert_array_equal(buf.observation.numpy(), obs)
    np.testing.assert_array_equal(buf.next_observation.numpy(), nxt)
    np.testing.assert_array_equal(buf.reward.numpy(),
                                  np.concatenate(seen["reward"]).astype(np.float32))
    assert buf.truncated.nonzero().flatten().tolist() == [49, 99]
    assert buf.sources[0].metadata["extra"]["minari_dataset_id"] == "mujoco/reacher/random-v0"


def test_bad_minari_inputs_are_one_line(small_dataset, make_transitions, tmp_path, cli):
    gym_reacher_minari("other/spaces-v0", episodes=1, steps=3, observation_dim=8)
    cli(["import", "other/spaces-v0", "--out", tmp_path / "x"], "other/spaces-v0",
        "observation space Box", "observes 10 numbers")
    gym_reacher_minari("other/unnamed-v0", episodes=1, steps=3, with_env=False)
    cli(["import", "other/unnamed-v0", "--out", tmp_path / "x"], "an unnamed environment",
        "name both with --robot CARD --task CARD")
    assert main(["import", "other/unnamed-v0", "--robot", "reacher-v5", "--task", "reacher-v5",
                 "--out", str(tmp_path / "named")]) == 0  # named cards: imported
    assert len(load_dataset(tmp_path / "named")) == 3
    shutil.rmtree(tmp_path / "named")
    cli(["import", "other/absent-v0", "--out", tmp_path / "x"], "no local Minari dataset",
        str(tmp_path / "minari"))
    cli(["import", "other/spaces-v0", "--robot", "arm7", "--out", tmp_path / "x"],
        "--robot: unknown robot 'arm7'")
    cli(["export", small_dataset, "--format", "minari", "no-version"],
        "Minari dataset id 'no-version' is not valid")
    # a next state that is not the next frame's cannot be one Minari observation sequence
    from rc_offline.data.lerobot_io import write_dataset

    t = make_transitions(episodes=2)
    t.next_observation[7] += 1.0
    odd = write_dataset(t, tmp_path / "odd")
    cli(["export", odd, "--format", "minari", "rc/odd-v0"], "episode 0, frame 7",
        "export it to MCAP instead")
    export_minari(small_dataset, ID)
    cli(["export", small_dataset, "--format", "minari", ID], "already exists", "--overwrite")
    cli(["import", ID, "--robot", "arm2", "--out", tmp_path / "x"], "--robot arm2",
        "robot card 'arm1'")
