"""Pretrained learners: ``rc-offline pretrain`` on a tiny real dataset, the learner folder
(model.safetensors, config.json, README.md), resume equal to uninterrupted, transfers that
start from it (reacher and locomotion), one-line refusals, the hub's offline paths, and the
do-no-harm selection between the starting policy and the final one."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import torch
from conftest import interrupted_after, interrupted_and_whole
from safetensors.torch import load_file

from rc_offline.learners.folder import (
    dataset_fingerprint,
    is_learner,
    load_agent,
    read_learner,
)
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import run_transfer
from rc_offline.transfer.pretrain import PretrainSpec, pretrain, resume_pretrain

torch.set_num_threads(1)

TINY_PRETRAIN = PretrainSpec(updates=60, batch_size=32, eval_every=30, eval_episodes=2,
                             score_episodes=3, checkpoint_every=20)
TINY_TRANSFER = dict(updates=40, budget=60, batch_size=32, eval_every=20, eval_episodes=4,
                     checkpoint_every=20, start_updates=10, classifier_warmup=5)


@pytest.fixture(scope="module")
def reacher_learner(tmp_path_factory):
    """A 6-episode arm1/euclid dataset and a learner pretrained on it (60 updates)."""
    from conftest import random_transitions

    from rc_offline.data.lerobot_io import write_dataset

    root = tmp_path_factory.mktemp("learners")
    data = write_dataset(random_transitions(6, seed=1), root / "arm1-euclid-random")
    learner = pretrain(str(data), root / "learners" / "arm1", TINY_PRETRAIN, progress=False)
    return data, learner


def test_pretrain_writes_a_learner_folder_a_user_can_share(reacher_learner):
    data, learner = reacher_learner
    assert sorted(p.name for p in learner.iterdir()) == ["README.md", "config.json",
                                                         "model.safetensors", "training"]
    assert is_learner(learner) and not learner.with_name("arm1.training.partial").exists()
    config = json.loads((learner / "config.json").read_text())
    assert config["updates"] == 60 and config["algorithm"] == "sac+bc"
    assert config["dataset"]["fingerprint"] == dataset_fingerprint(data)
    assert config["dataset"]["frames"] == 300 and config["dataset"]["robot"] == "arm1"
    assert config["layout"]["observation_names"][:2] == ["cos_q0", "cos_q1"]
    assert config["layout"]["action_names"] == ["torque0", "torque1"]
    score = config["scores"]["arm1/euclid"]
    assert score["episodes"] == 3 and isinstance(score["score"], float)
    tensors = load_file(str(learner / "model.safetensors"))
    for name in ("actor.head.weight", "critic.net.weights.0", "critic_target.net.weights.0",
                 "log_alpha", "actor.scaler.mean", "critic.scaler.inv_std"):
        assert name in tensors
    assert not any(k.startswith("optim.") for k in tensors)
    # the statistics are the data's, not the identity
    assert not torch.equal(tensors["actor.scaler.mean"], torch.zeros(10))
    card = (learner / "README.md").read_text()
    assert "arm1-euclid-random" in card and f"{score['score']:.1f}" in card
    assert "rc-offline transfer --init" in card
    metrics = pd.read_csv(learner / "training" / "metrics.csv")
    assert list(metrics["updates"]) == [0, 30, 60] and (metrics["target_steps"] == 0).all()


def test_the_learner_acts_as_the_pretraining_run_ended(reacher_learner):
    _, learner = reacher_learner
    tensors = load_file(str(learner / "training" / "checkpoint.safetensors"))
    agent = load_agent(read_learner(learner))
    assert torch.equal(agent.actor.net.weights[0][0],
                       tensors["agent.actor.trunk.0.weight"].T)


def test_pretrain_resumed_after_an_interruption_equals_uninterrupted(tmp_path, reacher_learner,
                                                                    monkeypatch):
    data, learner = reacher_learner
    out = tmp_path / "again"
    with interrupted_after(monkeypatch, 40), pytest.raises(KeyboardInterrupt):
        pretrain(str(data), out, TINY_PRETRAIN, progress=False)
    assert not out.exists() and out.with_name("again.training.partial").exists()
    resume_pretrain(out, progress=False)
    ours, theirs = (load_file(str(p / "model.safetensors")) for p in (out, learner))
    assert ours.keys() == theirs.keys()
    assert all(torch.equal(ours[k], theirs[k]) for k in ours)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """A tiny finished SAC run on arm1/euclid (the 'policy that wrote the data')."""
    config = TransferConfig(baseline="target", robot="arm1", task="euclid",
                            **{**TINY_TRANSFER, "eval_episodes": 2})
    path, _ = run_transfer(config, 3, tmp_path_factory.mktemp("run") / "sac", progress=False,
                           video=False)
    return path


def test_a_learner_made_from_a_run_is_its_final_policy_with_no_update(
        tmp_path, reacher_learner, trained_run):
    """``pretrain --from-run``: the run's actor, critics, temperature and statistics in a
    learner folder that names the run, its checkpoint's hash and the dataset; it acts as
    the run's policy and a transfer starts from it like from any learner."""
    from rc_offline.learners.folder import file_sha256
    from rc_offline.transfer.rundir import load_policy

    data, _ = reacher_learner
    out = pretrain(str(data), tmp_path / "policy",
                   PretrainSpec(score_episodes=2, from_run=str(trained_run)), progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "config.json",
                                                     "model.safetensors"]
    config = read_learner(out).config
    assert config["run"] == {"path": str(trained_run), "world": "arm1/euclid",
                             "checkpoint_sha256": file_sha256(trained_run /
                                                              "checkpoint.safetensors")}
    assert config["updates"] == 40 and config["seed"] == 3
    assert config["dataset"]["fingerprint"] == dataset_fingerprint(data)
    assert "final policy of the trained run" in (out / "README.md").read_text()
    obs = torch.randn(5, read_learner(out).hparams["obs_dim"]).numpy()
    ours, theirs = load_agent(read_learner(out)), load_policy(trained_run)
    assert (ours.act(obs, deterministic=True) == theirs.act(obs, deterministic=True)).all()
    assert torch.equal(ours.critic.net.weights[0], theirs.critic.net.weights[0])
    run_config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                                init=str(out), select_steps=10, **TINY_TRANSFER)
    _, summary = run_transfer(run_config, 0, tmp_path / "from-policy", progress=False,
                              video=False)
    assert summary["init"]["learner"] == str(out) and summary["init"]["updates"] == 40


def test_a_learner_from_a_run_refuses_a_run_that_is_not_finished_or_does_not_fit(
        tmp_path, reacher_learner, trained_run, cli):
    import shutil

    data, _ = reacher_learner
    cli(["pretrain", "--source", data, "--from-run", tmp_path / "nowhere", "--out",
         tmp_path / "x"], "not a finished run", "summary.json")
    cheetah = tmp_path / "cheetah-run"
    shutil.copytree(trained_run, cheetah)
    text = (cheetah / "config.yaml").read_text()
    (cheetah / "config.yaml").write_text(text.replace("robot: arm1", "robot: halfcheetah-v5")
                                         .replace("task: euclid", "task: halfcheetah-forward"))
    cli(["pretrain", "--source", data, "--from-run", cheetah, "--out", tmp_path / "x"],
        "does not fit the layout", "halfcheetah-v5/halfcheetah-forward")


def test_a_transfer_from_a_learner_starts_where_it_ended(tmp_path, reacher_learner):
    """--init loads actor, critics and statistics: the update-0 evaluation is the learner's
    own, no update is spent before the first target step, and the summary names it."""
    from rc_offline.envs.evaluation import ActorPolicy, evaluate

    data, learner = reacher_learner
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(learner), **TINY_TRANSFER)
    path, summary = run_transfer(config, 0, tmp_path / "run", progress=False, video=False)
    metrics = pd.read_csv(path / "metrics.csv")
    alone = evaluate(ActorPolicy(load_agent(read_learner(learner)).act), "arm2", "manhattan", 4)
    assert metrics["eval_return"].iloc[0] == pytest.approx(alone.mean_return, abs=1e-9)
    assert metrics["target_steps"].iloc[1] > 0  # steps from update 0 (no start_updates)
    assert summary["init"]["learner"] == str(learner)
    assert summary["init"]["dataset_fingerprint"] == dataset_fingerprint(data)
    assert summary["target_steps_used"] == 60


def test_a_locomotion_transfer_starts_from_a_learner(tmp_path):
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions("halfcheetah-v5", "halfcheetah-forward", "random", episodes=2,
                            seed=0, episode_steps=100)
    data = write_dataset(t, tmp_path / "halfcheetah-random")
    spec = PretrainSpec(updates=20, batch_size=32, eval_every=20, eval_episodes=1,
                        score_episodes=1, checkpoint_every=20)
    learner = pretrain(str(data), tmp_path / "cheetah", spec, progress=False)
    config = TransferConfig(source=[str(data)], robot="halfcheetah-gravity-0.5",
                            task="halfcheetah-forward", init=str(learner), select_steps=10,
                            **{**TINY_TRANSFER, "eval_episodes": 1})
    _, summary = run_transfer(config, 0, tmp_path / "run", progress=False, video=False)
    assert summary["init"]["source_world"] == "halfcheetah-v5/halfcheetah-forward"
    assert summary["selection"]["steps_used"] == 20 and summary["target_steps_used"] == 60


def test_the_final_policy_is_the_better_candidate_of_start_and_end(tmp_path, reacher_learner):
    """Do no harm: the final actor is the starting one where the start returned more over
    the same initial states, else the trained one; the candidates' steps are budgeted."""
    from rc_offline.transfer.rundir import RunDirectory
    from rc_offline.transfer.single import TransferRun

    data, learner = reacher_learner
    start_actor = {k: v for k, v in load_file(str(learner / "model.safetensors")).items()
                   if k.startswith("actor.")}
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(learner), select_steps=20, **TINY_TRANSFER)
    chosen = {}
    for case, start_return in (("initial", float("inf")), ("final", float("-inf"))):
        run = TransferRun(config, 0, RunDirectory.create(tmp_path / case), progress=False)
        run.step()  # the start's candidate episodes run before its first update
        assert run.selection.steps_used == 20 and run.target_buffer.size >= 20
        first_states = run.target_buffer.obs[:20:20 // run.selection.episodes].clone()
        # as if the start had returned that on each of its episodes
        run.selection.initial_returns = [start_return] * len(run.selection.initial_returns)
        while run.updates < config.updates:
            run.step()
        assert run.selection.steps_used == 40 and run.target.used == config.budget
        # the final candidate's episodes began from the start's initial states
        tail = run.target_buffer.obs[run.target_buffer.size - 20:run.target_buffer.size]
        assert torch.equal(tail[::20 // run.selection.episodes], first_states)
        actor = {k: v for k, v in run.agent.state_dict().items() if k.startswith("actor.")}
        chosen[case] = (run.selection.chosen,
                        all(torch.equal(actor[k], start_actor[k]) for k in start_actor))
    assert chosen == {"initial": ("initial", True), "final": ("final", False)}


def test_the_run_starts_from_the_starting_candidate_that_returned_most(tmp_path,
                                                                      reacher_learner):
    """--start-candidates: each learner runs the same selection episodes before the first
    update, the run starts from the best one (all of it: actor, critics, statistics), and
    that start is the final policy's rival; every candidate's steps are budgeted."""
    from rc_offline.transfer.rundir import RunDirectory
    from rc_offline.transfer.single import TransferRun

    data, learner = reacher_learner
    other = pretrain(str(data), tmp_path / "other", TINY_PRETRAIN, seed=1, progress=False)
    theirs = load_file(str(other / "model.safetensors"))
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(learner), start_candidates=[str(other)], select_steps=20,
                            **{**TINY_TRANSFER, "budget": 100})
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "chosen"), progress=False)
    returns = iter([1.0, 2.0])  # the second candidate returns more
    real = run._run_candidate
    run._run_candidate = lambda: (real(), [next(returns)])[1]
    run._choose_start()
    assert run.selection.start_returns == [1.0, 2.0] and run.selection.start == 1
    assert run.selection.initial_return == 2.0 and run.selection.steps_used == 40
    state = run.agent.state_dict()
    for key in ("actor.trunk.0.weight", "critic.net.weights.0", "actor.scaler.mean",
                "log_alpha"):
        assert torch.equal(state[key], theirs[key]), key
    assert all(torch.equal(run.init_state[k], theirs[k]) for k in run.init_state)
    # a whole run: three candidates of 20 steps, the rest of the budget learned from
    run_dir, summary = run_transfer(config, 0, tmp_path / "whole", progress=False, video=False)
    chosen = summary["selection"]
    assert chosen["steps_used"] == 60 and summary["target_steps_used"] == 100
    assert len(chosen["start_returns"]) == 2
    assert chosen["start_learners"] == [str(learner), str(other)]
    assert chosen["start_learner"] == chosen["start_learners"][chosen["start"]]


def test_a_run_with_start_candidates_resumes_to_the_uninterrupted_run(tmp_path, reacher_learner,
                                                                      monkeypatch):
    data, learner = reacher_learner
    other = pretrain(str(data), tmp_path / "other", TINY_PRETRAIN, seed=1, progress=False)
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(learner), start_candidates=[str(other)], select_steps=20,
                            **{**TINY_TRANSFER, "budget": 100})
    from rc_offline.transfer.selection import PolicySelection

    choose = PolicySelection.choose_start

    def choose_the_candidate(self, returns):
        """Start from the candidate and keep it at the end, whatever they return: the resumed
        run must know which start the final policy lost to."""
        choose(self, returns)
        self.start, self.initial_returns = 1, [float("inf")]
        return 1

    monkeypatch.setattr(PolicySelection, "choose_start", choose_the_candidate)
    again, whole, ours, theirs = interrupted_and_whole(config, tmp_path, monkeypatch)
    assert whole["selection"]["start_learner"] == str(other)
    assert again["selection"] == whole["selection"]
    assert again["final_return"] == whole["final_return"]
    assert all(torch.equal(ours[k], theirs[k]) for k in theirs if k.startswith("agent.actor"))
    turned_down = [k for k in theirs if k.startswith("discarded.actor.")]
    assert turned_down and all(torch.equal(ours[k], theirs[k]) for k in turned_down)
    start = load_file(str(other / "model.safetensors"))
    assert all(torch.equal(ours[f"agent.{k}"], v) for k, v in start.items()
               if k.startswith("actor."))  # the candidate's actor, kept


def test_start_candidates_need_selection_and_the_same_shape(tmp_path, reacher_learner, cli):
    data, learner = reacher_learner
    cli(["transfer", "--init", learner, "--source", data, "--start-candidates", learner,
         "--updates", "10"], "start_candidates", "--select-steps")
    cli(["transfer", "--init", learner, "--source", data, "--budget", "100",
         "--select-steps", "40", "--start-candidates", learner, "--updates", "10"],
        "3 candidates of 40 steps", "budget of 100")
    import shutil

    wide = tmp_path / "wide"  # a learner of another shape (its config says so)
    shutil.copytree(learner, wide)
    config = json.loads((wide / "config.json").read_text())
    config["learner"]["config"]["hidden_sizes"] = [32, 32]
    (wide / "config.json").write_text(json.dumps(config))
    cli(["transfer", "--init", learner, "--source", data, "--budget", "100",
         "--select-steps", "10", "--start-candidates", wide, "--updates", "10"],
        "network shape of --init")


def test_a_learner_that_does_not_fit_the_target_is_refused_in_one_line(reacher_learner, cli):
    _, learner = reacher_learner
    cli(["transfer", "--init", learner, "--baseline", "target", "--robot", "hopper-v5",
         "--task", "hopper-forward", "--budget", "100", "--updates", "10"],
        "does not fit hopper-v5/hopper-forward", "11")
    cli(["evaluate", learner, "--robot", "hopper-v5", "--task", "hopper-forward"],
        "does not fit")


def test_a_damaged_learner_is_refused_in_one_line(tmp_path, reacher_learner, cli):
    import shutil

    _, learner = reacher_learner
    broken = tmp_path / "broken"
    shutil.copytree(learner, broken)
    model = broken / "model.safetensors"
    raw = bytearray(model.read_bytes())
    raw[-5] ^= 0xFF  # one flipped bit in a weight: the hash tells
    model.write_bytes(bytes(raw))
    cli(["evaluate", broken], "model.safetensors", "SHA-256", "damaged")
    (broken / "config.json").write_text("{not json")
    cli(["transfer", "--init", broken, "--updates", "10"], "config.json", "not valid JSON")
    cli(["transfer", "--init", tmp_path / "missing", "--updates", "10"], "no such learner")


def test_a_dataset_given_as_a_learner_is_refused_in_one_line(reacher_learner, cli):
    data, _ = reacher_learner
    cli(["transfer", "--init", data, "--source", data, "--updates", "10"],
        "a dataset, not a learner", "rc-offline pretrain")


def test_selection_needs_a_start_and_a_budget_left_to_learn(reacher_learner, cli):
    data, learner = reacher_learner
    cli(["transfer", "--source", data, "--select-steps", "10", "--updates", "10"], "--init")
    cli(["transfer", "--init", learner, "--source", data, "--budget", "100",
         "--select-steps", "50", "--updates", "10"], "select_steps", "budget of 100")


def test_learners_go_to_the_hub_as_model_repos_offline_paths(reacher_learner, capsys, cli):
    from rc_offline.cli import main

    _, learner = reacher_learner
    assert main(["push", str(learner), "--repo-id", "someone/arm1", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "https://huggingface.co/someone/arm1" in out and "model.safetensors" in out
    assert "training/checkpoint.safetensors" not in out  # the resume state stays home
    cli(["pull", "someone/arm1", "--learner"], "HF_HUB_OFFLINE")
    cli(["transfer", "--init", "someone/arm1", "--updates", "10"], "no local learner",
        "rc-offline pull someone/arm1 --learner")


def test_pretrain_refuses_bad_input_in_one_line(reacher_learner, cli):
    data, learner = reacher_learner
    cli(["pretrain"], "--source", "--resume")
    cli(["pretrain", "--source", "nowhere"], "nowhere", "no such dataset")
    cli(["pretrain", "--source", data, "--out", learner], "already exists", "--overwrite")
    cli(["pretrain", "--resume", "learners/none"], "no pretraining to resume")
    cli(["pretrain", "--source", data, "--updates", "0"], "--updates 0")


def test_the_actor_the_rule_turned_down_stays_in_the_run(tmp_path, reacher_learner, monkeypatch):
    """Where the start wins, the learned final actor is kept beside it (``discarded.``), so
    what the rule bought can be measured; where the final wins there is none to load."""
    from rc_offline.errors import RcOfflineError
    from rc_offline.transfer.rundir import load_policy
    from rc_offline.transfer.selection import PolicySelection

    data, learner = reacher_learner
    start = load_file(str(learner / "model.safetensors"))
    config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                            init=str(learner), select_steps=20, **TINY_TRANSFER)
    choose = PolicySelection.choose_start
    runs = {}
    for case, start_return in (("initial", float("inf")), ("final", float("-inf"))):
        def the_start_returns(self, returns, start_return=start_return):
            choose(self, returns)
            self.initial_returns = [start_return]  # as if the start had returned that
            return self.start

        monkeypatch.setattr(PolicySelection, "choose_start", the_start_returns)
        runs[case], summary = run_transfer(config, 0, tmp_path / case, progress=False,
                                           video=False)
        assert summary["selection"]["chosen"] == case
    head = "actor.head.weight"
    assert torch.equal(load_policy(runs["initial"]).state_dict()[head], start[head])
    learned = load_policy(runs["initial"], discarded=True).state_dict()[head]
    assert not torch.equal(learned, start[head])
    # the same run to its last update, whichever actor it then kept
    assert torch.equal(learned, load_policy(runs["final"]).state_dict()[head])
    with pytest.raises(RcOfflineError, match="no discarded policy"):
        load_policy(runs["final"], discarded=True)


def test_a_robot_that_falls_early_runs_more_selection_episodes():
    """The selection spends its steps: episodes follow each other from the fixed initial
    states until ``steps`` are used, an episode cut by the limit is not counted, and two
    candidates are compared over the episodes both completed."""
    import numpy as np

    from rc_offline.cards import load_robot, load_task
    from rc_offline.transfer.budget import TargetWorld
    from rc_offline.transfer.selection import PolicySelection

    world = TargetWorld(load_robot("hopper-gravity-0.5"), load_task("hopper-forward"),
                        target_budget=1000, seed=0)
    selection = PolicySelection(300, 1000, seed=0)
    rows = []
    returns = selection.run(lambda obs: np.ones(3, dtype=np.float32), world,
                            lambda *row: rows.append(row))
    assert selection.steps_used == len(rows) == 300 == world.used
    ends = [i for i, row in enumerate(rows) if row[4]]  # terminations: the hopper fell
    assert len(returns) == len(ends) >= 2  # not the one 300-step episode it was given
    assert abs(returns[0] - sum(row[2] for row in rows[:ends[0] + 1])) < 1e-6
    assert rows[-1][5] and not rows[-1][4]  # the cut episode bootstraps and is not counted
    selection.choose_start([returns])
    # over the one episode both completed the two tie, and a tie keeps the final policy
    assert selection.choose_final(returns[:1]) == "final"
    worse = returns[:1] + [r - 1.0 for r in returns[1:]]
    assert selection.choose_final(worse) == "initial"
    assert selection.final_return == pytest.approx(
        selection.initial_return - (len(returns) - 1) / len(returns))


def test_with_a_margin_the_start_must_win_by_more_than_the_episodes_spread():
    """select_margin: the start is kept only where its mean beats the final one's by more
    than that many standard errors of the paired differences; one common episode, which has
    no spread, and margin 0 are the plain comparison of means."""
    from rc_offline.transfer.selection import PolicySelection, difference_se, start_wins

    start = [100.0, 200.0, 300.0, 400.0]
    steady = [90.0, 189.0, 291.0, 390.0]  # 10 +- 1 below on every episode
    noisy = [150.0, 120.0, 340.0, 350.0]  # 10 below on average, +-50 apart
    assert difference_se(start, steady) == pytest.approx(0.4082, abs=1e-4)
    assert difference_se(start, noisy) == pytest.approx(32.4, abs=0.1)
    assert difference_se(start[:1], noisy[:1]) is None
    assert start_wins(start, steady, 1.0) and start_wins(start, noisy, 0.0)
    assert not start_wins(start, noisy, 1.0)
    assert start_wins(start[:1], steady[:1], 1.0) and not start_wins(steady[:1], start[:1], 1.0)
    assert start_wins([5.0, 6.0], [4.0, 5.0], 3.0)  # no spread: any win is beyond it
    assert not start_wins(start, start, 0.0) and not start_wins(start, start, 1.0)  # a tie
    for margin, chosen in ((0.0, "initial"), (1.0, "final")):
        selection = PolicySelection(400, 100, seed=0, margin=margin)
        selection.choose_start([start])
        assert selection.choose_final(noisy) == chosen
        summary = selection.summary()
        assert summary["margin"] == margin and summary["difference_se"] == pytest.approx(32.4,
                                                                                         abs=0.1)


def test_a_runs_margin_decides_between_its_start_and_its_final_policy(
        tmp_path, reacher_learner, monkeypatch):
    """A run's select_margin reaches its selection, and the actor it ends with follows: a
    start that led by 10 on average with a standard error of 40 is kept under margin 0 and
    turned down under margin 1."""
    from rc_offline.transfer.rundir import load_policy
    from rc_offline.transfer.selection import PolicySelection

    data, learner = reacher_learner
    start = load_file(str(learner / "model.safetensors"))
    choose_start, choose_final = PolicySelection.choose_start, PolicySelection.choose_final

    def the_start_returned(self, returns):
        choose_start(self, returns)
        self.initial_returns = [50.0, -30.0]  # as if the start had returned these
        return self.start

    monkeypatch.setattr(PolicySelection, "choose_start", the_start_returned)
    monkeypatch.setattr(PolicySelection, "choose_final",
                        lambda self, returns: choose_final(self, [0.0, 0.0]))
    kept_start = {}
    for margin in (0.0, 1.0):
        config = TransferConfig(source=[str(data)], robot="arm2", task="manhattan",
                                init=str(learner), select_steps=20, select_margin=margin,
                                **TINY_TRANSFER)
        run, summary = run_transfer(config, 0, tmp_path / f"m{margin}", progress=False,
                                    video=False)
        assert summary["selection"]["margin"] == margin
        assert summary["selection"]["difference_se"] == pytest.approx(40.0)
        assert f"select_margin: {margin}" in (run / "config.yaml").read_text()
        head = load_policy(run).state_dict()["actor.head.weight"]
        kept_start[margin] = (summary["selection"]["chosen"], torch.equal(head,
                                                                          start["actor.head.weight"]))
    assert kept_start == {0.0: ("initial", True), 1.0: ("final", False)}


def test_layer_norm_normalises_each_hidden_layer_of_the_critics():
    """With LayerNorm a hidden layer's scale does not reach the output: multiplying the first
    layer's weights and bias by 3 leaves Q unchanged, where the plain MLP's Q moves."""
    from rc_offline.agents.sac import EnsembleMLP

    torch.manual_seed(0)
    x = torch.randn(8, 5)
    for layer_norm, unchanged in ((True, True), (False, False)):
        net = EnsembleMLP(5, (16, 16), 1, members=2, layer_norm=layer_norm)
        for k in range(2):
            net.init_linear(k)
        before = net(x)
        with torch.no_grad():
            net.weights[0].mul_(3.0)
            net.biases[0].mul_(3.0)
        assert torch.allclose(net(x), before, atol=1e-5) is unchanged


def test_a_learner_with_layer_norm_critics_keeps_them_in_its_transfers(tmp_path, capsys):
    """``pretrain --critic-layer-norm`` records the switch in config.json and the model card;
    the learner loads with LayerNorm critics, and a transfer from it keeps them whatever the
    transfer's own setting."""
    from conftest import random_transitions

    from rc_offline.cli import main
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.transfer.rundir import load_policy

    data = write_dataset(random_transitions(4, seed=2), tmp_path / "arm1-euclid-random")
    out = tmp_path / "ln"
    assert main(["pretrain", "--source", str(data), "--out", str(out), "--updates", "20",
                 "--batch-size", "32", "--eval-every", "20", "--eval-episodes", "1",
                 "--score-episodes", "1", "--checkpoint-every", "20", "--critic-layer-norm",
                 "--quiet"]) == 0
    capsys.readouterr()
    config = json.loads((out / "config.json").read_text())
    assert config["learner"]["config"]["critic_layer_norm"] is True
    assert config["pretrain"]["critic_layer_norm"] is True
    assert "with LayerNorm" in (out / "README.md").read_text()
    agent = load_agent(read_learner(out))
    assert agent.critic.net.layer_norm and agent.critic_target.net.layer_norm
    assert not agent.actor.net.layer_norm
    transfer = TransferConfig(source=[str(data)], robot="arm1", task="euclid", init=str(out),
                              **TINY_TRANSFER)
    assert not transfer.critic_layer_norm
    path, _ = run_transfer(transfer, 0, tmp_path / "run", progress=False, video=False)
    assert load_policy(path).critic.net.layer_norm
