"""The data layer on locomotion worlds (real MuJoCo, real LeRobot, tiny sizes): datasets of
Gymnasium's MuJoCo v5 HalfCheetah (17 observations, 6 actions, never terminates) and Hopper
(11, 3, terminates when it falls), sized by ``layout_of(robot, task)``; their reward
signals; termination kept apart from truncation; foreign LeRobot recordings; Minari and
MCAP round trips; policies of trained runs."""

from __future__ import annotations

import contextlib
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from rc_offline.cards import load_robot, load_task
from rc_offline.data.buffer import load_dataset
from rc_offline.data.lerobot_io import write_dataset
from rc_offline.envs.layout import layout_of
from rc_offline.envs.locomotion import SIGNAL_NAMES, LocomotionSignals, locomotion_reward
from rc_offline.envs.rollout import episode_returns_of, episode_seeds, rollout_transitions
from rc_offline.errors import RcOfflineError

CHEETAH = (load_robot("halfcheetah-v5"), load_task("halfcheetah-forward"))
HOPPER = (load_robot("hopper-v5"), load_task("hopper-forward"))
HOPPER_STEPS = 25  # a short time limit: some random Hopper episodes fall first, some reach it


def _collect(cards, episodes: int, steps: int, seed: int = 0):
    return rollout_transitions(*cards, "random", episodes=episodes, seed=seed, batch=2,
                               episode_steps=steps)


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """{name: (Transitions, dataset path)} of a 3-episode HalfCheetah dataset (20 steps
    each) and a 5-episode Hopper one (time limit 25); read-only."""
    root = tmp_path_factory.mktemp("locomotion")
    out = {}
    for name, cards, episodes, steps in (("halfcheetah", CHEETAH, 3, 20),
                                         ("hopper", HOPPER, 5, HOPPER_STEPS)):
        t = _collect(cards, episodes, steps)
        out[name] = (t, write_dataset(t, root / f"{name}-random"))
    return out


def _lerobot(root: Path):
    from rc_offline.data._lerobot import quiet_lerobot

    quiet_lerobot()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(f"local/{root.name}", root=root)


@pytest.mark.parametrize("name, obs_dim, act_dim", [("halfcheetah", 17, 6), ("hopper", 11, 3)])
def test_dataset_reads_back_through_lerobot_and_load_dataset(worlds, name, obs_dim, act_dim):
    t, root = worlds[name]
    robot, task = CHEETAH if name == "halfcheetah" else HOPPER
    layout = layout_of(robot, task)
    assert (layout.obs_dim, layout.act_dim) == (obs_dim, act_dim)

    ds = _lerobot(root)  # lerobot's own reader, offline
    assert ds.num_frames == len(t) and ds.num_episodes == t.num_episodes
    assert ds.fps == {"halfcheetah": 20, "hopper": 125}[name]  # 1 / (timestep x frame_skip)
    features = ds.features
    assert features["observation.state"]["shape"] == (obs_dim,)
    assert features["observation.state"]["names"] == list(layout.observation_names)
    assert features["action"]["shape"] == (act_dim,)
    assert features["next.observation.state"]["shape"] == (obs_dim,)
    assert features["next.signals"] == {"dtype": "float32", "shape": (len(SIGNAL_NAMES),),
                                        "names": list(SIGNAL_NAMES)}
    table = ds.hf_dataset.with_format("numpy")[:]
    np.testing.assert_array_equal(table["next.signals"], t.signals.astype(np.float32))
    np.testing.assert_array_equal(table["observation.state"], t.observation.astype(np.float32))
    np.testing.assert_array_equal(table["action"], t.action)
    np.testing.assert_array_equal(table["next.done"].reshape(-1), t.done)
    np.testing.assert_array_equal(table["next.truncated"].reshape(-1), t.truncated)

    buf = load_dataset(root)
    assert buf.layout == layout and buf.signal_names == SIGNAL_NAMES
    assert buf.observation.shape == (len(t), obs_dim) and buf.action.shape == (len(t), act_dim)
    assert buf.signals.dtype == torch.float32
    np.testing.assert_array_equal(buf.signals.numpy(), t.signals.astype(np.float32))
    np.testing.assert_array_equal(buf.done.numpy(), t.done)
    np.testing.assert_array_equal(buf.truncated.numpy(), t.truncated)
    idx = buf.sample_indices(8, torch.Generator().manual_seed(0))
    batch = buf.sample(8, torch.Generator().manual_seed(0))  # the same draws
    assert torch.equal(batch.action, buf.action[idx])
    assert buf.signals[idx].shape == (8, len(SIGNAL_NAMES))
    meta = json.loads((root / "meta/rc_offline.json").read_text())
    assert meta["observation_names"] == list(layout.observation_names)
    assert meta["signal_names"] == list(SIGNAL_NAMES) and meta["family"] == "locomotion"


def test_hopper_termination_and_truncation_stay_apart(worlds):
    t, root = worlds["hopper"]
    buf = load_dataset(root)
    done, trunc = buf.done.numpy(), buf.truncated.numpy()
    starts, bounds = buf.episode_bounds()
    lengths = np.diff(bounds)
    assert len(set(lengths)) > 1  # episodes end at different steps (auto-reset batches)
    fell = 0
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        assert not done[lo:hi - 1].any() and not trunc[lo:hi - 1].any()
        if hi - lo < HOPPER_STEPS:  # ended early: the hopper fell, a termination only
            assert done[hi - 1] and not trunc[hi - 1]
            assert buf.signals[hi - 1, SIGNAL_NAMES.index("healthy")] == 0
            fell += 1
        else:  # the time limit: a truncation (and a termination only if it fell right then)
            assert trunc[hi - 1]
    assert 0 < fell < len(lengths)  # both kinds of ending are in the data
    np.testing.assert_array_equal(buf.frame_index.numpy(),
                                  np.arange(len(t)) - np.repeat(starts, lengths))


@pytest.mark.parametrize("name", ["halfcheetah", "hopper"])
def test_rewards_recompute_from_the_signals(worlds, name):
    t, root = worlds[name]
    task = (CHEETAH if name == "halfcheetah" else HOPPER)[1]
    # in memory (float64 signals, the float32 actions stepped): bit for bit
    np.testing.assert_array_equal(
        locomotion_reward(task, LocomotionSignals(*t.signals.T), t.action), t.reward)
    # stored: float32 signals and rewards, so equal within float32 rounding only (the
    # velocity and the reward are each rounded once: a few 1e-7 relative)
    buf = load_dataset(root)
    signals = LocomotionSignals(*buf.signals.numpy().astype(np.float64).T)
    recomputed = locomotion_reward(task, signals, buf.action.numpy())
    np.testing.assert_allclose(recomputed, buf.reward.numpy(), rtol=1e-5, atol=1e-5)
    # the signals give any task for the base its reward: running backward
    backward = load_task("halfcheetah-backward") if name == "halfcheetah" else None
    if backward is not None:
        velocity = buf.signals[:, SIGNAL_NAMES.index("x_velocity")].numpy()
        ctrl = 0.1 * np.square(buf.action.numpy()).sum(-1)
        np.testing.assert_allclose(locomotion_reward(backward, signals, buf.action.numpy()),
                                   -velocity - ctrl, rtol=1e-5, atol=1e-5)


def test_collection_is_a_function_of_the_seed():
    a, b, c = (_collect(HOPPER, 4, HOPPER_STEPS, seed) for seed in (3, 3, 4))
    for k in ("observation", "action", "reward", "done", "truncated", "signals",
              "episode_index", "frame_index"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert not np.array_equal(a.observation[:5], c.observation[:5])
    # the per-episode returns evaluation asks for: the same episodes, the same returns
    from rc_offline.envs.policies import ZeroPolicy

    seeds = episode_seeds(5, 0, 3)
    zero = rollout_transitions(*HOPPER, ZeroPolicy(3), episodes=3, seed=5, batch=2)
    np.testing.assert_allclose(episode_returns_of(*HOPPER, ZeroPolicy(3), seeds, batch=2),
                               zero.episode_returns(), rtol=1e-12)


def test_episode_returns_of_a_reacher_policy_match_evaluation():
    from rc_offline.envs.evaluation import EVAL_SEED, episode_returns
    from rc_offline.envs.policies import RandomPolicy

    returns = episode_returns_of("arm1", "euclid", RandomPolicy(), EVAL_SEED + np.arange(4))
    np.testing.assert_array_equal(returns, episode_returns(RandomPolicy(), "arm1", "euclid", 4)[0])


def record_halfcheetah(root: Path, lengths: list[int], seed: int = 0) -> dict:
    """Gymnasium HalfCheetah-v5 rollouts recorded as a LeRobot user would (LeRobot's own
    ``create`` / ``add_frame`` / ``save_episode``; no rc-offline metadata, no signals)."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rc_offline.data._lerobot import quiet_lerobot

    quiet_lerobot()
    features = {"observation.state": {"dtype": "float32", "shape": (17,), "names": None},
                "action": {"dtype": "float32", "shape": (6,), "names": None},
                "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
                "next.done": {"dtype": "bool", "shape": (1,), "names": None}}
    ds = LeRobotDataset.create("local/halfcheetah-v5-random", fps=20, features=features,
                               root=root, use_videos=False)
    with contextlib.chdir(root.parent):  # Gymnasium's XML logs a MuJoCo notice to the cwd
        env = gym.make("HalfCheetah-v5")
    rng = np.random.default_rng(seed)
    seen: dict[str, list] = {"obs": [], "action": [], "reward": []}
    for e, length in enumerate(lengths):
        obs, _ = env.reset(seed=seed * 100 + e)
        for k in range(length):
            action = rng.uniform(-1, 1, 6).astype(np.float32)
            nxt, reward, terminated, truncated, _ = env.step(action)
            ds.add_frame({"observation.state": obs.astype(np.float32), "action": action,
                          "next.reward": np.array([reward], np.float32),
                          "next.done": np.array([terminated or truncated or k == length - 1]),
                          "task": "run forward"})
            for key, v in zip(seen, (obs, action, reward), strict=True):
                seen[key].append(v)
            obs = nxt
        ds.save_episode()
    ds.finalize()
    return {k: np.asarray(v, np.float32) for k, v in seen.items()}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("foreign") / "halfcheetah-v5-random"
    return root, record_halfcheetah(root, [12, 12])


def test_halfcheetah_recorded_by_lerobot_is_a_source(recorded, worlds):
    root, seen = recorded
    buf = load_dataset(root, cards=CHEETAH)
    assert buf.layout == layout_of(*CHEETAH) and buf.signals is None
    assert buf.sources[0].cards_given and buf.robot == CHEETAH[0]
    # the next state is the next frame; the last frame of each episode is dropped
    assert len(buf) == 2 * 11
    keep = np.r_[np.arange(11), 12 + np.arange(11)]
    np.testing.assert_array_equal(buf.observation.numpy(), seen["obs"][keep])
    np.testing.assert_array_equal(buf.next_observation.numpy(), seen["obs"][keep + 1])
    np.testing.assert_array_equal(buf.action.numpy(), seen["action"][keep])
    # HalfCheetah never terminates: an episode's end is a time limit
    assert not buf.done.any() and buf.truncated.numpy().nonzero()[0].tolist() == [10, 21]
    # with a dataset that has signals, the buffer has none (and says so)
    with pytest.warns(UserWarning, match="no next.signals"):
        mixed = load_dataset([worlds["halfcheetah"][1], root], cards=CHEETAH)
    assert mixed.signals is None and len(mixed) == len(worlds["halfcheetah"][0]) + 22


def test_foreign_action_width_that_misfits_the_card_is_refused(recorded, tmp_path):
    copy = shutil.copytree(recorded[0], tmp_path / "narrow")
    info_path = copy / "meta/info.json"
    info = json.loads(info_path.read_text())
    info["features"]["action"]["shape"] = [5]
    info_path.write_text(json.dumps(info))
    with pytest.raises(RcOfflineError) as err:
        load_dataset(copy, cards=CHEETAH)
    msg = str(err.value)
    assert "\n" not in msg and "feature 'action' has shape [5]" in msg
    assert "robot card 'halfcheetah-v5'" in msg and "6 actuators" in msg
    with pytest.raises(RcOfflineError, match="feature 'observation.state' has shape \\[17\\], "
                       "but robot card 'hopper-v5'.*observes 11 numbers"):
        load_dataset(recorded[0], cards=HOPPER)


def test_a_buffer_holds_one_layout(worlds):
    with pytest.raises(RcOfflineError) as err:
        load_dataset([worlds["halfcheetah"][1], worlds["hopper"][1]])
    msg = str(err.value)
    assert "\n" not in msg and "one layout" in msg
    assert "'hopper-v5' observes 11 numbers and acts with 3" in msg and "observes 17" in msg


def _same(a, b) -> None:
    for name in a._TENSORS:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert torch.equal(a.signals, b.signals)


def test_minari_round_trip_keeps_signals(worlds, tmp_path, monkeypatch):
    import minari

    from rc_offline.data.minari_io import export_minari, import_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    _, root = worlds["hopper"]
    export_minari(root, "rc-offline/hopper-random-v0")
    ds = minari.load_dataset("rc-offline/hopper-random-v0")
    assert ds.observation_space.shape == (11,) and ds.action_space.shape == (3,)
    assert ds.env_spec.id == "Hopper-v5"  # the unshifted base with its v5 reward
    episode = next(ds.iterate_episodes())
    assert episode.infos["signals"].shape == (len(episode.rewards) + 1, len(SIGNAL_NAMES))
    assert episode.terminations[-1] != episode.truncations[-1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing is dropped: no warning
        back = import_minari("rc-offline/hopper-random-v0", tmp_path / "back")
    _same(load_dataset(root), load_dataset(back))


def test_mcap_round_trip_keeps_signals(worlds, tmp_path):
    from rc_offline.data.mcap_io import export_mcap, import_mcap

    _, root = worlds["halfcheetah"]
    log = export_mcap(root, tmp_path / "halfcheetah.mcap")
    back = import_mcap(log, tmp_path / "back")
    _same(load_dataset(root), load_dataset(back))


@pytest.fixture(scope="module")
def cheetah_run(tmp_path_factory):
    """A run directory holding an untrained SAC for HalfCheetah's 17 observations and 6
    actions, saved with the run directory's own checkpoint writer."""
    from rc_offline.agents.sac import SAC, SACConfig
    from rc_offline.transfer.rundir import RunDirectory

    torch.manual_seed(0)
    agent = SAC(17, 6, SACConfig(hidden_sizes=(32, 32)))
    run = tmp_path_factory.mktemp("runs") / "cheetah-sac"
    run.mkdir()
    RunDirectory(run).save_checkpoint({f"agent.{k}": v for k, v in agent.state_dict().items()},
                                      {"agent": agent.hparams()})
    return run


def test_run_policy_acts_and_a_mismatch_is_refused(cheetah_run):
    from functools import partial

    from rc_offline.envs.policies import make_policy as make_any_policy
    from rc_offline.transfer.rundir import load_policy

    make_policy = partial(make_any_policy, load_run=load_policy)  # what collect hands down
    obs = np.zeros((4, 17))
    policy = make_policy(f"run:{cheetah_run}", *CHEETAH)
    policy.reset(obs, np.random.default_rng(0))
    action = policy.act(obs)
    assert action.shape == (4, 6) and np.abs(action).max() <= 1.0
    np.testing.assert_array_equal(action, policy.act(obs))  # deterministic: the mean action
    sampled = make_policy(f"run-stochastic:{cheetah_run}", *CHEETAH)
    draws = []
    for _ in range(2):  # sampled from the episode generator's seed: the same seed, the same draws
        sampled.reset(obs, np.random.default_rng(1))
        draws.append(sampled.act(obs))
    np.testing.assert_array_equal(*draws)
    assert not np.array_equal(draws[0], action)
    with pytest.raises(RcOfflineError) as err:
        make_policy(f"run:{cheetah_run}", *HOPPER)
    msg = str(err.value)
    assert "\n" not in msg and str(cheetah_run) in msg
    assert "observes 17 numbers and acts with 6" in msg and "observes 11 and acts with 3" in msg
    with pytest.raises(RcOfflineError, match="'expert' is a reacher policy.*locomotion robot "
                       "'hopper-v5' takes random, zero, run:PATH"):
        make_policy("expert", *HOPPER)
    with pytest.raises(RcOfflineError, match="a run's policy is not taken here"):
        make_any_policy(f"run:{cheetah_run}", *CHEETAH)  # no loader handed down


def collect(argv: list[str]) -> int:
    """``rc-offline collect ARGV`` through the data commands' own parser (the data layer's
    subcommand alone, without the rest of the CLI)."""
    import argparse

    from rc_offline.data.commands import add_commands

    parser = argparse.ArgumentParser(prog="rc-offline")
    add_commands(parser.add_subparsers())
    args = parser.parse_args(["collect", *argv])
    return args.handler(args)


def test_collect_halfcheetah_with_a_run_policy(cheetah_run, tmp_path, capsys):
    out = tmp_path / "cheetah"
    # no --task: the robot's forward task; 2 whole episodes of 1000 steps
    assert collect(["--robot", "halfcheetah-v5", "--policy", f"run:{cheetah_run}",
                    "--episodes", "2", "--out", str(out)]) == 0
    assert "collected 2 episodes, 2000 frames" in capsys.readouterr().out
    buf = load_dataset(out)
    assert buf.task.name == "halfcheetah-forward" and buf.signals.shape == (2000, 6)
    assert not buf.done.any() and buf.truncated.numpy().nonzero()[0].tolist() == [999, 1999]
    meta = json.loads((out / "meta/rc_offline.json").read_text())
    assert meta["policy"] == f"run:{cheetah_run}"
    assert [p.name for p in tmp_path.iterdir()] == ["cheetah"]  # nothing half-written beside it


def test_collect_refuses_a_reacher_policy_and_cameras_for_locomotion(tmp_path):
    out = tmp_path / "x"
    with pytest.raises(RcOfflineError, match="'mixed' is a reacher policy"):
        collect(["--robot", "hopper-v5", "--policy", "mixed", "--episodes", "1",
                 "--out", str(out)])
    with pytest.raises(RcOfflineError, match="--camera: camera views are rendered for "
                       "reacher robots only"):
        collect(["--robot", "hopper-v5", "--camera", "top", "--episodes", "1",
                 "--out", str(out)])
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_data_modules_import_in_layers():
    """rc_offline/data imports downward only (format -> readers -> buffer -> interchange):
    no cycle, and no import inside a function between two data modules but the CLI's."""
    import ast

    import rc_offline.data

    root = Path(rc_offline.data.__file__).parent
    edges: dict[str, set[str]] = {}
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text())
        top = set(map(id, tree.body))
        for node in ast.walk(tree):
            module = node.module if isinstance(node, ast.ImportFrom) else None
            if not module or not module.startswith("rc_offline.data"):
                continue
            names = ([a.name for a in node.names] if module == "rc_offline.data"
                     else [module.split(".")[2]])
            edges.setdefault(path.stem, set()).update(names)
            assert id(node) in top or path.stem == "commands", (path.stem, module)

    def reaches(a: str, b: str, seen: frozenset = frozenset()) -> bool:
        return any(n == b or (n not in seen and reaches(n, b, seen | {n}))
                   for n in edges.get(a, ()))

    assert not [m for m in edges if reaches(m, m)]
    assert not reaches("lerobot_io", "buffer") and not reaches("foreign", "buffer")
    assert edges["buffer"] >= {"foreign", "lerobot_io"}
