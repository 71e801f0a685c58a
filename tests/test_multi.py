"""Algorithm 3 (multiple transfer): two exact budgets, shared compensation, alpha mixing."""

from __future__ import annotations

import csv

import pytest
import torch

from rc_offline.errors import RcOfflineError
from rc_offline.transfer.budget import BudgetExceeded
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import METRIC_COLUMNS, run_transfer
from rc_offline.transfer.multi import MultiTransferRun, neighbour_counts
from rc_offline.transfer.rundir import RunDirectory
from rc_offline.transfer.seeds import lockstep

torch.set_num_threads(1)

BUDGET = 40


def config(sources, **kw) -> TransferConfig:
    base = dict(algorithm="multi", source=list(sources), robot="arm1", task="manhattan",
                budget=BUDGET, updates=60, batch_size=32, start_updates=0, eval_every=30,
                eval_episodes=2, checkpoint_every=30, classifier_warmup=10, device="cpu")
    return TransferConfig.from_dict({**base, **kw})


def new_run(cfg, tmp_path, name="r") -> MultiTransferRun:
    return MultiTransferRun(cfg, 0, RunDirectory.create(tmp_path / name), progress=False)


def test_neighbour_counts_by_hand():
    assert neighbour_counts(24, 0.5, True, True) == (12, 12)
    assert neighbour_counts(24, 0.25, True, True) == (6, 18)
    assert neighbour_counts(24, 0.0, True, True) == (0, 24)
    assert neighbour_counts(24, 0.25, False, True) == (0, 24)
    assert neighbour_counts(24, 0.25, True, False) == (24, 0)
    assert neighbour_counts(24, 0.25, False, False) == (0, 0)


def test_grid_and_shared_compensation(datasets, tmp_path):
    run = new_run(config(datasets), tmp_path)
    w = run.worlds
    assert run.primary == "M12" and w["M12"].agent is run.agent and w["M12"].target is run.target
    assert {n: w[n].world for n in w} == {"M11": "arm1/euclid", "M12": "arm1/manhattan",
                                          "M21": "arm2/euclid", "M22": "arm2/manhattan"}
    assert (w["M12"].task_neighbour, w["M12"].dynamics_neighbour) == ("M11", "M22")
    assert (w["M21"].task_neighbour, w["M21"].dynamics_neighbour) == ("M22", "M11")
    # four separate learners
    assert len({id(x.agent) for x in w.values()}) == 4
    # one set of R1<->R2 classifiers for both dynamics transfers: the very same tensors
    dyn_12, dyn_21 = run.transfers[("M22", "M12")], run.transfers[("M11", "M21")]
    assert dyn_12.kind == dyn_21.kind == "dynamics"
    assert dyn_12.compensation is dyn_21.compensation is run.dynamics
    p12 = list(dyn_12.compensation.classifiers.stack.q_sas.parameters())
    p21 = list(dyn_21.compensation.classifiers.stack.q_sas.parameters())
    assert all(a is b for a, b in zip(p12, p21, strict=True))
    assert all(t.compensation is run.dynamics for t in run.transfers.values()
               if t.kind == "dynamics")
    task_12, task_21 = run.transfers[("M11", "M12")], run.transfers[("M22", "M21")]
    assert task_12.compensation is task_21.compensation is run.task_comp
    assert not hasattr(run, "classifiers")  # no second, unshared classifier
    # Δr(R2 -> R1) = -Δr(R1 -> R2) on the same transitions
    g = torch.Generator().manual_seed(0)
    obs, act, nxt = torch.randn(16, 10, generator=g), torch.randn(16, 2, generator=g), \
        torch.randn(16, 10, generator=g)
    r1, r2 = w["M11"].robot, w["M22"].robot
    torch.testing.assert_close(run.dynamics.delta(r2, r1, obs, act, nxt),
                               -run.dynamics.delta(r1, r2, obs, act, nxt))
    # training one transfer's classifier trains the other's
    before = p21[0].detach().clone()
    lockstep([run._update_dynamics()], None)  # the step is a request to the stack
    assert not torch.equal(before, p21[0])


def test_batch_composition_follows_alpha(datasets, tmp_path):
    run = new_run(config(datasets, target_fraction=0.25), tmp_path)
    run.mix_alpha = 0.25  # config.mix_alpha once TransferConfig has the field
    for _ in range(10):
        run.step()
    batch, stats = run._world_batch(run.worlds["M12"])
    # target world: 25% own budgeted data (no BC), the rest from the two datasets (BC mask)
    n_own = round(32 * 0.25)
    n_task, n_dyn = neighbour_counts(32 - n_own, 0.25, True, True)
    assert batch.bc_mask.tolist() == [1.0] * (n_dyn + n_task) + [0.0] * n_own
    assert batch.alpha_scale is None  # explore_theta = 0: plain SAC
    assert {"delta_r_dynamics", "delta_r_task"} <= set(stats)
    # the task part is relabelled to manhattan goals and rewarded by the manhattan formula
    from rc_offline.envs.tasks import task_reward

    task_part = slice(n_dyn, n_dyn + n_task)
    expected = task_reward(run.worlds["M12"].task, batch.obs[task_part],
                           batch.action[task_part], batch.next_obs[task_part])
    torch.testing.assert_close(batch.reward[task_part], expected)
    assert (batch.obs[task_part, 4] <= 1e-6).all()  # rotated into region B (x < 0)
    # goal-only relabelling keeps no BC on the task part: its actions were for other goals
    run.task_comp.rotate = False
    batch, _ = run._world_batch(run.worlds["M12"])
    assert batch.bc_mask.tolist() == [1.0] * n_dyn + [0.0] * (n_task + n_own)
    # a source world trains mostly on its own dataset, and on the targets' transitions
    src_batch, _ = run._world_batch(run.worlds["M11"])
    assert src_batch.bc_mask.tolist() == [0.0] * 8 + [1.0] * 24


def test_multi_end_to_end_two_exact_budgets(datasets, tmp_path):
    cfg = config(datasets, explore_theta=1.0)
    path, summary = run_transfer(cfg, 0, tmp_path / "multi", progress=False, video=False)
    for name in ("config.yaml", "metrics.csv", "checkpoint.safetensors", "checkpoint.json",
                 "summary.json", "learning_curve.png"):
        assert (path / name).exists(), name
    assert summary["primary_target"] == "M12" and summary["target_world"] == "arm1/manhattan"
    for name in ("M12", "M21"):
        t = summary["targets"][name]
        assert t["target_steps_used"] == t["target_budget"] == BUDGET
        assert t["final_score"] is not None
    assert summary["targets"]["M12"]["final_score"] == summary["final_score"]
    assert set(summary["sources"]) == {"M11", "M22"}
    with (path / "metrics.csv").open() as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert tuple(reader.fieldnames[: len(METRIC_COLUMNS)]) == METRIC_COLUMNS
    # each budget is spread evenly over the first 80% of the updates after start_updates
    assert [int(r["m21_target_steps"]) for r in rows] == [0, 25, BUDGET]
    assert [int(r["target_steps"]) for r in rows] == [0, 25, BUDGET]


def test_multi_checkpoint_and_budget_guard(datasets, tmp_path):
    cfg = config(datasets, robot="arm2", task="euclid", updates=20)  # primary = M21
    a = new_run(cfg, tmp_path, "a")
    assert a.primary == "M21"
    for _ in range(9):
        a.step()
    a.save_checkpoint()
    b = MultiTransferRun(cfg, 0, RunDirectory(a.rundir.path), progress=False)
    b.restore()
    for name in ("M11", "M12", "M21", "M22"):
        sa, sb = a.worlds[name].agent.state_dict(), b.worlds[name].agent.state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa), name
    for name in ("M12", "M21"):
        used = a.worlds[name].target.used
        assert 0 < used == b.worlds[name].target.used == b.worlds[name].pool.size
    # the next step of the restored secondary target world is the same transition
    wa, wb = a.worlds["M12"].target, b.worlds["M12"].target
    ra, rb = wa.step(torch.zeros(2).numpy()), wb.step(torch.zeros(2).numpy())
    assert (ra[1] == rb[1]).all() and ra[2] == rb[2]
    # each target world keeps its own hard budget
    world = b.worlds["M12"].target
    while world.remaining:
        world.step(torch.zeros(2).numpy())
    with pytest.raises(BudgetExceeded):
        world.step(torch.zeros(2).numpy())
    assert b.worlds["M21"].target.remaining == BUDGET - a.worlds["M21"].target.used


def test_multi_summary_reports_the_primary_worlds_exploration(datasets, tmp_path):
    _, summary = run_transfer(config(datasets, updates=30, explore_theta=0.5), 0,
                              tmp_path / "run", progress=False, video=False)
    primary = summary["targets"][summary["primary_target"]]
    assert summary["exploration"] == primary["exploration"]
    assert summary["exploration"]["last_return"] == pytest.approx(summary["final_return"])


def test_multi_refuses_bad_grids(datasets, tmp_path):
    with pytest.raises(RcOfflineError, match="must be arm1/manhattan"):
        new_run(config(datasets, robot="arm2", task="manhattan"), tmp_path, "a")
    with pytest.raises(RcOfflineError, match="two source datasets"):
        new_run(config(datasets[:1]), tmp_path, "b")


def test_multi_resume_is_exact(datasets, tmp_path):
    from test_cotrain import interrupted_then_resumed

    cfg = config(datasets, eval_every=15, explore_theta=1.0)
    straight, resumed, a, b = interrupted_then_resumed(cfg, tmp_path, stop_at=40)
    assert a.equals(b)
