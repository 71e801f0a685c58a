"""LeRobot datasets rc-offline did not write, as sources: recorded here with LeRobot's own
``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` from Gymnasium's Reacher-v5
(features observation.state, action, next.reward, next.done; no meta/rc_offline.json)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from test_reliability_support import snapshot

from rc_offline.cards import CARDS_DIR, load_robot, load_task
from rc_offline.cli import main
from rc_offline.data.buffer import load_dataset
from rc_offline.errors import RcOfflineError

STEPS, EPISODES = 50, 3  # Reacher-v5's time limit is 50 steps
REACHER = (load_robot("reacher-v5"), load_task("reacher-v5"))
TINY = ["--updates", "20", "--budget", "20", "--batch-size", "32", "--eval-every", "10",
        "--eval-episodes", "2", "--start-updates", "5", "--classifier-warmup", "5",
        "--device", "cpu", "--quiet"]


def record(root: Path, lengths: list[int], action_scale: float = 1.0, seed: int = 0) -> dict:
    """Gymnasium Reacher-v5 rollouts recorded as a LeRobot user would; returns what Gymnasium
    produced (per frame: obs, action, reward, the true next obs)."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rc_offline.data._lerobot import quiet_lerobot

    quiet_lerobot()
    features = {"observation.state": {"dtype": "float32", "shape": (10,), "names": None},
                "action": {"dtype": "float32", "shape": (2,), "names": None},
                "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
                "next.done": {"dtype": "bool", "shape": (1,), "names": None}}
    ds = LeRobotDataset.create("local/reacher-v5-random", fps=50, features=features,
                               root=root, use_videos=False)
    env = gym.make("Reacher-v5")
    rng = np.random.default_rng(seed)
    seen: dict[str, list] = {"obs": [], "action": [], "reward": [], "next": []}
    for e, length in enumerate(lengths):
        obs, _ = env.reset(seed=seed * 100 + e)
        for _ in range(length):
            action = (rng.uniform(-1, 1, 2) * action_scale).astype(np.float32)
            nxt, reward, terminated, truncated, _ = env.step(action)
            ds.add_frame({"observation.state": obs.astype(np.float32), "action": action,
                          "next.reward": np.array([reward], np.float32),
                          "next.done": np.array([terminated or truncated]),
                          "task": "reach the red target"})
            for k, v in zip(seen, (obs, action, reward, nxt), strict=True):
                seen[k].append(v)
            obs = nxt
        ds.save_episode()
    ds.finalize()
    return {k: np.asarray(v, np.float32) for k, v in seen.items()}


@pytest.fixture(scope="module")
def reacher(tmp_path_factory) -> tuple[Path, dict]:
    """A 3-episode Reacher-v5 dataset written by LeRobot (read-only: copy it to change it)."""
    root = tmp_path_factory.mktemp("foreign") / "reacher-v5-random"
    return root, record(root, [STEPS] * EPISODES)


@pytest.fixture
def copy(reacher, tmp_path):
    return shutil.copytree(reacher[0], tmp_path / "reacher")



def test_next_state_is_the_next_frame_and_the_last_frame_is_dropped(reacher):
    root, seen = reacher
    buf = load_dataset(root, cards=REACHER)
    # frame i's next state is frame i+1; frame 49 of each episode, whose next state LeRobot
    # never stored, is gone
    keep = np.tile(np.arange(STEPS) < STEPS - 1, EPISODES)
    assert len(buf) == EPISODES * (STEPS - 1) == buf.sources[0].frames
    np.testing.assert_array_equal(buf.next_observation.numpy(), seen["next"][keep])
    np.testing.assert_array_equal(buf.observation.numpy(), seen["obs"][keep])
    np.testing.assert_array_equal(buf.action.numpy(), seen["action"][keep])
    np.testing.assert_array_equal(buf.reward.numpy(), seen["reward"][keep])
    # the kept data of each episode ends truncated (bootstrapped through), never terminated
    assert buf.truncated.nonzero().flatten().tolist() == [48, 97, 146]
    assert not buf.done.any()
    assert buf.frame_index[:STEPS].tolist() == [*range(STEPS - 1), 0]
    source = buf.sources[0]
    assert source.cards_given and (source.robot, source.task) == REACHER
    assert source.fps == 50 and source.episodes == EPISODES


def test_foreign_dataset_is_the_source_of_a_short_transfer(reacher, tmp_path, capsys):
    root, _ = reacher
    before = snapshot(root)
    out = tmp_path / "run"
    assert main(["transfer", "--no-video", "--source", str(root), "--source-robot", "reacher-v5",
                 "--source-task", str(CARDS_DIR / "tasks" / "reacher-v5.yaml"),  # by path
                 "--robot", "arm2", "--task", "euclid", *TINY, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["source_world"] == "reacher-v5/reacher-v5"
    assert summary["target_world"] == "arm2/euclid" and summary["target_steps_used"] == 20
    assert "source_robot: reacher-v5" in (out / "config.yaml").read_text()
    assert snapshot(root) == before  # a source is only read


def test_recorded_next_state_is_kept_and_truncation_inferred(small_dataset, tmp_path):
    """With next.observation.state recorded but no next.truncated and no cards, every frame
    stays and the last one of each episode is the truncation."""
    ds = shutil.copytree(small_dataset, tmp_path / "no-cards")
    (ds / "meta/rc_offline.json").unlink()
    info = json.loads((ds / "meta/info.json").read_text())
    del info["features"]["next.truncated"]
    (ds / "meta/info.json").write_text(json.dumps(info))
    ours, theirs = load_dataset(small_dataset), load_dataset(ds, cards=(
        load_robot("arm1"), load_task("euclid")))
    for name in ours._TENSORS:
        assert torch.equal(getattr(ours, name), getattr(theirs, name)), name
    assert theirs.truncated.sum() == 6 and theirs.sources[0].cards_given


def test_done_at_a_time_limit_is_not_a_termination(small_dataset, tmp_path):
    """LeRobot's gym recordings set next.done = terminated or truncated; without
    next.truncated, a done at an episode's end is its time limit."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    ds = shutil.copytree(small_dataset, tmp_path / "done-at-limit")
    (ds / "meta/rc_offline.json").unlink()
    info = json.loads((ds / "meta/info.json").read_text())
    del info["features"]["next.truncated"]
    (ds / "meta/info.json").write_text(json.dumps(info))
    for f in (ds / "data").rglob("*.parquet"):
        table = pq.read_table(f)
        episode = table["episode_index"].to_numpy()
        last = np.r_[episode[1:] != episode[:-1], True]
        column = table.schema.get_field_index("next.done")
        table = table.set_column(column, "next.done", pa.array(last))
        pq.write_table(table.drop_columns(["next.truncated"]), f)
    theirs = load_dataset(ds, cards=(load_robot("arm1"), load_task("euclid")))
    ours = load_dataset(small_dataset)
    assert not theirs.done.any()
    assert torch.equal(theirs.truncated, ours.truncated)


def test_annotate_writes_the_cards_into_the_dataset(copy, small_dataset, tmp_path, capsys):
    assert main(["annotate", str(copy), "--robot", "reacher-v5", "--task", "reacher-v5"]) == 0
    assert "wrote robot 'reacher-v5'" in capsys.readouterr().out
    meta = json.loads((copy / "meta/rc_offline.json").read_text())
    assert meta["robot"]["name"] == "reacher-v5" and meta["annotated"]["by"] == "rc-offline annotate"
    assert meta["task_text"] == "reach the red target" and meta["frames"] == 147
    assert sorted(p.name for p in (copy / "meta").iterdir()) == [
        "episodes", "info.json", "rc_offline.json", "stats.json", "tasks.parquet"]
    assert not list(tmp_path.glob(".*"))  # no lock or temp file left
    # the cards now travel with the dataset: no flags needed, same transitions
    annotated, named = load_dataset(copy), load_dataset(copy, cards=REACHER)
    assert not annotated.sources[0].cards_given and annotated.robot == REACHER[0]
    assert torch.equal(annotated.next_observation, named.next_observation)
    assert main(["datasets", "--root", str(tmp_path)]) == 0
    assert "reacher-v5  reacher-v5" in capsys.readouterr().out
    # other cards only with --overwrite
    assert main(["annotate", str(copy), "--robot", "arm1", "--task", "euclid"]) == 2
    assert "already there (robot 'reacher-v5', task 'reacher-v5')" in capsys.readouterr().err
    assert main(["annotate", str(copy), "--robot", "arm1", "--task", "euclid",
                 "--overwrite"]) == 0
    assert load_dataset(copy).robot.name == "arm1"


def _edit_info(root: Path, fn) -> None:
    info = json.loads((root / "meta/info.json").read_text())
    fn(info)
    (root / "meta/info.json").write_text(json.dumps(info))


@pytest.mark.parametrize("change, needles", [
    (lambda i: i["features"]["action"].update(shape=[3]),
     ["feature 'action' has shape [3]", "robot card 'reacher-v5'", "2 torques"]),
    (lambda i: i["features"]["observation.state"].update(shape=[11]),
     ["feature 'observation.state' has shape [11]", "observes 10 numbers"]),
    (lambda i: i.update(fps=30), ["fps is 30", "'reacher-v5' acts at 50 Hz"]),
    (lambda i: i["features"].pop("next.reward"), ["missing feature 'next.reward'"]),
], ids=["action-shape", "observation-shape", "fps", "no-reward"])
def test_dataset_that_does_not_fit_the_cards(change, needles, copy, cli):
    _edit_info(copy, change)
    for argv in (["annotate", copy, "--robot", "reacher-v5", "--task", "reacher-v5"],
                 ["transfer", "--source", copy, "--source-robot", "reacher-v5",
                  "--source-task", "reacher-v5", *TINY, "--out", copy.parent / "run"]):
        cli(argv, "meta/info.json", *needles)


def test_bad_foreign_inputs_are_one_line(copy, small_dataset, cli, tmp_path):
    run = ["--out", tmp_path / "run", *TINY]
    cli(["transfer", "--source", copy, *run], "no meta/rc_offline.json", "--source-robot CARD",
        "rc-offline annotate")
    cli(["transfer", "--source", copy, "--source-robot", "reacher-v5", *run],
        "name both")  # one flag is not enough: the other would silently be its default
    cli(["transfer", "--source", copy, "--source-robot", "arm9", "--source-task", "euclid",
         *run], "--source-robot: unknown robot 'arm9'")
    cli(["annotate", copy, "--robot", "reacher-v5", "--task", "eucild"],
        "--task: unknown task 'eucild'")
    cli(["transfer", "--source", small_dataset, "--source-robot", "arm2",
         "--source-task", "euclid", *run], "--source-robot arm2", "robot card 'arm1'")
    cli(["annotate", small_dataset, "--robot", "arm2", "--task", "euclid"],
        "written by rc-offline collect/import")


def test_one_frame_episode_and_unscaled_actions_are_refused(tmp_path, cli):
    short = tmp_path / "short"
    record(short, [4, 1, 3])
    cli(["annotate", short, "--robot", "reacher-v5", "--task", "reacher-v5"],
        "episode 1 has one frame", "next.observation.state")
    loud = tmp_path / "loud"
    record(loud, [3], action_scale=200.0)  # raw torques, not Reacher's [-1, 1]
    cli(["annotate", loud, "--robot", "reacher-v5", "--task", "reacher-v5"],
        "'action' holds values outside [-1, 1]", "robot card 'reacher-v5'")


def test_cards_named_like_the_old_defaults_are_taken(small_dataset, tmp_path):
    """--source-robot arm1 --source-task euclid name cards like any other (their empty
    defaults mean "the dataset's own")."""
    from rc_offline.transfer.config import TransferConfig
    from rc_offline.transfer.sources import load_sources

    ds = shutil.copytree(small_dataset, tmp_path / "arm1-no-cards")
    (ds / "meta/rc_offline.json").unlink()
    config = TransferConfig(source=[str(ds)], source_robot="arm1", source_task="euclid")
    source = load_sources(config, torch.device("cpu"))
    assert source.name == "arm1/euclid" and len(source.obs) == len(load_dataset(small_dataset))
    with pytest.raises(RcOfflineError, match="robot and task cards are unknown"):
        load_sources(TransferConfig(source=[str(ds)]), torch.device("cpu"))
