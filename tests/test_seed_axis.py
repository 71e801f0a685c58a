"""The seed axis: K seeds' learners stacked in one process, each seed's results as
if it ran alone. Real learners, real MuJoCo worlds and real LeRobot datasets, tiny sizes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
from reference_sac import ReferenceSAC, reference_batch  # tests/ is on sys.path (conftest)

from rc_offline.agents.sac import SAC, SACConfig, stack_batches
from rc_offline.cli import main
from rc_offline.experiments import runner
from rc_offline.transfer.config import TransferConfig
from rc_offline.transfer.loop import resume_transfers, run_transfer, run_transfer_seeds
from rc_offline.transfer.single import TransferRun

torch.set_num_threads(1)

CONFIGS = {"plain": SACConfig(hidden_sizes=(32, 32)),
           "bc": SACConfig(hidden_sizes=(32, 32), bc_weight=2.5, awbc_beta=1.0)}
TINY = dict(updates=60, budget=40, batch_size=32, eval_every=30, eval_episodes=2,
            checkpoint_every=30, start_updates=10, classifier_warmup=10)


@pytest.mark.bitexact
def test_the_cpu_kernels_are_the_family_asked_for():
    """``make test`` runs the bitexact tests again under ``ATEN_CPU_CAPABILITY=default``;
    that run means something only if torch, in this process, took the variable."""
    asked = os.environ.get("ATEN_CPU_CAPABILITY")
    if asked:
        assert torch.backends.cpu.get_cpu_capability() == asked.upper()


@pytest.mark.bitexact
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_one_seed_is_bit_identical_to_the_single_seed_learner(name):
    """The stacked learner at K = 1 against the plain single-seed SAC of
    tests/reference_sac.py, both run here: the same bits, whatever kernels this CPU has
    (``make test`` also runs this under ATEN_CPU_CAPABILITY=default)."""
    updates = 5
    runs = {}
    for label, build in (("stacked", lambda: SAC(10, 2, CONFIGS[name])),
                         ("reference", lambda: ReferenceSAC(10, 2, CONFIGS[name]))):
        torch.manual_seed(7)
        agent = build()
        gen = torch.Generator().manual_seed(1)
        losses = []
        for _ in range(updates):
            m = agent.update(reference_batch(gen))
            losses.append(torch.stack([m["critic_loss"], m["actor_loss"], m["alpha_loss"]]))
        runs[label] = agent, torch.stack(losses), torch.randn(4)  # the global stream after
    (stacked, s_losses, s_rng), (reference, r_losses, r_rng) = runs["stacked"], runs["reference"]
    assert torch.equal(s_losses, r_losses)
    state = stacked.state_dict()
    for key, value in reference.parameters_by_checkpoint_name().items():
        assert torch.equal(state[key].reshape(value.shape), value), key
    assert int(state["num_updates"]) == updates
    assert torch.equal(s_rng, r_rng)  # the same global draws, in the same number


def stacked_and_alone(config: SACConfig, seeds: int, updates: int):
    """A K-seed stack and K single-seed learners, each seed initialised from its own seed
    and updated on its own batches."""
    stack = SAC(10, 2, config, seeds=seeds, init=False,
                generators=[torch.Generator().manual_seed(100 + k) for k in range(seeds)])
    alone = []
    for k in range(seeds):
        torch.manual_seed(k)
        stack.init_seed(k)
        torch.manual_seed(k)
        alone.append(SAC(10, 2, config, generators=[torch.Generator().manual_seed(100 + k)]))
    data = [torch.Generator().manual_seed(50 + k) for k in range(seeds)]
    for _ in range(updates):
        batches = [reference_batch(g) for g in data]
        stacked = stack.update(stack_batches(batches))
        single = [a.update(b) for a, b in zip(alone, batches, strict=True)]
    return stack, alone, stacked, single


@pytest.mark.parametrize("config", [SACConfig(hidden_sizes=(32, 32)),
                                    SACConfig(hidden_sizes=(32, 32), bc_weight=2.5,
                                              awbc_beta=1.0, grad_clip_norm=0.5)])
def test_stacked_seeds_follow_the_trajectory_of_each_seed_alone(config):
    stack, alone, stacked, single = stacked_and_alone(config, seeds=3, updates=8)
    for k, agent in enumerate(alone):
        mine, theirs = stack.state_dict(k), agent.state_dict()
        for key in theirs:  # batched kernels may round differently: fp32 round-off only
            assert torch.allclose(mine[key].float(), theirs[key].float(), atol=1e-5), key
        for key, value in single[k].items():
            assert float(stacked[key][k]) == pytest.approx(float(value), rel=1e-5, abs=1e-6)
        obs = torch.randn(5, 10).numpy()
        assert torch.allclose(torch.as_tensor(stack.act(obs, True, seed=k)),
                              torch.as_tensor(agent.act(obs, True)), atol=1e-5)


def test_seeds_stay_independent():
    """What seed 1 learns from never reaches seed 0, whatever its scale."""
    config = SACConfig(hidden_sizes=(16,), grad_clip_norm=1.0)
    calm = reference_batch(torch.Generator().manual_seed(0))
    wild = calm._replace(reward=calm.reward * 1e6)
    states = []
    for second in (calm, wild):
        torch.manual_seed(0)
        stack = SAC(10, 2, config, seeds=2,
                    generators=[torch.Generator().manual_seed(k) for k in range(2)])
        for _ in range(3):
            stack.update(stack_batches([calm, second]))
        states.append((stack.state_dict(0), stack.state_dict(1)))
    (calm0, calm1), (wild0, wild1) = states
    for key in calm0:
        assert torch.equal(calm0[key], wild0[key]), key
    assert not torch.equal(calm1["critic.net.weights.0"], wild1["critic.net.weights.0"])


def test_gradient_clipping_is_per_seed():
    from rc_offline.optim import clip_grad_norm_

    small, large = torch.full((1, 3, 4), 0.01), torch.full((1, 3, 4), 100.0)
    grads = [torch.cat([small, large]), torch.cat([small[:, 0], large[:, 0]])]
    clip_grad_norm_(grads, 1.0, groups=2)
    norms = torch.stack([g.reshape(2, -1).norm(dim=1) for g in grads]).norm(dim=0)
    assert norms[1] == pytest.approx(1.0, rel=1e-4)  # the large seed clipped to the norm
    assert torch.equal(grads[0][0], small[0]) and torch.equal(grads[1][0], small[0, 0])


def test_a_seed_checkpoint_is_a_single_seed_checkpoint():
    stack, _, _, _ = stacked_and_alone(SACConfig(hidden_sizes=(32, 32)), seeds=2, updates=3)
    single = SAC(10, 2, SACConfig(hidden_sizes=(32, 32)))
    single.load_state_dict(stack.state_dict(1))
    obs = torch.randn(4, 10).numpy()
    assert (single.act(obs, True) == stack.act(obs, True, seed=1)).all()
    assert single.state_dict().keys() == stack.state_dict(1).keys()
    # and back into another seed of a stack
    other = SAC(10, 2, SACConfig(hidden_sizes=(32, 32)), seeds=3)
    other.load_state_dict(single.state_dict(), seed=2)
    assert (other.act(obs, True, seed=2) == single.act(obs, True)).all()
    assert not (other.act(obs, True, seed=0) == single.act(obs, True)).all()


def test_a_stacked_learner_refuses_one_seed_updates():
    from rc_offline.transfer.seeds import SeedMember

    stack = SAC(10, 2, SACConfig(hidden_sizes=(8,)), seeds=2)
    batch = reference_batch(torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="single-seed batch"):
        stack.update(batch)
    with pytest.raises(RuntimeError, match="lockstep"):
        SeedMember(stack, 0).update(batch)


def reward_batch(g: torch.Generator, n: int = 64):
    return (torch.randn(n, 10, generator=g), torch.rand(n, 2, generator=g) * 2 - 1,
            torch.randn(n, 10, generator=g), torch.randn(n, generator=g))


@pytest.mark.bitexact
def test_one_seed_reward_model_is_the_sequential_model():
    """K = 1 against a plain MLP drawn as nn.Linear layers are (x @ W + b with W stored (in,
    out), the layout whose GEMM kernels the stacked model shares; see tests/reference_sac.py),
    stepped with the same fused Adam: exactly the same predictions, on this machine."""
    from torch import nn

    from rc_offline.compensation.task import RewardModel
    from rc_offline.optim import FusedAdam

    torch.manual_seed(4)
    model = RewardModel()
    torch.manual_seed(4)
    sizes = [22, 128, 128, 1]
    params = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
        linear = nn.Linear(fan_in, fan_out)
        params += [linear.weight.detach().T.contiguous().requires_grad_(),
                   linear.bias.detach().clone().requires_grad_()]

    def reference(x: torch.Tensor) -> torch.Tensor:
        for i in range(3):
            x = torch.addmm(params[2 * i + 1], x, params[2 * i])
            x = x.relu() if i < 2 else x
        return x

    optim = FusedAdam(params, lr=model.config.lr)
    g = torch.Generator().manual_seed(0)
    for _ in range(4):
        obs, act, nxt, reward = reward_batch(g)
        loss = model.update(obs, act, nxt, reward)["reward_model_loss"]
        x = (torch.cat([obs, act, nxt], -1) - model.input_mean[0, 0]) / model.input_std[0, 0]
        ref_loss = (reference(x).squeeze(-1) - reward).square().mean()
        optim.minimize(ref_loss)
        assert torch.equal(loss, ref_loss.detach())
    obs, act, nxt, _ = reward_batch(g)
    x = (torch.cat([obs, act, nxt], -1) - model.input_mean[0, 0]) / model.input_std[0, 0]
    assert torch.equal(model.predict(obs, act, nxt), reference(x).squeeze(-1).detach())
    names = {k for k in model.state_dict() if not k.startswith("optim.")}
    layers = {f"{2 * i}.{kind}" for i in range(3) for kind in ("weight", "bias")}
    assert names == layers | {"input_mean", "input_std"}


def test_stacked_reward_models_follow_each_seed_alone():
    from rc_offline.compensation.task import RewardModel

    stack = RewardModel(seeds=3, init=False)
    alone = []
    for k in range(3):
        torch.manual_seed(k)
        stack.init_seed(k)
        torch.manual_seed(k)
        alone.append(RewardModel())
    data = [torch.Generator().manual_seed(10 + k) for k in range(3)]
    for _ in range(5):
        batches = [reward_batch(g) for g in data]
        stacked = stack.update_seeds(batches)
        single = [m.update(*b) for m, b in zip(alone, batches, strict=True)]
        for mine, theirs in zip(stacked, single, strict=True):
            assert float(mine["reward_model_loss"]) == pytest.approx(
                float(theirs["reward_model_loss"]), rel=1e-5)
    obs, act, nxt, _ = reward_batch(torch.Generator().manual_seed(99))
    for k, model in enumerate(alone):
        assert torch.allclose(stack.predict(obs, act, nxt, seed=k),
                              model.predict(obs, act, nxt), atol=1e-5)
    # seed 1's checkpoint is a one-seed model's, optimiser moments included
    copy = RewardModel()
    copy.load_state_dict(stack.state_dict(1))
    assert torch.equal(copy.predict(obs, act, nxt), stack.predict(obs, act, nxt, seed=1))
    assert torch.equal(copy.optim.exp_avg[0][0], stack.optim.exp_avg[0][1])
    assert not torch.allclose(stack.predict(obs, act, nxt, seed=0),
                              stack.predict(obs, act, nxt, seed=1))


# -- run loops ------------------------------------------------------------------------------
def eval_returns(path: Path) -> list[float]:
    return list(pd.read_csv(path / "metrics.csv")["eval_return"])


def assert_close(a, b, tolerance: float, where: str = "summary") -> None:
    """Equal structure and values, numbers within ``tolerance`` (scores: x100 of returns)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_close(a[key], b[key], tolerance, f"{where}.{key}")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, abs=100 * tolerance), where
    else:
        assert a == b, where


def assert_same_runs(together: Path, alone: Path, tolerance: float) -> None:
    a, b = pd.read_csv(together / "metrics.csv"), pd.read_csv(alone / "metrics.csv")
    assert list(a.columns) == list(b.columns)
    assert list(a["target_steps"]) == list(b["target_steps"])  # each seed's exact budget
    assert eval_returns(together) == pytest.approx(eval_returns(alone), abs=tolerance)
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (together, alone))
    sa.pop("wall_s"), sb.pop("wall_s")
    assert_close(sa, sb, tolerance)
    assert sorted(p.name for p in together.iterdir()) == sorted(p.name for p in alone.iterdir())


@pytest.mark.parametrize("variant", [
    dict(robot="arm2", task="manhattan"),  # both compensations, classifiers, relabelling
    dict(robot="arm2", task="manhattan", baseline="target"),
    dict(robot="arm2", task="euclid", explore_theta=1.0, target_reward_model=True),
    dict(robot="arm2", task="manhattan", compensation="both", model_warmup=10,
         model_rollout_every=10, model_rollout_starts=20, model_horizon=2),
])
def test_seeds_run_together_as_they_run_alone(tmp_path, make_dataset, variant):
    """Statistical equivalence, here exact up to the stacked matmuls' round-off: 60 updates
    keep the seeds' trajectories within 1e-3 of each seed run alone."""
    source = make_dataset("src", episodes=4, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], **variant, **TINY)
    results = run_transfer_seeds(config, [0, 3], [tmp_path / "g0", tmp_path / "g3"],
                                 progress=False, video=False)
    assert [p for p, _ in results] == [tmp_path / "g0", tmp_path / "g3"]
    for seed in (0, 3):
        run_transfer(config, seed, tmp_path / f"a{seed}", progress=False, video=False)
        assert_same_runs(tmp_path / f"g{seed}", tmp_path / f"a{seed}", tolerance=1e-3)
    # the two seeds of the group are different runs, not copies
    assert eval_returns(tmp_path / "g0") != eval_returns(tmp_path / "g3")


@pytest.mark.parametrize("fixture_config", ["cotrain", "multi"])
def test_algorithms_2_and_3_run_together(tmp_path, datasets, fixture_config):
    base = dict(source=list(datasets), budget=40, updates=40, batch_size=32, start_updates=0,
                eval_every=20, eval_episodes=2, checkpoint_every=20, classifier_warmup=10)
    target = {"cotrain": dict(robot="arm2", task="manhattan", source=datasets[:1]),
              "multi": dict(robot="arm1", task="manhattan")}[fixture_config]
    config = TransferConfig.from_dict({**base, "algorithm": fixture_config, **target})
    run_transfer_seeds(config, [0, 1], [tmp_path / "g0", tmp_path / "g1"], progress=False,
                       video=False)
    for seed in (0, 1):
        run_transfer(config, seed, tmp_path / f"a{seed}", progress=False, video=False)
        assert_same_runs(tmp_path / f"g{seed}", tmp_path / f"a{seed}", tolerance=1e-3)


def test_interrupted_group_resumes_exactly(tmp_path, make_dataset):
    source = make_dataset("src", episodes=4, robot="arm1", task="euclid")
    config = TransferConfig(source=[str(source)], robot="arm2", task="manhattan", **TINY)
    outs = [tmp_path / "s0", tmp_path / "s1"]
    run_transfer_seeds(config, [0, 1], outs, progress=False, video=False)
    step = TransferRun.step_requests

    def crash(self):
        if self.updates == 40:
            raise KeyboardInterrupt
        return (yield from step(self))

    TransferRun.step_requests = crash
    try:
        with pytest.raises(KeyboardInterrupt):
            run_transfer_seeds(config, [0, 1], [tmp_path / "r0", tmp_path / "r1"],
                               progress=False, video=False)
    finally:
        TransferRun.step_requests = step
    partials = [tmp_path / "r0.partial", tmp_path / "r1.partial"]
    assert all((p / "checkpoint.safetensors").exists() for p in partials)
    resumed = resume_transfers(partials, progress=False, video=False)
    assert [p for p, _ in resumed] == [tmp_path / "r0", tmp_path / "r1"]
    for straight, again in zip(outs, (tmp_path / "r0", tmp_path / "r1"), strict=True):
        drop = ["updates_per_s", "wall_s"]
        a = pd.read_csv(straight / "metrics.csv").drop(columns=drop)
        b = pd.read_csv(again / "metrics.csv").drop(columns=drop)
        pd.testing.assert_frame_equal(a, b)


def test_resume_refuses_runs_of_different_settings(tmp_path, make_dataset, cli):
    source = make_dataset("src", episodes=2, robot="arm1", task="euclid")
    for name, budget in (("a", 40), ("b", 30)):
        config = TransferConfig(source=[str(source)], robot="arm2", task="manhattan",
                                **{**TINY, "budget": budget})
        out, _ = run_transfer(config, 0, tmp_path / name, progress=False, video=False)
        out.rename(tmp_path / f"{name}.partial")
        (tmp_path / f"{name}.partial" / "summary.json").unlink()
    cli(["transfer", "--resume", tmp_path / "a.partial", tmp_path / "b.partial"],
        "must share their settings")


def test_transfer_cli_seeds_write_one_directory_per_seed(tmp_path, make_dataset, capsys):
    source = make_dataset("src", episodes=2, robot="arm1", task="euclid")
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in TINY.items()]
    assert main(["transfer", "--source", str(source), "--robot", "arm2", "--task", "euclid",
                 *flags, "--seeds", "1-2", "--out", str(tmp_path / "runs"), "--quiet",
                 "--no-video"]) == 0
    out = capsys.readouterr().out
    for seed in (1, 2):
        run = tmp_path / "runs" / f"seed{seed}"
        assert f"run: {run}" in out
        assert json.loads((run / "summary.json").read_text())["seed"] == seed
        assert (run / "checkpoint.safetensors").exists()


@pytest.mark.parametrize("text", ["", "a-b", "3-1", "0,0", "-1"])
def test_transfer_cli_bad_seeds_are_one_line(text, cli):
    cli(["transfer", "--seeds", text], "--seeds")


# -- the runner ------------------------------------------------------------------------------
def tiny_recipe(tmp_path: Path, seeds: int = 3):
    import yaml

    from rc_offline.experiments.recipes import load_recipe

    data = {"id": "tiny", "title": "tiny", "description": "seed axis", "algorithm": "single",
            "targets": [{"robot": "arm1", "task": "euclid"}], "budgets": {"low_r": 20},
            "config": {"updates": 20, "eval_every": 10, "eval_episodes": 2, "batch_size": 32},
            "seeds": seeds,
            "variants": {"target": {"baseline": "target", "budget": "low_r"},
                         "more": {"baseline": "target", "budget": 30}}}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_recipe(path, datasets_dir=tmp_path / "datasets")


def planned(loaded, tmp_path):
    jobs, _ = runner.plan(loaded.expand(tmp_path / "runs"), log=lambda _: None)
    return jobs


def test_runner_groups_the_seeds_of_a_variant(tmp_path):
    loaded = tiny_recipe(tmp_path, seeds=5)
    jobs = planned(loaded, tmp_path)
    try:
        sizes = {n: [len(g.jobs) for g in runner.group_jobs(jobs, None, n)] for n in (1, 2, 4)}
        assert sizes == {1: [5, 5], 2: [5, 5], 4: [3, 2, 3, 2]}
        assert [len(g.jobs) for g in runner.group_jobs(jobs, 1, 2)] == [1] * 10
        (group, _) = runner.group_jobs(jobs, None, 2)
        assert {j.spec.variant for j in group.jobs} == {"target"}
        argv = runner.command(group)
        seeds = argv[argv.index("--seeds") + 1]
        assert seeds == "0,1,2,3,4" and "--seed" not in argv
        assert argv[argv.index("--out") + 1] == str(tmp_path / "runs" / "tiny" / "target")
        assert group.log_path.name == "seeds_0_1_2_3_4.log"
        single = runner.group_jobs(jobs, 1, 2)[0]
        assert runner.command(single) == runner.command(single.jobs[0])  # as before
    finally:
        for job in jobs:
            runner.release_lock(job.spec.out_dir)


def test_thread_share_leaves_the_cores_others_keep_busy(tmp_path):
    cores = os.cpu_count() or 1
    assert runner.thread_share(1, 5) == cores
    assert runner.thread_share(2, 5) == max(1, cores // 2)
    assert runner.thread_share(1, 5, busy=0.4) == cores  # a blip is not a neighbour
    assert runner.thread_share(1, 5, busy=float(cores)) == 1
    loaded = tiny_recipe(tmp_path, seeds=5)
    jobs = planned(loaded, tmp_path)
    try:
        assert {g.threads for g in runner.group_jobs(jobs, None, 1, busy=float(cores))} == {1}
    finally:
        for job in jobs:
            runner.release_lock(job.spec.out_dir)


def test_busy_cores_sees_a_spinning_neighbour():
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        assert runner.busy_cores(0.5) >= 0.7
    finally:
        spinner.kill()
        spinner.wait()


@pytest.mark.skipif((os.cpu_count() or 1) < 2 or not Path("/proc/stat").exists(),
                    reason="needs two cores and /proc/stat")
def test_a_run_gives_its_second_thread_back_to_a_neighbour_that_starts_later(monkeypatch):
    """Two threads beside a busy process collapse; a neighbour that starts after the run
    chose its threads takes one back, and leaving gives it back. The run's own work is not
    a neighbour. RC_OFFLINE_NEIGHBOUR_WATCH=off keeps the threads."""
    from rc_offline.transfer.threads import NeighbourWatch, busy_between, cpu_jiffies

    # the test needs the second core idle to begin with (as in CI); a developer's machine
    # already busy with other work would rightly get one thread from the start
    before = cpu_jiffies()
    time.sleep(1.0)
    if busy_between(before, cpu_jiffies()) > 0.5:
        pytest.skip("another process keeps a core busy: no idle core to give back")
    lines: list[str] = []
    torch.set_num_threads(2)
    try:
        watch = NeighbourWatch(2, every_s=0.0, log=lines.append)
        monkeypatch.setenv("RC_OFFLINE_NEIGHBOUR_WATCH", "off")
        fixed = NeighbourWatch(2, every_s=0.0, log=lines.append)
        start = time.monotonic()
        while time.monotonic() - start < 0.8:  # busy here, in this process
            pass
        assert watch.check() == 2 and not lines
        spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            time.sleep(1.0)
            assert fixed.check() == 2 and not lines
            assert watch.check() == 1 and torch.get_num_threads() == 1
        finally:
            spinner.kill()
            spinner.wait()
        time.sleep(1.0)
        assert watch.check() == 2 and torch.get_num_threads() == 2
        assert len(lines) == 2 and lines[0].endswith("1 torch thread(s) now"), lines
        assert NeighbourWatch(1, every_s=0.0).check() == 2  # one thread: nothing to watch
    finally:
        torch.set_num_threads(1)


def test_run_puts_a_variants_seeds_in_one_process(tmp_path, monkeypatch):
    loaded = tiny_recipe(tmp_path, seeds=2)
    launched = []
    real = runner._launch
    monkeypatch.setattr(runner, "_launch", lambda g: (launched.append(
        [j.spec.seed for j in g.jobs]), real(g)))
    result = runner.run_recipe(loaded, tmp_path / "runs", jobs=1, variants=["target"],
                               log=lambda _: None)
    assert launched == [[0, 1]] and len(result.results) == 2
    assert all(r.ok for r in result.results), [r.error for r in result.results]
    folder = tmp_path / "runs" / "tiny" / "target"
    for seed in (0, 1):
        assert json.loads((folder / f"seed{seed}" / "summary.json").read_text())["seed"] == seed
        assert (folder / f"seed{seed}.log").resolve() == (folder / "seeds_0_1.log").resolve()
    # one process per run gives the same runs
    again = runner.run_recipe(loaded, tmp_path / "alone", jobs=1, variants=["target"],
                              seeds_per_process=1, log=lambda _: None)
    assert launched[1:] == [[0], [1]] and all(r.ok for r in again.results)
    for seed in (0, 1):
        assert_same_runs(folder / f"seed{seed}",
                         tmp_path / "alone" / "tiny" / "target" / f"seed{seed}", 1e-3)


def test_run_refuses_bad_seeds_per_process(tmp_path):
    from rc_offline.errors import RcOfflineError

    loaded = tiny_recipe(tmp_path)
    with pytest.raises(RcOfflineError, match="--seeds-per-process must be >= 1"):
        runner.run_recipe(loaded, tmp_path / "runs", seeds_per_process=0)
    with pytest.raises(RcOfflineError, match="--threads is for the local backend"):
        runner.run_recipe(loaded, tmp_path / "runs", threads=2, backend="ray")
    assert not (tmp_path / "runs").exists()


def test_interrupted_group_resumes_as_a_group(tmp_path):
    """A process of several seeds ran with two threads: the next `run` resumes its runs
    together (threads are how a run ran, not what it computes)."""
    loaded = tiny_recipe(tmp_path, seeds=2)
    specs = [s for s in loaded.expand(tmp_path / "runs") if s.variant == "target"]
    for spec in specs:  # as a killed two-thread group leaves them
        config = TransferConfig.from_dict({**spec.config.resolved(), "threads": 2})
        out, _ = run_transfer(config, spec.seed, spec.out_dir, progress=False, video=False)
        out.rename(runner.partial_path(out))
        (runner.partial_path(out) / "summary.json").unlink()
    jobs, counts = runner.plan(specs, log=lambda _: None)
    try:
        assert counts["resume"] == 2
        (group,) = runner.group_jobs(jobs, None, 1)
        argv = runner.command(group)
        assert argv[argv.index("--resume") + 1:][:2] == [
            str(runner.partial_path(s.out_dir)) for s in specs]
    finally:
        for job in jobs:
            runner.release_lock(job.spec.out_dir)
