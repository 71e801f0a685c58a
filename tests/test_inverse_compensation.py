"""The inverse mode of dynamics compensation: an inverse dynamics model fitted on the target
steps relabels source actions with the target action that reproduces their next state. Real
MuJoCo worlds, real LeRobot datasets, tiny sizes."""

from __future__ import annotations

import dataclasses

import pandas as pd
import pytest
import torch
from conftest import interrupted_after
from safetensors.torch import load_file

from rc_offline.compensation.inverse import InverseDynamics, InverseDynamicsConfig
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import resume_transfer, run_transfer
from rc_offline.transfer.single import TransferRun

torch.set_num_threads(1)

INVERSE = dict(updates=60, budget=60, batch_size=32, eval_every=30, eval_episodes=2,
               checkpoint_every=30, start_updates=5, compensation="inverse", inverse_warmup=10)


def _steps(robot: str, task: str, episodes: int, seed: int) -> dict[str, torch.Tensor]:
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions(robot, task, "random", episodes=episodes, seed=seed,
                            episode_steps=200)
    return {k: torch.as_tensor(getattr(t, name), dtype=torch.float32) for k, name in
            (("obs", "observation"), ("action", "action"), ("next_obs", "next_observation"))}


def test_the_inverse_model_recovers_the_actions_of_unseen_target_steps():
    """Fitted on 400 random steps of HalfCheetah under half gravity, it predicts the actions
    of 200 other steps far better than their mean does, and its members agree more there
    than on transitions no action of this robot makes."""
    fit = _steps("halfcheetah-gravity-0.5", "halfcheetah-forward", 2, seed=0)
    heldout = _steps("halfcheetah-gravity-0.5", "halfcheetah-forward", 1, seed=1)
    model = InverseDynamics(17, 6, InverseDynamicsConfig(hidden_sizes=(64, 64), batch_size=128),
                            seed=0)
    model.set_stats(fit["obs"], fit["next_obs"])
    for _ in range(300):
        model.update(fit["obs"], fit["action"], fit["next_obs"])
    predicted, spread = model.predict(heldout["obs"], heldout["next_obs"])
    error = (predicted - heldout["action"]).square().mean()
    baseline = (heldout["action"] - fit["action"].mean(0)).square().mean()
    assert error < 0.5 * baseline, (float(error), float(baseline))
    scrambled = heldout["next_obs"][torch.randperm(200, generator=torch.Generator().manual_seed(0))]
    _, scrambled_spread = model.predict(heldout["obs"], scrambled)
    assert scrambled_spread.mean() > spread.mean()


def test_inverse_mode_relabels_the_source_actions_where_the_members_agree(tmp_path,
                                                                          small_dataset):
    from rc_offline.transfer.rundir import RunDirectory

    config = TransferConfig(source=[str(small_dataset)], robot="arm1-broken", task="euclid",
                            **INVERSE)
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "run"), progress=False)
    assert run.classifiers is None and run.model_rollouts is None
    for _ in range(55):  # 32 target steps before its first step, then its warm-up
        run.step()
    assert run.inverse.steps >= config.inverse_warmup
    state = run.generator.get_state()
    batch, stats = run._source_batch(64)
    run.generator.set_state(state)
    idx = run.source.indices(64, run.generator)
    recorded = run.source.action[idx]
    changed = (batch["action"] != recorded).any(1)
    assert float(stats["relabelled_fraction"]) > 0 and changed.float().mean() == pytest.approx(
        float(stats["relabelled_fraction"]))
    assert float(stats["action_shift"]) > 0
    # the control cost follows the new action: the rewards of relabelled rows change
    assert not torch.equal(batch["reward"][changed], run.source.reward[idx][changed])
    run.ctx.config = dataclasses.replace(config, inverse_max_disagreement=0.0)
    run.generator.set_state(state)
    kept, stats = run._source_batch(64)
    assert torch.equal(kept["action"], recorded) and float(stats["relabelled_fraction"]) == 0


def test_an_inverse_mode_run_resumes_to_the_uninterrupted_run(tmp_path, small_dataset,
                                                              monkeypatch):
    config = TransferConfig(source=[str(small_dataset)], robot="arm1-broken", task="euclid",
                            **INVERSE)
    whole, summary = run_transfer(config, 1, tmp_path / "whole", progress=False, video=False)
    assert summary["compensation"]["dynamics_mode"] == "inverse"
    tensors = load_file(str(whole / "checkpoint.safetensors"))
    assert any(k.startswith("inverse.net.") for k in tensors)
    metrics = pd.read_csv(whole / "metrics.csv")
    assert metrics["inverse_loss"].iloc[-1] > 0  # it trains once 32 target steps are in
    assert 0 < metrics["relabelled_fraction"].iloc[-1] <= 1
    with interrupted_after(monkeypatch, 30), pytest.raises(KeyboardInterrupt):
        run_transfer(config, 1, tmp_path / "again", progress=False, video=False)
    again, _ = resume_transfer(tmp_path / "again.partial", progress=False, video=False)
    ours, theirs = (pd.read_csv(p / "metrics.csv").drop(columns=["wall_s", "updates_per_s"])
                    for p in (again, whole))
    pd.testing.assert_frame_equal(ours, theirs)
