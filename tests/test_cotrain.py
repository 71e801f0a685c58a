"""Algorithm 2 (co-training): budget, pi_target = pi_source at start, beta mixing, run dirs."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from rc_offline.compensation.classifiers import ClassifierConfig, DomainClassifiers
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.cotrain import CoTrainedDynamics, CoTrainRun, mix_compensation
from rc_offline.transfer.loop import METRIC_COLUMNS, run_transfer
from rc_offline.transfer.rundir import RunDirectory

torch.set_num_threads(1)

BUDGET = 40


def config(sources, **kw) -> TransferConfig:
    base = dict(algorithm="cotrain", source=list(sources), robot="arm2", task="manhattan",
                budget=BUDGET, updates=60, batch_size=32, start_updates=0, eval_every=30,
                eval_episodes=2, checkpoint_every=30, classifier_warmup=10, device="cpu")
    return TransferConfig.from_dict({**base, **kw})


def new_run(cfg, tmp_path, name="r") -> CoTrainRun:
    return CoTrainRun(cfg, 0, RunDirectory.create(tmp_path / name), progress=False)


def test_mix_compensation_by_hand():
    delta, reverse = torch.tensor([1.0, 2.0, -1.0]), torch.tensor([-3.0, 4.0, 0.5])
    # r~ - r = beta * Δr + (1 - beta) * (-Δr_reverse)
    expected = torch.tensor([0.25 * 1 + 0.75 * 3, 0.25 * 2 + 0.75 * -4, 0.25 * -1 + 0.75 * -0.5])
    torch.testing.assert_close(mix_compensation(delta, reverse, 0.25), expected)
    torch.testing.assert_close(mix_compensation(delta, reverse, 1.0), delta)


def test_cotrained_dynamics_mixes_both_directions():
    torch.manual_seed(0)
    cfg = ClassifierConfig(min_target_transitions=0)
    fwd, rev = DomainClassifiers(2, cfg), DomainClassifiers(2, cfg)
    dyn = CoTrainedDynamics(fwd, rev, beta=0.3)
    g = torch.Generator().manual_seed(1)
    obs, act, nxt = torch.randn(8, 10, generator=g), torch.randn(8, 2, generator=g), \
        torch.randn(8, 10, generator=g)
    d_f, d_r = fwd.delta_r_dynamics(obs, act, nxt), rev.delta_r_dynamics(obs, act, nxt)
    assert not torch.allclose(d_f, -d_r)  # independent estimates, so mixing matters
    dyn.mixing = False
    torch.testing.assert_close(dyn.delta_r_dynamics(obs, act, nxt), d_f)
    torch.testing.assert_close(dyn.delta_r_reverse(obs, act, nxt), d_r)
    dyn.mixing = True
    torch.testing.assert_close(dyn.delta_r_dynamics(obs, act, nxt), 0.3 * d_f + 0.7 * -d_r)
    torch.testing.assert_close(dyn.delta_r_reverse(obs, act, nxt), 0.3 * d_r + 0.7 * -d_f)
    # one update trains both, the reverse one with the domains swapped
    before = rev.q_sa.weights[0].clone()
    dyn.update(obs, act, nxt, obs + 1, act, nxt + 1)
    assert fwd.num_updates == rev.num_updates == 1
    assert not torch.equal(before, rev.q_sa.weights[0]) and "loss" in dyn.last_reverse


def test_pi_target_starts_as_pi_source_and_mixes_every_r_co(datasets, tmp_path):
    run = new_run(config(datasets[:1], explore_theta=0.0), tmp_path)
    s, t = run.source_agent.state_dict(), run.agent.state_dict()
    assert s.keys() == t.keys() and all(torch.equal(s[k], t[k]) for k in s)
    assert run.agent.actor is not run.source_agent.actor  # a copy, not the same network
    assert isinstance(run.classifiers, CoTrainedDynamics)
    assert run.classifiers.forward is not run.classifiers.reverse
    flags = []
    for _ in range(6):
        run.step()
        flags.append(run.classifiers.mixing)
    assert flags == [True, False] * 3  # default r_co = 2
    assert run._source_learner_batch()[0].alpha_scale is None  # theta = 0: plain SAC
    assert run.single._batch()[0].alpha_scale is None
    s, t = run.source_agent.state_dict(), run.agent.state_dict()
    assert not torch.equal(s["actor.head.weight"], t["actor.head.weight"])  # both learn


def test_cotrain_end_to_end_budget_exact_and_complete_run_dir(datasets, tmp_path):
    cfg = config(datasets, explore_theta=1.0)  # R2's own data given: arm2/manhattan
    path, summary = run_transfer(cfg, 0, tmp_path / "cot", progress=False, video=False)
    for name in ("config.yaml", "metrics.csv", "checkpoint.safetensors", "checkpoint.json",
                 "summary.json", "learning_curve.png"):
        assert (path / name).exists(), name
    assert not (tmp_path / "cot.partial").exists()
    assert summary["algorithm"] == "cotrain"
    assert summary["target_steps_used"] == summary["target_budget"] == BUDGET
    assert summary["target_prior_transitions"] == 200
    assert summary["source_learner"]["world"] == "arm1/euclid"
    assert summary["source_learner"]["final_score"] is not None
    assert json.loads((path / "summary.json").read_text()) == summary
    with (path / "metrics.csv").open() as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert tuple(reader.fieldnames[: len(METRIC_COLUMNS)]) == METRIC_COLUMNS
    assert "source_eval_score" in reader.fieldnames and "theta" in reader.fieldnames
    assert [int(r["updates"]) for r in rows] == [0, 30, 60]
    # the budget is spread evenly over the first 80% of the updates after start_updates
    assert [int(r["target_steps"]) for r in rows] == [0, 25, BUDGET]
    assert all(float(r["theta"]) > 0 for r in rows)


def test_cotrain_checkpoint_restores_both_learners(datasets, tmp_path):
    cfg = config(datasets[:1], updates=20, explore_theta=0.5)
    a = new_run(cfg, tmp_path, "a")
    for _ in range(12):
        a.step()
    a.single.explorer.observe(-3.0)
    a.save_checkpoint()
    b = CoTrainRun(cfg, 0, RunDirectory(a.rundir.path), progress=False)
    b.restore()
    sa, sb = a.source_agent.state_dict(), b.source_agent.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    fa, fb = a.classifiers.state_dict(), b.classifiers.state_dict()
    assert any(k.startswith("reverse.") for k in fa) and all(torch.equal(fa[k], fb[k]) for k in fa)
    assert b.single.explorer.state_dict() == pytest.approx(a.single.explorer.state_dict())
    assert 0 < b.target.used == a.target.used == b.target_buffer.size


def test_cotrain_is_algorithm_1_composed_with_a_source_learner(datasets, tmp_path):
    """pi_target's part is an Algorithm-1 run built with R1's dataset as its source and R2's
    own data in its target buffer from the start; Algorithm 2 adds the source learner and
    the reverse classifiers, and steps the part's update inside its own."""
    from rc_offline.transfer.single import TransferRun

    run = new_run(config(datasets), tmp_path)
    one = run.single
    assert isinstance(one, TransferRun) and not isinstance(run, TransferRun)
    assert one.source is run.source and one.source.robot != run.robot  # R1's dataset only
    assert run.n_prior == one.target_buffer.size > 0  # R2's data, before any budgeted step
    assert isinstance(one.classifiers, CoTrainedDynamics) and run.classifiers is one.classifiers
    run.step()
    assert run.updates == one.updates == 1 and run.target.used == one.target.used


def test_cotrain_refuses_a_second_dataset_from_another_world(datasets, tmp_path):
    cfg = config([datasets[0], datasets[0]])  # arm1/euclid is not the target arm2/manhattan
    with pytest.raises(RcOfflineError, match="must come from the target world"):
        new_run(cfg, tmp_path)
    with pytest.raises(RcOfflineError, match="baselines"):
        new_run(config(datasets[:1], baseline="target"), tmp_path, "b")


def interrupted_then_resumed(cfg, tmp_path, stop_at: int):
    """Summary and metrics of a straight run and of one interrupted at ``stop_at`` updates
    then resumed from its checkpoint with ``resume_transfer``."""
    import pandas as pd

    from rc_offline.transfer.loop import resume_transfer, run_class

    _, straight = run_transfer(cfg, 0, tmp_path / "straight", progress=False, video=False)
    cls = run_class(cfg.algorithm)
    step = cls.step_requests

    def crash(self):
        if self.updates == stop_at:
            raise KeyboardInterrupt
        return (yield from step(self))

    cls.step_requests = crash
    try:
        with pytest.raises(KeyboardInterrupt):
            run_transfer(cfg, 0, tmp_path / "resumed", progress=False, video=False)
    finally:
        cls.step_requests = step
    _, resumed = resume_transfer(tmp_path / "resumed.partial", progress=False, video=False)
    drop = ["updates_per_s", "wall_s"]
    a = pd.read_csv(tmp_path / "straight" / "metrics.csv").drop(columns=drop)
    b = pd.read_csv(tmp_path / "resumed" / "metrics.csv").drop(columns=drop)
    return straight, resumed, a, b


def test_cotrain_resume_is_exact(datasets, tmp_path):
    # classifiers on: their Adam moments are in the checkpoint, so Δr_dyn resumes exactly too
    cfg = config(datasets, dynamics_compensation=True, eval_every=15, explore_theta=1.0)
    straight, resumed, a, b = interrupted_then_resumed(cfg, tmp_path, stop_at=40)
    assert {k: v for k, v in straight.items() if k != "wall_s"} == \
        {k: v for k, v in resumed.items() if k != "wall_s"}
    assert a.equals(b)
