"""The model mode of dynamics compensation: a target dynamics model, its rollouts in the
learner's batches, their bounds, its diagnostics and its resume. Real MuJoCo worlds, real
LeRobot datasets, tiny sizes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from safetensors.torch import load_file

from rc_offline.cli import main
from rc_offline.compensation.model import DynamicsModel, DynamicsModelConfig, prediction_errors
from rc_offline.envs.family import terminated
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import run_transfer
from rc_offline.transfer.single import TransferRun

torch.set_num_threads(1)

MODEL = dict(updates=60, budget=60, batch_size=32, eval_every=30, eval_episodes=2,
             checkpoint_every=30, start_updates=5, classifier_warmup=5, model_warmup=20,
             model_rollout_every=10, model_rollout_starts=40, model_horizon=3,
             model_train_every=1)


@pytest.fixture(scope="module")
def cheetah_source(tmp_path_factory):
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions("halfcheetah-v5", "halfcheetah-forward", "random", episodes=2,
                            seed=0, episode_steps=100)
    return write_dataset(t, tmp_path_factory.mktemp("model") / "halfcheetah-random")


def _rundir(tmp_path: Path, name: str = "run"):
    from rc_offline.transfer.rundir import RunDirectory

    return RunDirectory.create(tmp_path / name)


@pytest.mark.parametrize("mode", ["model", "both"])
def test_model_mode_runs_end_to_end_on_a_reacher_gap(tmp_path, small_dataset, mode):
    config = TransferConfig(source=[str(small_dataset)], robot="arm1-obstacle", task="euclid",
                            compensation=mode, **MODEL)
    path, summary = run_transfer(config, 0, tmp_path / mode, progress=False, video=False)
    assert summary["compensation"]["dynamics_mode"] == mode
    diag = json.loads((path / "model_diagnostics.json").read_text())
    assert diag == summary["model_diagnostics"]
    assert np.isfinite([diag["model_error_1"], diag["model_error_3"]]).all()
    assert diag["model_predicted_steps"] > 0 and diag["model_train_steps"] == 60
    tensors = load_file(str(path / "checkpoint.safetensors"))
    assert any(k.startswith("model.net.") for k in tensors)
    assert tensors["model_buffer.obs"].shape[1] == 10 and len(tensors["model_buffer.obs"]) > 0
    # classifiers only where the mode has them
    assert any(k.startswith("classifiers.") for k in tensors) == (mode == "both")
    metrics = pd.read_csv(path / "metrics.csv")
    assert metrics["model_loss"].iloc[1:].notna().all()
    assert metrics["model_cut_fraction"].iloc[1:].between(0, 1).all()


def test_model_mode_runs_end_to_end_on_halfcheetah(tmp_path, cheetah_source):
    """17 observations, 6 actions, the learned reward head (a locomotion reward needs the
    x velocity, which the observation does not hold)."""
    config = TransferConfig(source=[str(cheetah_source)], robot="halfcheetah-gravity-0.5",
                            task="halfcheetah-backward", compensation="model", **MODEL)
    run = TransferRun(config, 0, _rundir(tmp_path), progress=False)
    assert run.classifiers is None and run.model_rollouts.inputs.exact_reward is None
    for _ in range(config.updates):
        run.step()
    rollouts = run.model_rollouts
    assert rollouts.size > 0 and rollouts.buffer["obs"].shape[1] == 17
    batch, _ = run._batch()
    assert batch.obs.shape == (32, 17)


def test_actor_rows_source_keeps_target_steps_and_rollouts_out_of_the_actor(tmp_path,
                                                                          small_dataset):
    config = TransferConfig(source=[str(small_dataset)], robot="arm1-obstacle", task="euclid",
                            compensation="both", actor_rows="source", target_fraction=0.25,
                            **MODEL)
    run = TransferRun(config, 0, _rundir(tmp_path), progress=False)
    assert run._batch()[0].actor_mask is None  # before any target step: source rows only
    for _ in range(30):
        run.step()
    assert run.target_buffer.size and run.model_rollouts.size
    batch, _ = run._batch()
    n_tgt, n_model = 8, 8  # 0.25 of 32 each; the source rows come first
    assert torch.equal(batch.actor_mask, (torch.arange(32) < 32 - n_tgt - n_model).float())
    # the default trains the actor on every row
    config.actor_rows = "all"
    assert run._batch()[0].actor_mask is None


def test_actor_rows_source_leaves_target_only_sac_plain(tmp_path):
    """A recipe's ``actor_rows: source`` reaches its target-only baseline too, which has no
    source rows: every row must still train its actor."""
    config = TransferConfig(baseline="target", robot="arm1", task="euclid", actor_rows="source",
                            **MODEL)
    run = TransferRun(config, 0, _rundir(tmp_path), progress=False)
    for _ in range(10):
        run.step()
    assert run._batch()[0].actor_mask is None
    before = {k: v.clone() for k, v in run.agent.state_dict().items() if k.startswith("actor.")}
    run.step()
    after = run.agent.state_dict()
    assert any(not torch.equal(v, after[k]) for k, v in before.items())


def test_actor_rows_source_is_refused_for_algorithms_2_and_3():
    with pytest.raises(ValueError, match="actor_rows"):
        TransferConfig(algorithm="cotrain", actor_rows="source").validate()


def test_rollouts_never_leave_the_observation_bounds_silently(tmp_path, small_dataset):
    config = TransferConfig(source=[str(small_dataset)], robot="arm1-obstacle", task="euclid",
                            compensation="model", **MODEL)
    run = TransferRun(config, 0, _rundir(tmp_path), progress=False)
    for _ in range(30):
        run.step()
    rollouts = run.model_rollouts
    low, high = rollouts.bounds()
    kept = rollouts.buffer["next_obs"][: rollouts.size]
    assert ((kept >= low) & (kept <= high)).all()
    before = rollouts.size
    with torch.no_grad():  # a model that predicts far outside every state seen
        rollouts.model.stack.net.biases[-1][..., :10] += 1e4
    metrics = rollouts.rollout()
    assert float(metrics["model_cut_fraction"]) == 1.0  # every step cut, and counted
    assert rollouts.size == before  # nothing kept
    assert rollouts.counts["cut"] >= config.model_rollout_starts


def test_the_model_learns_the_target_dynamics_from_both_domains():
    """Source and target differ by a known action gain; with the per-domain action
    encoders the target prediction beats the same model asked as the source."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    n, obs_dim = 2048, 3

    def step(obs, action, gain):
        return obs + 0.1 * torch.tanh(obs) + gain * action

    obs = torch.randn(n, obs_dim, generator=g)
    action = torch.rand(n, obs_dim, generator=g) * 2 - 1
    model = DynamicsModel(obs_dim, obs_dim, DynamicsModelConfig(members=3, batch_size=128))
    source_next, target_next = step(obs, action, 0.5), step(obs, action, -0.2)
    model.set_stats(obs, source_next - obs, torch.zeros(n))
    heldout = [(obs[:256], action[:256], target_next[:256])]
    before = prediction_errors(model, heldout, 1)["model_error_1"]
    for _ in range(600):
        i = torch.randint(0, n, (3, 64), generator=g)
        j = torch.randint(0, n, (3, 64), generator=g)
        model.update(torch.cat([obs[i], obs[j]], 1), torch.cat([action[i], action[j]], 1),
                     torch.cat([source_next[i], target_next[j]], 1), torch.zeros(3, 128),
                     torch.cat([torch.zeros(3, 64), torch.ones(3, 64)], 1))
    after = prediction_errors(model, heldout, 1)["model_error_1"]
    as_source = prediction_errors(model, heldout, 1, domain=0.0)["model_error_1"]
    assert after < 0.2 * before
    assert after < 0.5 * as_source  # the target's own action encoder is what predicts it


def test_termination_of_predicted_steps_matches_the_simulator():
    """Hopper's health read from observations agrees with Gymnasium's is_healthy on real
    random steps (falls included); a reacher never terminates."""
    from rc_offline.cards import load_robot, load_task
    from rc_offline.envs.locomotion import BatchedLocomotionWorlds

    worlds = BatchedLocomotionWorlds("hopper-v5", "hopper-forward", 8)
    worlds.reset(list(range(8)))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(120):
        obs, _, term, _, _ = worlds.step(rng.uniform(-1, 1, (8, 3)).astype(np.float32))
        from_obs = terminated(load_robot("hopper-v5"), load_task("hopper-forward"),
                              torch.as_tensor(obs))
        assert np.array_equal(from_obs.numpy(), term)
        ended += int(term.sum())
    assert ended > 0  # some fell
    reacher = terminated(load_robot("arm1"), load_task("euclid"), torch.zeros(4, 10))
    assert not reacher.any()


def test_model_mode_is_refused_for_algorithms_2_and_3():
    with pytest.raises(Exception, match="built for Algorithm 1"):
        TransferConfig.from_dict({"algorithm": "cotrain", "compensation": "model"}, "here")


# -- a killed model-mode run resumes to the uninterrupted result ------------------------------
FLAGS = ["--robot", "arm1-obstacle", "--task", "euclid", "--compensation", "model",
         "--updates", "90", "--budget", "60", "--batch-size", "32", "--eval-every", "30",
         "--eval-episodes", "2", "--checkpoint-every", "30", "--start-updates", "5",
         "--model-warmup", "20", "--model-rollout-every", "10", "--model-rollout-starts", "40",
         "--model-horizon", "3", "--device", "cpu", "--quiet", "--no-video"]

_CHILD = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, {tests!r})
    import conftest  # offline env, one torch thread
    from rc_offline.transfer import single
    from rc_offline.cli import main

    real_step = single.TransferRun.step_requests

    def step(self):  # killed mid-way between the checkpoints at 30 and 60
        if self.updates == 45:
            os.kill(os.getpid(), signal.SIGKILL)
        return (yield from real_step(self))

    single.TransferRun.step_requests = step
    sys.exit(main(["transfer", "--source", {source!r}, "--seed", "0", "--out", {out!r},
                   *{flags!r}]))
""")


def test_a_killed_model_mode_run_resumes_to_the_uninterrupted_metrics(tmp_path, small_dataset):
    whole = tmp_path / "whole"
    assert main(["transfer", "--source", str(small_dataset), "--seed", "0", "--out", str(whole),
                 *FLAGS]) == 0
    child = _CHILD.format(tests=str(Path(__file__).parent), source=str(small_dataset),
                          out=str(tmp_path / "killed"), flags=FLAGS)
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    partial = tmp_path / "killed.partial"
    assert json.loads((partial / "checkpoint.json").read_text())["updates"] == 30
    assert main(["transfer", "--resume", str(partial), "--quiet", "--no-video"]) == 0
    wall = ["updates_per_s", "wall_s"]
    expected = pd.read_csv(whole / "metrics.csv").drop(columns=wall)
    resumed = pd.read_csv(tmp_path / "killed" / "metrics.csv").drop(columns=wall)
    pd.testing.assert_frame_equal(resumed, expected, check_exact=True)
    a = load_file(str(whole / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "killed" / "checkpoint.safetensors"))
    for key in a:
        if key.startswith(("agent.", "model.", "model_buffer.")):
            assert torch.equal(a[key], b[key]), key


def test_stacked_dynamics_models_follow_each_seed_alone():
    """The seed axis: K seeds' ensembles as one stack take the steps each takes alone (up
    to the stacked matmuls' round-off), and a seed's checkpoint is the one-seed layout."""
    config = DynamicsModelConfig(members=2, hidden_sizes=(16, 16), batch_size=8)
    stack = DynamicsModel(3, 2, config, seeds=2, init=False)
    alone = []
    for k in range(2):
        torch.manual_seed(k)
        stack.init_seed(k)
        torch.manual_seed(k)
        alone.append(DynamicsModel(3, 2, config))
    data = [torch.Generator().manual_seed(10 + k) for k in range(2)]

    def batch(g):
        obs, action = torch.randn(2, 8, 3, generator=g), torch.randn(2, 8, 2, generator=g)
        return (obs, action, obs + 0.1 * torch.randn(2, 8, 3, generator=g),
                torch.randn(2, 8, generator=g), (torch.rand(2, 8, generator=g) > 0.5).float())

    for _ in range(5):
        batches = [batch(g) for g in data]
        stacked = stack.update_seeds(batches)
        for k, model in enumerate(alone):
            assert float(stacked[k]["model_loss"]) == pytest.approx(
                float(model.update(*batches[k])), rel=1e-5)
    for k, model in enumerate(alone):
        mine, theirs = stack.state_dict(k), model.state_dict()
        assert mine.keys() == theirs.keys()
        for key in theirs:
            assert torch.allclose(mine[key].float(), theirs[key].float(), atol=1e-5), key
        obs = torch.randn(4, 3)
        a = stack.member(k).predict(obs, torch.zeros(4, 2), sample=False).next_obs
        assert torch.allclose(a, model.predict(obs, torch.zeros(4, 2), sample=False).next_obs,
                              atol=1e-5)
    with pytest.raises(RuntimeError, match="update together"):
        stack.update(*batches[0])
