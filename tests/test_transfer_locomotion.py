"""Transfer on Gymnasium's locomotion robots: the run loop sized from the world, termination
kept apart from truncation, rewards of another task recomputed from recorded signals, scores
on ODRL's scale. Real MuJoCo worlds, real LeRobot datasets, tiny sizes."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch
from safetensors.torch import load_file

from rc_offline.cards import load_task
from rc_offline.envs.evaluation import references
from rc_offline.envs.family import target_reward
from rc_offline.envs.layout import layout_of
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import run_transfer
from rc_offline.transfer.rundir import load_policy
from rc_offline.transfer.single import TransferRun

torch.set_num_threads(1)

TINY = dict(updates=40, budget=30, batch_size=32, eval_every=20, eval_episodes=2,
            checkpoint_every=20, start_updates=5, classifier_warmup=5)


@pytest.fixture(scope="module")
def cheetah_source(tmp_path_factory):
    """Two short random HalfCheetah-v5 episodes as a LeRobot dataset."""
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions("halfcheetah-v5", "halfcheetah-forward", "random", episodes=2,
                            seed=0, episode_steps=100)
    return write_dataset(t, tmp_path_factory.mktemp("loco") / "halfcheetah-random")


def test_halfcheetah_transfer_with_both_gaps_runs_end_to_end(tmp_path, cheetah_source):
    """Gravity 0.5 and running backward: classifiers, Δr_task from the recorded signals,
    a 17-number observation and 6 actions throughout."""
    config = TransferConfig(source=[str(cheetah_source)], robot="halfcheetah-gravity-0.5",
                            task="halfcheetah-backward", **TINY)
    path, summary = run_transfer(config, 0, tmp_path / "run", progress=False, video=False)
    assert summary["target_steps_used"] == 30 == summary["target_budget"]
    assert summary["compensation"]["dynamics"] and summary["compensation"]["task"]
    metrics = pd.read_csv(path / "metrics.csv")
    assert list(metrics["updates"]) == [0, 20, 40]
    assert metrics["eval_return"].notna().all() and metrics["eval_success"].isna().all()
    tensors = load_file(str(path / "checkpoint.safetensors"))
    assert tensors["target_buffer.obs"].shape == (30, 17)
    assert tensors["target_buffer.signals"].shape == (30, 6)
    agent = load_policy(path)
    assert (agent.obs_dim, agent.act_dim) == (17, 6)
    # the feasibility diagnostics replay source transitions in the target world
    diag = summary["dynamics_diagnostics"]
    assert (path / "diagnostics.json").exists() and 0.0 <= diag["feasible_fraction"] <= 1.0
    assert 0.0 <= diag["called_feasible_fraction"] <= 1.0
    assert metrics["dyn_rank_corr"].iloc[1:].notna().any()
    assert agent.act(np.zeros(17), deterministic=True).shape == (6,)


@pytest.mark.parametrize("task, cloned", [("halfcheetah-backward", False),
                                           ("halfcheetah-forward", True)])
def test_source_actions_are_cloned_only_for_the_task_they_were_taken_for(tmp_path,
                                                                         cheetah_source,
                                                                         task, cloned):
    """Running backward from data of running forward: no source action fits the target task,
    so the source rows get advantage-weighted BC (off at awbc_beta 0), not BC; under a
    dynamics gap alone the recorded actions are the task's and BC stays."""
    from rc_offline.transfer.rundir import RunDirectory

    config = TransferConfig(source=[str(cheetah_source)], robot="halfcheetah-gravity-0.5",
                            task=task, awbc_beta=0.05, **TINY)
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "r"), progress=False)
    assert run.source_actions_for_other_task == (not cloned)
    assert run.agent.config.awbc_beta == (0.0 if cloned else 0.05)
    batch, _ = run._source_batch(64)
    ones = torch.ones(64)
    assert torch.equal(batch["bc_mask"], ones if cloned else torch.zeros(64))
    assert torch.equal(batch["awbc_mask"], torch.zeros(64) if cloned else ones)


def test_a_locomotion_policy_video_tracks_the_robot(tmp_path):
    """Real headless rendering (EGL): the first evaluation episode, 300 steps of it."""
    from rc_offline.agents.sac import SAC
    from rc_offline.data.video import read_mp4
    from rc_offline.envs.evaluation import ActorPolicy
    from rc_offline.transfer.rundir import write_policy_video

    torch.manual_seed(0)
    agent = SAC(17, 6)
    video = write_policy_video(tmp_path, ActorPolicy(agent.act), "halfcheetah-v5",
                               "halfcheetah-forward", size=64)
    frames = read_mp4(tmp_path / video["video"])
    assert frames.shape == (301, 64, 64, 3)  # the start and 300 steps: a cheetah never falls
    assert frames[0].std() > 10  # a scene, not a blank frame


def test_source_rewards_of_another_task_come_from_the_recorded_signals(cheetah_source):
    from rc_offline.data.buffer import load_dataset

    buffer = load_dataset(cheetah_source)
    forward, backward = load_task("halfcheetah-forward"), load_task("halfcheetah-backward")
    args = (buffer.observation, buffer.action, buffer.next_observation, buffer.signals)
    recomputed = target_reward(forward, *args)
    assert torch.allclose(recomputed, buffer.reward, atol=1e-5)  # float32 storage of each term
    ctrl = 2 * forward.ctrl_cost_weight * buffer.action.square().sum(-1)
    assert torch.allclose(target_reward(backward, *args), -recomputed - ctrl, atol=1e-5)


def test_hopper_target_steps_keep_termination_apart_from_truncation(tmp_path):
    """A falling hopper terminates; the learner sees done only there, and the buffer
    records which episode ends were the time limit instead."""
    config = TransferConfig(robot="hopper-v5", task="hopper-forward", baseline="target",
                            **{**TINY, "budget": 200, "updates": 40})
    run = TransferRun(config, 0, _rundir(tmp_path), progress=False)
    for _ in range(config.updates):
        run.step()
    tb = run.target_buffer
    done, truncated = tb.done[: tb.size], tb.truncated[: tb.size]
    assert tb.size == 200 and done.sum() >= 1  # random hopping falls within 200 steps
    assert not (done.bool() & truncated.bool()).any()
    healthy = tb.signals[: tb.size, layout_of(run.robot).signal_names.index("healthy")]
    assert torch.equal(done.bool(), healthy == 0)  # Hopper-v5 terminates when unhealthy


def test_scores_read_on_odrls_scale_where_the_world_is_an_odrl_task():
    refs = references("halfcheetah-gravity-0.5", "halfcheetah-forward", 2)
    assert (refs.floor, refs.expert) == (-280.178953, 9509.15)
    assert "ODRL halfcheetah-gravity-0.5" in refs.reference
    assert math.isfinite(refs.random) and refs.random < 0  # measured on our v5 world
    none = references("halfcheetah-v5", "halfcheetah-backward", 2)
    assert math.isnan(none.expert) and math.isnan(none.score(0.0))


def test_a_source_of_another_robot_family_is_refused_in_one_line(tmp_path, small_dataset, cli):
    line = cli(["transfer", "--source", small_dataset, "--robot", "halfcheetah-v5",
                "--task", "halfcheetah-forward", "--updates", "4", "--out", tmp_path / "r"],
               "observes 10 numbers", "halfcheetah-v5")
    assert "same observation" in line


def _rundir(tmp_path):
    from rc_offline.transfer.rundir import RunDirectory

    return RunDirectory.create(tmp_path / "hopper")


def test_a_source_policy_stops_at_its_score_and_its_training_is_a_dataset(tmp_path, capsys):
    """D4RL's recipe on our worlds: SAC stopped at a score ('medium'), its replay buffer
    exported with every episode end kept ('medium-replay'), and the policy collecting."""
    from rc_offline.cli import main
    from rc_offline.data.buffer import load_dataset

    run = tmp_path / "hopper"
    assert main(["transfer", "--no-video", "--baseline", "target", "--robot", "hopper-v5", "--task",
                 "hopper-forward", "--budget", "300", "--updates", "200", "--eval-every", "50",
                 "--eval-episodes", "2", "--stop-score", "-100", "--out", str(run),
                 "--quiet", "--no-video"]) == 0
    assert list(pd.read_csv(run / "metrics.csv")["updates"]) == [0, 50]  # the first score
    summary = pd.read_json(run / "summary.json", typ="series")
    assert summary["updates"] == 50 and summary["target_steps_used"] < 300
    assert main(["export-replay", str(run), "--out", str(tmp_path / "replay")]) == 0
    replay = load_dataset(tmp_path / "replay")
    assert len(replay) == summary["target_steps_used"]
    ends = replay.done | replay.truncated
    assert ends[-1] and int(ends.sum()) == replay.episode_index.unique().numel()
    healthy = replay.signals[:, layout_of(replay.robot).signal_names.index("healthy")]
    assert torch.equal(replay.done, healthy == 0)
    recomputed = target_reward(replay.task, replay.observation, replay.action,
                               replay.next_observation, replay.signals)
    assert torch.allclose(recomputed, replay.reward, atol=1e-5)
    capsys.readouterr()
    assert main(["collect", "--robot", "hopper-v5", "--task", "hopper-forward", "--policy",
                 f"run:{run}", "--episodes", "2", "--out", str(tmp_path / "medium")]) == 0
    assert load_dataset(tmp_path / "medium").sources[0].episodes == 2


def test_a_halfcheetah_dataset_written_by_lerobot_is_a_source_with_its_cards_named(
        tmp_path, cli):
    """Gymnasium HalfCheetah-v5 rollouts recorded with LeRobot's own writer: a source for
    the dynamics gap; a task gap needs reward signals it lacks, refused in one line."""
    from test_data_locomotion import record_halfcheetah

    from rc_offline.cli import main

    root = tmp_path / "recorded"
    record_halfcheetah(root, [30, 30])
    flags = ["transfer", "--source", root, "--source-robot", "halfcheetah-v5", "--source-task",
             "halfcheetah-forward", "--robot", "halfcheetah-gravity-0.5", "--updates", "20",
             "--budget", "20", "--eval-every", "20", "--eval-episodes", "1", "--batch-size",
             "16", "--start-updates", "2", "--classifier-warmup", "5", "--no-video", "--quiet"]
    assert main([str(f) for f in [*flags, "--task", "halfcheetah-forward", "--out",
                                  tmp_path / "run"]]) == 0
    summary = pd.read_json(tmp_path / "run" / "summary.json", typ="series")
    assert summary["source_world"] == "halfcheetah-v5/halfcheetah-forward"
    cli([*flags, "--task", "halfcheetah-backward", "--out", tmp_path / "run2"],
        "no reward signals", "--target-reward-model")


def test_algorithms_2_and_3_refuse_a_locomotion_world_in_one_line(tmp_path, cli):
    cli(["transfer", "--algorithm", "cotrain", "--robot", "hopper-v5", "--task",
         "hopper-forward", "--source", tmp_path / "none", "--out", tmp_path / "r"],
        "--algorithm cotrain", "hopper-v5")


def test_locomotion_transitions_replay_from_their_observations(cheetah_source):
    """Replayed in its own world a recorded HalfCheetah step comes out as recorded; under
    half gravity none does. Hopper's clipped velocities are the only inexact replays."""
    from rc_offline.cards import load_robot
    from rc_offline.compensation.diagnostics import FEASIBLE_GAP, feasibility_gap
    from rc_offline.data.buffer import load_dataset
    from rc_offline.envs.rollout import rollout_transitions

    b = load_dataset(cheetah_source)
    args = [x.numpy() for x in (b.observation, b.action, b.next_observation)]
    assert feasibility_gap(load_robot("halfcheetah-v5"), *args).max() < 1e-4  # float32 data
    assert (feasibility_gap(load_robot("halfcheetah-gravity-0.5"), *args)
            >= FEASIBLE_GAP).mean() > 0.5
    t = rollout_transitions("hopper-v5", "hopper-forward", "random", episodes=3, seed=0)
    gap = feasibility_gap(load_robot("hopper-v5"), t.observation, t.action,
                          t.next_observation)
    clipped = (np.abs(t.observation[:, 5:]) >= 10.0 - 1e-6).any(1)
    assert gap[~clipped].max() < 1e-4


def test_the_locomotion_source_simulator_steps_online(tmp_path, cheetah_source):
    """DARC's setting on HalfCheetah: the free source world stepped with the current
    policy, its steps (signals included) in the source buffer and logged as a dataset."""
    from rc_offline.data.buffer import load_dataset

    config = TransferConfig(source=[str(cheetah_source)], robot="halfcheetah-gravity-0.5",
                            task="halfcheetah-backward", source_online=True, source_envs=2,
                            **{**TINY, "updates": 60})
    run = TransferRun(config, 0, _rundir(tmp_path), progress=False)
    fixed = run.source.fixed_size
    for _ in range(config.updates):
        run.step()
    online = run.source.size - fixed
    assert online == config.updates == run.online.steps  # one source step per update
    assert run.source.signals[fixed: run.source.size].abs().sum() > 0  # recorded, not zeros
    run.online.worlds.episode_steps = 20  # end the running episodes, as a time limit would
    run.source.reserve(40)
    for _ in range(20):
        run.online.step(lambda obs: np.zeros((len(obs), 6), np.float32))
    run._log_online_rollouts()  # as the run's end does
    path = run.rundir.path / "source_rollouts"
    logged = load_dataset(path)
    assert len(logged.observation) > 0 and logged.signals.shape[1] == 6
