"""Algorithm 1 end to end with tiny sizes: run directory, exact budget, baselines, CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

from rc_offline.cli import main
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import run_transfer
from rc_offline.transfer.rundir import load_policy
from rc_offline.transfer.single import TransferRun

TINY = dict(updates=60, budget=40, batch_size=32, eval_every=30, eval_episodes=2,
            checkpoint_every=30, start_updates=10, classifier_warmup=10)


def test_compensated_run_writes_complete_run_directory(tmp_path, make_dataset):
    source = make_dataset("src", episodes=4, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm2", task="manhattan", **TINY)
    out, summary = run_transfer(config, seed=0, out=tmp_path / "run", progress=False, video=False)
    assert out == tmp_path / "run" and not (tmp_path / "run.partial").exists()
    for name in ("config.yaml", "metrics.csv", "checkpoint.safetensors", "summary.json",
                 "learning_curve.png"):
        assert (out / name).exists(), name
    metrics = pd.read_csv(out / "metrics.csv")
    assert list(metrics["updates"]) == [0, 30, 60]
    assert metrics["target_steps"].iloc[-1] == 40 == summary["target_steps_used"]
    assert summary["compensation"] == {"dynamics": True, "task": True,
                                       "dynamics_mode": "classifier", "notes": []}
    assert metrics["delta_r_task"].notna().iloc[-1] and metrics["delta_r_dynamics"].notna().iloc[-1]
    assert json.loads((out / "summary.json").read_text())["final_score"] == pytest.approx(
        metrics["eval_score"].iloc[-1])


def test_budget_is_exact_and_evaluation_never_buffered(tmp_path, make_dataset):
    source = make_dataset("src", episodes=2)
    config = TransferConfig(source=[str(source)], robot="arm2", task="euclid", **TINY)
    from rc_offline.transfer.rundir import RunDirectory

    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "r"), progress=False)
    run.run()
    assert run.target.used == run.target_buffer.size == 40
    # evaluations ran 3 times x 2 episodes x 50 steps; none of it is in the buffer
    assert run.target_buffer.size == config.budget


def test_target_baseline_needs_no_source(tmp_path):
    config = TransferConfig(baseline="target", source=[], robot="arm1", task="euclid", **TINY)
    _, summary = run_transfer(config, seed=1, out=tmp_path / "t", progress=False, video=False)
    assert summary["source_world"] is None and summary["target_steps_used"] == 40


def test_source_baseline_takes_no_target_steps(tmp_path, make_dataset):
    source = make_dataset("src", episodes=2)
    config = TransferConfig(baseline="source", source=[str(source)], robot="arm2", **TINY)
    _, summary = run_transfer(config, seed=0, out=tmp_path / "s", progress=False, video=False)
    assert summary["target_steps_used"] == 0 and summary["target_budget"] == 0


def test_same_robot_turns_dynamics_compensation_off(tmp_path, make_dataset):
    source = make_dataset("src", episodes=2, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm1", task="manhattan", **TINY)
    _, summary = run_transfer(config, seed=0, out=tmp_path / "v3", progress=False, video=False)
    assert summary["compensation"]["dynamics"] is False and summary["compensation"]["task"]


def test_checkpoint_round_trip_reproduces_actions(tmp_path, make_dataset):
    source = make_dataset("src", episodes=2)
    config = TransferConfig(source=[str(source)], robot="arm2", task="euclid", **TINY)
    out, _ = run_transfer(config, seed=0, out=tmp_path / "c", progress=False, video=False)
    a, b = load_policy(out), load_policy(out)
    obs = torch.randn(8, 10).numpy()
    assert (a.act(obs, deterministic=True) == b.act(obs, deterministic=True)).all()


def test_cli_transfer_and_evaluate(tmp_path, capsys):
    run = tmp_path / "cli"
    argv = ["transfer", "--baseline", "target", "--robot", "arm1", "--task", "euclid",
            "--updates", "40", "--budget", "30", "--batch-size", "32", "--eval-every", "20",
            "--eval-episodes", "2", "--out", str(run), "--quiet"]
    assert main(argv) == 0
    assert "normalised score" in capsys.readouterr().out
    assert main(["evaluate", str(run), "--robot", "arm2", "--task", "manhattan",
                 "--episodes", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["world"] == "arm2/manhattan" and result["episodes"] == 2
    assert main(argv) == 2  # exists: refused without --overwrite
    assert "run directory exists" in capsys.readouterr().err


def test_cli_bad_budget_is_one_line(capsys):
    assert main(["transfer", "--budget", "lots"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not a number of steps" in err


def test_learned_target_reward_and_online_source(tmp_path, make_dataset):
    source = make_dataset("src", episodes=2)
    config = TransferConfig(source=[str(source)], robot="arm2", task="manhattan",
                            target_reward_model=True, source_online=True, source_envs=2,
                            **{**TINY, "updates": 120, "eval_every": 60})
    out, summary = run_transfer(config, seed=0, out=tmp_path / "rm", progress=False, video=False)
    metrics = pd.read_csv(out / "metrics.csv")
    assert metrics["reward_model_loss"].notna().iloc[-1]
    # 1 online source transition per update: 2 worlds stepped every 2nd update -> 120 steps,
    # 60 per world, so one finished 50-step episode each is logged
    assert summary["source_online_steps"] == 120
    from rc_offline.data.buffer import load_dataset

    logged = load_dataset(out / "source_rollouts")
    assert len(logged) == 100 and logged.robot.name == "arm1"


def test_compensation_exploration_adapts_theta(tmp_path, make_dataset):
    source = make_dataset("src", episodes=2)
    config = TransferConfig(source=[str(source)], robot="arm2", task="euclid", explore_theta=1.0,
                            **{**TINY, "updates": 90})
    out, summary = run_transfer(config, seed=0, out=tmp_path / "x", progress=False, video=False)
    theta = pd.read_csv(out / "metrics.csv")["theta"]
    assert theta.notna().all() and theta.iloc[0] == 1.0  # first evaluation sets the reference
    explore = summary["exploration"]
    assert explore["theta"] == pytest.approx(theta.iloc[-1])
    assert explore["increases"] + explore["decreases"] == len(theta) - 1


def test_observation_scaling_uses_source_statistics_with_relabelled_goals(tmp_path,
                                                                         make_dataset):
    from rc_offline.envs.tasks import sample_goals
    from rc_offline.transfer.rundir import RunDirectory

    source = make_dataset("src", episodes=4, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm1", task="manhattan", **TINY)
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "r"), progress=False)
    mean, std = run.observation_stats
    assert torch.equal(run.agent.actor.scaler.mean[0, 0], mean)  # seed 0 of the stack
    assert torch.allclose(run.agent.critic.scaler.inv_std[0, 0], 1.0 / std.clamp_min(1e-2))
    # joint velocities (cols 6, 7) spread far wider than the fingertip-goal offset (8, 9)
    assert std[6:8].min() > 10 * std[8:].max()
    # half the goals are relabelled into manhattan's region (x < 0), half stay euclid's (x > 0)
    recorded_x = float(run.source.obs[:, 4].mean())
    manhattan_x = float(sample_goals(run.task, 2000, np.random.default_rng(0))[:, 0].mean())
    assert recorded_x > 0 > manhattan_x
    assert float(mean[4]) == pytest.approx((recorded_x + manhattan_x) / 2, abs=0.02)
    plain = TransferRun(TransferConfig(source=[str(source)], robot="arm1", task="manhattan",
                                       obs_normalization=False, **TINY), 0,
                        RunDirectory.create(tmp_path / "p"), progress=False)
    assert plain.observation_stats is None
    assert torch.equal(plain.agent.actor.scaler.inv_std[0, 0], torch.ones(10))


def test_behaviour_terms_apply_to_the_fixed_dataset_only(tmp_path, make_dataset):
    from rc_offline.transfer.rundir import RunDirectory

    source = make_dataset("src", episodes=2, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm1", task="manhattan",
                            source_online=True, source_envs=2, relabel_fraction=0.5,
                            relabel_mode="goal", awbc_beta=0.05, **TINY)
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "r"), progress=False)
    assert run.agent.config.awbc_beta == 0.05 and run.agent.config.bc_weight > 0
    fixed = run.source.fixed_size
    online = {k: getattr(run.source, k)[:fixed].clone() for k in
              ("obs", "action", "reward", "next_obs", "done")}
    run.source.reserve(fixed)
    run.source.append(**online)  # as many "online" rows as fixed ones
    torch.manual_seed(0)
    run.generator.manual_seed(0)
    batch, _ = run._source_batch(400)
    run.generator.manual_seed(0)
    idx = run.source.indices(400, run.generator)
    is_fixed = (idx < fixed).float()
    assert 0 < is_fixed.sum() < 400
    relabelled = torch.arange(400) < 200
    assert torch.equal(batch["bc_mask"], is_fixed * (~relabelled).float())
    assert torch.equal(batch["awbc_mask"], is_fixed * relabelled.float())


def test_rotate_relabelling_keeps_bc_and_alpha_scales_delta_r_dynamics(tmp_path, make_dataset):
    import math

    from rc_offline.cards import load_task
    from rc_offline.envs.tasks import task_reward
    from rc_offline.transfer.rundir import RunDirectory

    source = make_dataset("src", episodes=2, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm2", task="manhattan",
                            relabel_mode="rotate", dynamics_temperature=True,
                            **{**TINY, "classifier_warmup": 0})
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "r"), progress=False)
    assert run.agent.config.init_alpha == config.init_alpha
    assert run.classifiers.warmed_up and run.agent.config.awbc_beta == 0.0
    run.agent.log_alpha.data.fill_(math.log(0.3))

    def batch():
        run.generator.manual_seed(0)
        return run._source_batch(200)[0]

    scaled = batch()
    k = round(200 * config.relabel_fraction)
    goals = scaled["obs"][:k, 4:6]
    assert (goals[:, 0] <= 1e-6).all(), "rotated goals must lie in manhattan's region (x < 0)"
    radius = goals.norm(dim=1)
    assert ((radius > 0.06 - 1e-6) & (radius < 0.19 + 1e-6)).all()
    assert torch.equal(scaled["bc_mask"], torch.ones(200))  # the actions stay right for the goal
    r_tgt = task_reward(load_task("manhattan"), scaled["obs"], scaled["action"],
                        scaled["next_obs"])
    delta = run.classifiers.delta_r_dynamics(scaled["obs"], scaled["action"], scaled["next_obs"])
    delta = delta - delta.mean()
    torch.testing.assert_close(scaled["reward"], r_tgt + 0.3 * delta, atol=1e-5, rtol=0)
    run.config.dynamics_temperature = False
    torch.testing.assert_close(batch()["reward"], r_tgt + delta, atol=1e-5, rtol=0)


def test_invariant_classifier_features_leave_out_the_base_angle(tmp_path, make_dataset):
    from rc_offline.transfer.rundir import RunDirectory

    source = make_dataset("src", episodes=2, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm2", task="euclid",
                            classifier_features="invariant", **TINY)
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "r"), progress=False)
    assert run.classifiers.features.tolist() == [1, 3, 6, 7]  # cos q1, sin q1, qd0, qd1
