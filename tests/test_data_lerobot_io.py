"""Writing datasets: read back through lerobot's own LeRobotDataset, atomicity, locking."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from rc_offline.cards import load_task
from rc_offline.data.lerobot_io import RC_META_PATH, lock_path, write_dataset
from rc_offline.envs.tasks import task_reward
from rc_offline.errors import RcOfflineError


def _lerobot(root: Path):
    from rc_offline.data._lerobot import quiet_lerobot

    quiet_lerobot()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(f"local/{root.name}", root=root)


def test_written_dataset_loads_with_lerobot(small_dataset):
    ds = _lerobot(small_dataset)
    assert ds.num_episodes == 6 and ds.num_frames == 300 and len(ds) == 300
    assert ds.fps == 50 and ds.meta.robot_type == "arm1"
    assert ds.meta.info.codebase_version == "v3.0"
    shapes = {k: tuple(v["shape"]) for k, v in ds.features.items()}
    assert shapes["observation.state"] == (10,) and shapes["action"] == (2,)
    assert shapes["next.observation.state"] == (10,)
    for k in ("next.reward", "next.done", "next.truncated"):
        assert shapes[k] == (1,)
    assert ds.features["next.done"]["dtype"] == "bool"
    assert list(ds.meta.tasks.index) == [load_task("euclid").description]

    frame = ds[49]  # last frame of episode 0; the next one starts episode 1
    assert frame["observation.state"].shape == (10,) and frame["action"].shape == (2,)
    assert bool(frame["next.truncated"]) and not bool(frame["next.done"])
    assert int(ds[50]["episode_index"]) == 1 and int(ds[50]["frame_index"]) == 0

    table = ds.hf_dataset.with_format("numpy")[:]
    trunc, done = table["next.truncated"], table["next.done"]
    ends = np.r_[table["episode_index"][1:] != table["episode_index"][:-1], True]
    np.testing.assert_array_equal(trunc, ends)  # truncated exactly at episode ends
    assert not done.any()  # reacher episodes never terminate
    # rewards stored equal the task formula recomputed on the stored arrays
    obs, act, nxt = (np.asarray(table[k], np.float64) for k in
                     ("observation.state", "action", "next.observation.state"))
    recomputed = task_reward(load_task("euclid"), obs, act, nxt)
    np.testing.assert_allclose(table["next.reward"], recomputed, atol=2e-6)
    # within an episode, next state of frame t is the state of frame t+1
    np.testing.assert_array_equal(nxt[:-1][~ends[:-1]], obs[1:][~ends[:-1]])


def test_metadata_and_card_travel_with_dataset(small_dataset):
    meta = json.loads((small_dataset / RC_META_PATH).read_text())
    assert meta["robot"]["name"] == "arm1" and meta["robot"]["timestep"] == 0.01
    assert meta["task"]["name"] == "euclid" and meta["policy"] == "random"
    assert meta["seed"] == 1 and meta["episodes"] == 6 and meta["frames"] == 300
    assert meta["rc_offline_version"]
    card = (small_dataset / "README.md").read_text()
    assert "LeRobot" in card and "rc-offline" in card and "`arm1`" in card
    assert "Behaviour policy:** `random`" in card and "Episodes:** 6" in card


def test_bulk_writer_matches_lerobot_per_frame_writer(make_transitions, tmp_path):
    t = make_transitions(episodes=3, seed=2)
    fast = write_dataset(t, tmp_path / "fast", repo_id="local/x")
    slow = write_dataset(t, tmp_path / "slow", repo_id="local/x", writer="lerobot")
    files = sorted(p.relative_to(fast).as_posix() for p in fast.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(slow).as_posix() for p in slow.rglob("*")
                           if p.is_file())
    for rel in files:
        a, b = fast / rel, slow / rel
        if rel.endswith(".parquet"):
            ta, tb = pq.read_table(a), pq.read_table(b)
            assert ta.schema.equals(tb.schema), rel  # metadata differs only in fingerprint
            assert ta.equals(tb), rel
        elif rel.endswith(".json"):
            assert json.loads(a.read_text()) == json.loads(b.read_text()), rel
        else:
            assert a.read_text() == b.read_text(), rel


def test_refuses_existing_output_unless_overwrite(make_transitions, tmp_path):
    t = make_transitions(episodes=2)
    out = write_dataset(t, tmp_path / "d")
    with pytest.raises(RcOfflineError, match="already exists; pass --overwrite"):
        write_dataset(t, out)
    t2 = make_transitions(episodes=3, seed=5)
    write_dataset(t2, out, overwrite=True)
    assert _lerobot(out).num_episodes == 3
    assert [p.name for p in tmp_path.iterdir()] == ["d"]  # no temp dirs or locks left


def test_second_writer_refused_by_lock(make_transitions, tmp_path):
    out = tmp_path / "d"
    lock = lock_path(out)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        lock.write_text(str(sleeper.pid))  # a live process holds the lock
        with pytest.raises(RcOfflineError, match=r"another writer \(pid \d+\)"):
            write_dataset(make_transitions(episodes=1), out)
        assert not out.exists()
    finally:
        sleeper.kill()
        sleeper.wait()
    write_dataset(make_transitions(episodes=1), out)  # stale lock of a dead pid is taken over
    assert out.exists() and not lock.exists()


def test_rejects_bad_transitions(make_transitions, tmp_path):
    t = make_transitions(episodes=2)
    t.frame_index = t.frame_index + 1
    with pytest.raises(RcOfflineError, match="frame_index must count"):
        write_dataset(t, tmp_path / "x")
    t = make_transitions(episodes=1)
    t.metadata.pop("robot")
    with pytest.raises(RcOfflineError, match="no 'robot' card"):
        write_dataset(t, tmp_path / "x")
    assert not (tmp_path / "x").exists()


_KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    import conftest  # offline env, random-transition factory
    import lerobot.datasets.compute_stats as cs
    from rc_offline.data import commands
    from rc_offline.cli import main

    def rollout(robot, task, policy, episodes, seed, batch=64, progress=None, load_run=None):
        return conftest.random_transitions(episodes, seed, robot, task, policy=policy)

    real = cs.compute_episode_stats
    def slow_stats(*a, **k):  # slow the write down so the signal lands mid-way
        if not getattr(slow_stats, "said", False):
            print("WRITING", flush=True); slow_stats.said = True
        time.sleep(0.05)
        return real(*a, **k)

    commands._rollout_transitions = rollout
    cs.compute_episode_stats = slow_stats
    sys.exit(main(["collect", "--episodes", "40", "--policy", "random", "--out", {out!r}]))
""")


def test_collect_killed_by_signal_leaves_no_dataset(tmp_path):
    sigs = {"int": signal.SIGINT, "term": signal.SIGTERM, "kill": signal.SIGKILL}
    procs = {}
    for name in sigs:  # all three at once: the imports dominate
        script = _KILL_SCRIPT.format(tests=str(Path(__file__).parent),
                                     out=str(tmp_path / name))
        procs[name] = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True,
                                       env={**os.environ, "PYTHONUNBUFFERED": "1"})
    for name, proc in procs.items():
        line = proc.stdout.readline()
        assert line.strip() == "WRITING", proc.stderr.read()[-2000:]
        time.sleep(0.2)
        proc.send_signal(sigs[name])
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=60)
        out = tmp_path / name
        assert not out.exists(), name
        if name == "kill":
            assert proc.returncode == -signal.SIGKILL
        else:
            assert proc.returncode == 130, err[-2000:]
            assert "interrupted; no dataset written" in err
            assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f".{name}")) \
                == [], name  # no partial dir, no lock
    # SIGKILL cannot be caught: its partial dir and lock are stale, and the next writer
    # cleans them up
    from conftest import random_transitions

    out = write_dataset(random_transitions(1), tmp_path / "kill")
    assert out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".kill")]
