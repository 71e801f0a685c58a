"""World pairs whose dynamics gap is real, their references, and the diagnostics of
delta_r_dynamics (feasibility replay, held-out calibration, saturation). Real MuJoCo worlds."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import yaml

from rc_offline.cards import load_robot, load_task
from rc_offline.compensation.classifiers import ClassifierConfig, DomainClassifiers
from rc_offline.compensation.diagnostics import (
    FEASIBLE_GAP,
    calibration,
    feasibility_check,
    feasibility_gap,
    is_saturated,
    rank_correlation,
    replay_next_obs,
    saturation_warning,
)
from rc_offline.envs import evaluation
from rc_offline.envs.evaluation import evaluate, references
from rc_offline.envs.mjcf import build_model, robot_mjcf
from rc_offline.envs.policies import ExpertPolicy, RandomPolicy, ZeroPolicy, tuned_omega
from rc_offline.envs.world import ReacherWorld
from rc_offline.errors import RcOfflineError

NEW_ROBOTS = ["arm1-broken", "arm1-stop", "arm1-friction", "arm1-obstacle"]
# gaps that change most transitions of a random policy near the start pose (the post of
# arm1-obstacle changes only those that touch it: its own test below)
WHOLE_WORKSPACE_GAPS = ["arm1-broken", "arm1-stop", "arm1-friction"]


@pytest.mark.parametrize("robot", NEW_ROBOTS)
def test_new_cards_compile_and_differ_from_arm1(robot):
    card = load_robot(robot)
    model = build_model(card)
    assert model.nu == 2 and model.nq == 4
    assert robot_mjcf(card) != robot_mjcf(load_robot("arm1"))


@pytest.mark.parametrize("field, value, needle", [
    ("actuator_gains", [0.0, 0.0], "at least one actuator"),
    ("actuator_gains", [-1.0, 1.0], "must be >= 0.0"),
    ("actuator_gains", [1.0], "must have 2 entries"),
    ("payload_mass", -0.5, "field 'payload_mass' must be >= 0.0"),
    ("joint_friction", -0.1, "field 'joint_friction' must be >= 0.0"),
    ("base_range", [1.0, -1.0], "field 'base_range' must be increasing"),
    ("base_range", [-4.0, 4.0], "at most 2 pi wide"),
    ("obstacle", [0.08, 0.1], "must have 3 entries"),
    ("obstacle", [0.08, 0.1, 0.0], "needs a radius > 0"),
    ("obstacle", [0.12, 0.01, 0.02], "overlaps the arm's start pose"),
    ("obstacle", [0.3, 0.3, 0.02], "beyond the arm's reach"),
])
def test_bad_new_card_fields_get_one_line(tmp_path, field, value, needle):
    data = yaml.safe_load((evaluation.CARDS_DIR / "robots" / "arm1.yaml").read_text())
    data[field] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RcOfflineError) as err:
        load_robot(path)
    assert needle in str(err.value) and str(path) in str(err.value)
    assert "\n" not in str(err.value)


def _rollout(robot: str, actions: np.ndarray) -> np.ndarray:
    world = ReacherWorld(robot, "euclid")
    world.reset(seed=3)
    return np.stack([world.step(a)[0] for a in actions])


def test_broken_actuator_has_no_effect_and_its_joint_is_passive():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (40, 2))
    ignored = actions.copy()
    ignored[:, 0] = rng.uniform(-1, 1, 40)  # other base commands: the broken motor ignores them
    a, b = _rollout("arm1-broken", actions), _rollout("arm1-broken", ignored)
    np.testing.assert_array_equal(a, b)
    # the base still turns, in reaction to the elbow (passive, not locked)
    q0 = np.arctan2(a[:, 2], a[:, 0])
    assert np.ptp(q0) > 0.1
    # on arm1 the same change of base commands matters
    assert np.abs(_rollout("arm1", actions) - _rollout("arm1", ignored)).max() > 0.1


def test_payload_and_friction_change_the_dynamics():
    actions = np.random.default_rng(1).uniform(-1, 1, (30, 2))
    plain = _rollout("arm1", actions)
    heavy = dataclasses.replace(load_robot("arm1"), name="heavy", payload_mass=1.0)
    assert build_model(heavy).body_mass[build_model(heavy).body("fingertip").id] > 1.0
    assert np.abs(_rollout(heavy, actions) - plain)[:, 6:8].max() > 1.0
    assert np.abs(_rollout("arm1-friction", actions) - plain)[:, 6:8].max() > 1.0


def test_elbow_stop_holds():
    world = ReacherWorld("arm1-stop", "euclid")
    world.reset(seed=0)
    for _ in range(30):
        obs, *_ = world.step(np.array([0.0, -1.0]))  # push the elbow into its stop
    q1 = np.arctan2(obs[3], obs[1])
    assert -0.05 < q1 < 0.05


@pytest.mark.parametrize("robot", NEW_ROBOTS)
@pytest.mark.parametrize("task", ["euclid", "manhattan"])
def test_reference_beats_both_trivial_policies(robot, task):
    refs = references(robot, task, 20)
    assert refs.expert > refs.random and refs.expert > refs.zero
    card = load_robot(robot)
    if card.fully_actuated and card.obstacle is None:
        assert refs.reference == "model-based expert"


@pytest.mark.parametrize("task_name", ["euclid", "manhattan"])
def test_broken_world_uses_its_stored_reference(task_name):
    """The under-actuated world is scored against its stored long SAC run, which beats the
    model-based expert that cannot drive a passive base."""
    robot, task = load_robot("arm1-broken"), load_task(task_name)
    refs = references(robot, task)
    assert refs.reference.startswith("stored: rc-offline transfer --baseline target")
    expert = evaluate(ExpertPolicy(robot), robot, task).mean_return
    assert refs.expert > expert
    assert refs.expert > max(evaluate(RandomPolicy(), robot, task).mean_return,
                             evaluate(ZeroPolicy(), robot, task).mean_return)


def test_obstacle_blocks_one_elbow_branch_and_the_reference_plans_round_it():
    """The post stops the expert's minus-branch reaches and not its plus-branch ones; the
    100 of the score is the expert that picks its branch (and gain) per episode."""
    robot, task = load_robot("arm1-obstacle"), load_task("euclid")
    refs = references(robot, task)
    assert refs.reference == "model-based expert, elbow branch planned per episode"
    omega = tuned_omega(robot, task)

    def branch_score(minus_share: float) -> float:
        expert = ExpertPolicy(robot, omega, any_branch=True, minus_share=minus_share)
        return refs.score(evaluate(expert, robot, task).mean_return)

    assert branch_score(1.0) < 50 and branch_score(0.0) > 90
    # planning round the post costs little against the unobstructed arm
    assert refs.expert > references("arm1", task).expert - 0.5


def test_card_fields_added_later_keep_older_fingerprints():
    robot = load_robot("arm1-broken")
    assert evaluation.card_fingerprint(robot) == "4f51dfd5a85867e1"  # stored in 2026-12
    moved = dataclasses.replace(robot, obstacle=(0.03, 0.08, 0.025))
    assert evaluation.card_fingerprint(moved) != evaluation.card_fingerprint(robot)


def test_stored_reference_is_ignored_when_the_card_changed():
    robot, task = load_robot("arm1-broken"), load_task("euclid")
    assert evaluation.stored_reference(robot, task, 50) is not None
    changed = dataclasses.replace(robot, damping=0.01)
    assert evaluation.stored_reference(changed, task, 50) is None
    assert evaluation.stored_reference(robot, task, 7) is None  # another evaluation set


def _source_transitions(robot: str = "arm1", n: int = 8):
    from conftest import random_transitions

    t = random_transitions(episodes=n, seed=5, robot=robot)
    return t.observation, t.action, t.next_observation


def test_feasibility_replay_is_exact_in_the_same_world():
    obs, act, nxt = _source_transitions()
    np.testing.assert_allclose(replay_next_obs(load_robot("arm1"), obs, act)[:, :8],
                               nxt[:, :8], atol=1e-4)
    gap = feasibility_gap(load_robot("arm1"), obs, act, nxt)
    assert np.percentile(gap, 99) < 1e-3


@pytest.mark.parametrize("robot", WHOLE_WORKSPACE_GAPS)
def test_feasibility_replay_finds_the_gap_of_each_new_pair(robot):
    obs, act, nxt = _source_transitions()
    gap = feasibility_gap(load_robot(robot), obs, act, nxt)
    assert (gap > FEASIBLE_GAP).mean() > 0.3, f"{robot}: median gap {np.median(gap):.2e}"


def _base_angle(obs: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(obs[:, 2], obs[:, 0]))


def _push_base(robot: str, steps: int = 60) -> np.ndarray:
    """Observations of the base driven counter-clockwise at full torque, elbow held straight."""
    world = ReacherWorld(robot, "euclid")
    obs, _ = world.reset(seed=0)
    out = [obs]
    for _ in range(steps):
        out.append(world.step(np.array([1.0, 0.0]))[0])
    return np.stack(out)


def test_obstacle_stops_the_links_at_the_post():
    x, y, radius = load_robot("arm1-obstacle").obstacle
    post_angle = np.arctan2(y, x)
    free, blocked = _push_base("arm1"), _push_base("arm1-obstacle")
    assert _base_angle(free).max() > post_angle + 1.0  # arm1 swings past where the post stands
    # the straight arm touches the post a few degrees before the post's own angle
    assert _base_angle(blocked).max() < post_angle
    assert _base_angle(blocked)[-1] > post_angle - 0.5  # pressed against it, not stopped early


def test_feasibility_replay_finds_the_transitions_through_the_post():
    """Source transitions that sweep a link through the post are infeasible on arm1-obstacle;
    the ones before the arm reaches it are reproduced exactly."""
    obs = _push_base("arm1")
    act = np.tile([1.0, 0.0], (len(obs) - 1, 1))
    gap = feasibility_gap(load_robot("arm1-obstacle"), obs[:-1], act, obs[1:])
    post_angle = np.arctan2(0.1, 0.08)
    base = _base_angle(obs[:-1])
    assert np.all(gap[base < post_angle - 0.6] < FEASIBLE_GAP)
    assert (gap > FEASIBLE_GAP).sum() >= 3


def test_rank_correlation():
    x = np.arange(10.0)
    assert rank_correlation(x, x**3) == pytest.approx(1.0)
    assert rank_correlation(x, -x) == pytest.approx(-1.0)
    assert rank_correlation([1, 1, 2, 2], [1, 1, 2, 2]) == pytest.approx(1.0)  # ties
    assert np.isnan(rank_correlation(x, np.ones(10)))


def _trained_classifiers(src, tgt, updates: int = 300) -> DomainClassifiers:
    torch.manual_seed(0)
    clf = DomainClassifiers(2, ClassifierConfig(noise_std=0.0, lr=3e-3,
                                                min_target_transitions=0))
    clf.set_input_stats(*src)
    g = torch.Generator().manual_seed(0)
    for _ in range(updates):
        i = torch.randint(0, len(src[0]), (128,), generator=g)
        j = torch.randint(0, len(tgt[0]), (128,), generator=g)
        clf.update(*(torch.as_tensor(x[i]) for x in src), *(torch.as_tensor(x[j]) for x in tgt))
    return clf


def test_saturation_fires_on_trivially_separable_domains():
    """A 'target' whose next states are the source's shifted by 5 rad/s is told apart
    perfectly, and delta_r_dynamics then says nothing about which source transitions the
    real target (arm1-stop) can make: the rule calls that saturated."""
    src = tuple(np.asarray(x, np.float32) for x in _source_transitions(n=8))
    shifted = src[2].copy()
    shifted[:, 6:8] += 5.0
    tgt = (src[0], src[1], shifted)
    clf = _trained_classifiers(src, tgt)
    cal = calibration(clf, src, tgt)
    assert cal.accuracy_sas > 0.98
    check = feasibility_check(load_robot("arm1-stop"), *(torch.as_tensor(x) for x in src))
    rank = check.rank(clf.delta_r_dynamics(check.obs, check.action, check.next_obs).numpy())
    assert is_saturated(cal.accuracy_sas, rank), f"rank {rank:.2f}"
    assert "saturated" in saturation_warning(cal.accuracy_sas, rank)
    assert not is_saturated(0.9, rank) and not is_saturated(0.99, 0.8)


def test_calibration_of_indistinguishable_domains_is_near_chance():
    src = tuple(np.asarray(x, np.float32) for x in _source_transitions(n=8))
    clf = _trained_classifiers(src, src, updates=100)
    cal = calibration(clf, src, src)
    assert 0.4 < cal.accuracy_sas < 0.6
    assert sum(b["count"] for b in cal.bins) == 2 * len(src[0])


@pytest.mark.parametrize("flags", [[], ["--dynamics-oracle", "--bc-feasibility"]])
def test_transfer_run_writes_dynamics_diagnostics(small_dataset_stop, tmp_path, flags):
    from rc_offline.cli import main

    out = tmp_path / "stop"
    assert main(["transfer", "--no-video", "--source", str(small_dataset_stop),
                 "--robot", "arm1-stop", "--task", "euclid", "--budget", "60", "--updates", "40", "--batch-size", "32",
                 "--eval-every", "20", "--eval-episodes", "2", "--start-updates", "5",
                 "--classifier-warmup", "10", "--device", "cpu", "--quiet",
                 "--out", str(out), *flags]) == 0
    summary = json.loads((out / "summary.json").read_text())
    diag = summary["dynamics_diagnostics"]
    assert 0.0 < diag["feasible_fraction"] < 1.0
    assert 0.0 <= diag["heldout_accuracy_sas"] <= 1.0
    assert (out / "diagnostics.png").exists()
    data = json.loads((out / "diagnostics.json").read_text())
    assert len(data["delta_r_feasible"]) + len(data["delta_r_infeasible"]) > 0
    assert data["calibration"]["bins"]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "dyn_rank_corr" in header


@pytest.fixture
def small_dataset_stop(make_dataset):
    return make_dataset("src", episodes=6)


def test_budget_zero_runs_task_compensation_alone(small_dataset_stop, tmp_path):
    from rc_offline.cli import main

    out = tmp_path / "b0"
    assert main(["transfer", "--no-video", "--source", str(small_dataset_stop), "--robot", "arm1",
                 "--task", "manhattan", "--budget", "0", "--no-dynamics-compensation",
                 "--updates", "20", "--batch-size", "32", "--eval-every", "10",
                 "--eval-episodes", "2", "--device", "cpu", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["target_steps_used"] == 0 and summary["compensation"]["task"]


def test_oracle_penalises_exactly_the_infeasible_source_transitions(make_dataset):
    from rc_offline.compensation.diagnostics import FEASIBLE_GAP
    from rc_offline.transfer.config import TransferConfig
    from rc_offline.transfer.rundir import RunDirectory
    from rc_offline.transfer.single import TransferRun

    src = make_dataset("oracle", episodes=4)
    config = TransferConfig(source=[str(src)], robot="arm1-stop", task="euclid", budget=10,
                            updates=10, eval_episodes=2, dynamics_oracle=True, device="cpu")
    run = TransferRun(config, 0, RunDirectory.create(src.parent / "run"), progress=False)
    n = run.source.fixed_size
    gap = feasibility_gap(load_robot("arm1-stop"), run.source.obs[:n].numpy(),
                          run.source.action[:n].numpy(), run.source.next_obs[:n].numpy())
    penalty = run.oracle_delta.numpy()
    assert (penalty[gap < 1e-6] > -1e-3).all()
    assert (penalty[gap > 5 * FEASIBLE_GAP] == -5.0).all()
    assert (gap > 5 * FEASIBLE_GAP).any()


def test_any_branch_expert_reaches_with_both_elbow_branches():
    from rc_offline.envs.policies import make_policy
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions("arm1", "euclid", "expert-any-branch", 16, seed=0)
    final_q1 = np.arctan2(t.next_observation[49::50, 3], t.next_observation[49::50, 1])
    assert (final_q1 > 0.2).any() and (final_q1 < -0.2).any()
    closest = evaluate(make_policy("expert", "arm1", "euclid"), "arm1", "euclid", 20)
    either = evaluate(make_policy("expert-any-branch", "arm1", "euclid"), "arm1", "euclid", 20)
    assert either.success_rate >= 0.9 and either.mean_return > closest.mean_return - 1.0
    # on the stopped elbow the branch past the stop is never chosen
    stop = rollout_transitions("arm1-stop", "euclid", "expert-any-branch", 16, seed=0)
    assert np.arctan2(stop.next_observation[:, 3], stop.next_observation[:, 1]).min() > -0.1


def test_mixed_any_branch_keeps_the_mixture_shares():
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions("arm1", "euclid", "mixed-any-branch", 10, seed=0)
    labels = t.metadata["episode_policies"]
    assert labels.count("expert-any-branch") == 4 and labels.count("random") == 2
    assert t.metadata["mixture"]["noisy-expert-any-branch"] == 0.4


def test_minus_branch_expert_prefers_the_minus_elbow_branch():
    from rc_offline.envs.policies import BRANCH_SHARES
    from rc_offline.envs.rollout import rollout_transitions

    t = rollout_transitions("arm1", "euclid", "expert-minus-branch", 200, seed=0)
    final_q1 = np.arctan2(t.next_observation[49::50, 3], t.next_observation[49::50, 1])
    reached = np.abs(final_q1) > 0.2  # a goal near full stretch leaves the branch undecided
    share = float((final_q1[reached] < 0).mean())
    assert abs(share - BRANCH_SHARES["-minus-branch"]) < 0.08 and share > 0.55
    mixed = rollout_transitions("arm1", "euclid", "mixed-minus-branch", 10, seed=0)
    assert mixed.metadata["episode_policies"].count("noisy-expert-minus-branch") == 4


def test_a_saturated_run_warns_once_and_says_so_in_its_summary(make_dataset, tmp_path, capsys):
    """Trivially separable domains inside a real run: a target buffer of the source's own
    transitions with next velocities shifted by 5 rad/s, and classifiers trained on it."""
    from rc_offline.transfer.config import TransferConfig
    from rc_offline.transfer.rundir import RunDirectory
    from rc_offline.transfer.single import TransferRun

    src = make_dataset("sat", episodes=6)
    config = TransferConfig(source=[str(src)], robot="arm1-stop", task="euclid", budget=300,
                            updates=10, eval_episodes=2, classifier_warmup=0,
                            classifier_noise=0.0, device="cpu")
    run = TransferRun(config, 0, RunDirectory.create(tmp_path / "run"), progress=False)
    s = run.source
    for i in range(300):
        shifted = s.next_obs[i].clone()
        shifted[6:8] += 5.0
        run.target_buffer.add(s.obs[i], s.action[i], 0.0, shifted, False)
    run.classifiers.observe_target(300)
    from rc_offline.transfer.seeds import lockstep

    for _ in range(300):  # the classifiers' step asks for its update: answer it here
        lockstep([run._update_classifiers()], None)
    first, second = run._dynamics_check(), run._dynamics_check()
    assert first["acc_sas_clean"] > 0.98 and abs(first["dyn_rank_corr"]) < 0.2
    err = capsys.readouterr().err
    assert err.count("domain classifiers saturated") == 1 and second == first
    summary = run._final_dynamics_diagnostics()
    assert summary["saturated_during_run"] is True
