"""Reward compensation: domain classifiers (Δr_dyn), task rewards (Δr_task), reward model."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rc_offline.cards import load_task
from rc_offline.compensation import (
    ClassifierConfig,
    DomainClassifiers,
    RewardModel,
    alpha_scale,
    combined_reward,
    delta_r_task,
    delta_r_task_learned,
    relabel_goals,
)
from rc_offline.envs.tasks import GOAL, ROBOT_STATE, TIP_MINUS_GOAL
from rc_offline.envs.world import BatchedWorlds

torch.set_num_threads(1)


class Rollout(NamedTuple):
    observation: np.ndarray
    action: np.ndarray
    next_observation: np.ndarray
    reward: np.ndarray


def rollout(episodes: int, seed: int, robot: str = "arm1", task: str = "euclid",
            steps: int = 50) -> Rollout:
    """Uniform-random-action transitions from real MuJoCo worlds (float32)."""
    rng = np.random.default_rng(seed)
    worlds = BatchedWorlds(robot, task, episodes, episode_steps=steps)
    obs = worlds.reset(seed * 1000 + np.arange(episodes))
    cols: list[tuple] = []
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, (episodes, 2))
        next_obs, reward, _, _ = worlds.step(action)
        cols.append((obs, action, next_obs, reward))
        obs = next_obs
    return Rollout(*(np.concatenate([c[k] for c in cols]).astype(np.float32)
                     for k in range(4)))


def columns(t: Rollout):
    return tuple(torch.as_tensor(x) for x in (t.observation, t.action, t.next_observation))


def train(clf: DomainClassifiers, src, tgt, steps: int, batch: int = 128, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    m = {}
    for _ in range(steps):
        i = torch.randint(src[0].shape[0], (batch,), generator=g)
        j = torch.randint(tgt[0].shape[0], (batch,), generator=g)
        m = clf.update(*(x[i] for x in src), *(x[j] for x in tgt))
    return m


@pytest.fixture(scope="module")
def arm_data():
    return {"arm1_a": columns(rollout(40, seed=1, robot="arm1")),
            "arm1_b": columns(rollout(40, seed=2, robot="arm1")),
            "arm2": columns(rollout(40, seed=3, robot="arm2"))}


def test_delta_r_dynamics_is_the_four_term_log_odds_of_the_logits(arm_data):
    torch.manual_seed(0)
    clf = DomainClassifiers(config=ClassifierConfig(noise_std=0.1))
    train(clf, arm_data["arm1_a"], arm_data["arm2"], steps=20)
    obs, act, nxt = arm_data["arm1_a"]
    delta = clf.delta_r_dynamics(obs, act, nxt)
    x_sa = torch.cat([obs[:, ROBOT_STATE], act], -1)
    x_sas = torch.cat([obs[:, ROBOT_STATE], act, nxt[:, ROBOT_STATE]], -1)
    with torch.no_grad():
        # the networks are stacked over seeds: [0] is the only one
        ls_sa, ls_sas = (F.log_softmax(clf.q_sa(x_sa)[0], -1),
                         F.log_softmax(clf.q_sas(x_sas)[0], -1))
    by_hand = (ls_sas[:, 1] - ls_sas[:, 0]) - (ls_sa[:, 1] - ls_sa[:, 0])
    assert delta.shape == (obs.shape[0],)
    assert torch.allclose(delta, by_hand, atol=1e-6, rtol=0)
    # numpy input gives the same answer
    np_delta = clf.delta_r_dynamics(obs.numpy(), act.numpy(), nxt.numpy())
    assert torch.allclose(np_delta, delta, atol=1e-6, rtol=0)


def test_identical_domains_give_near_zero_correction_different_ones_do_not(arm_data):
    """arm1 vs arm1 (different seeds): |Δr_dyn| ~ 0. arm1 vs arm2: source Δr_dyn ~ -KL < 0."""
    out = {}
    for name in ("arm1_b", "arm2"):
        torch.manual_seed(0)
        clf = DomainClassifiers(config=ClassifierConfig(noise_std=0.1, lr=1e-3))
        train(clf, arm_data["arm1_a"], arm_data[name], steps=300)
        out[name] = (clf.delta_r_dynamics(*arm_data["arm1_a"]),
                     clf.delta_r_dynamics(*arm_data[name]))
    same_src, _ = out["arm1_b"]
    diff_src, diff_tgt = out["arm2"]
    # not exactly 0: 2000 samples per domain, the classifiers fit some sampling noise
    assert same_src.abs().mean() < 0.25, same_src.abs().mean()
    assert diff_src.mean() < -0.5, diff_src.mean()  # ~ -KL(source || target) on source data
    assert diff_tgt.mean() > diff_src.mean() + 1.0
    assert diff_src.abs().mean() > 5 * same_src.abs().mean()


def test_separable_toy_data_loss_goes_below_double_softmax_floor():
    torch.manual_seed(0)
    n = 256
    src_obs = torch.randn(n, 10)
    tgt_obs = torch.randn(n, 10)
    src_obs[:, 6] = -2.0  # joint velocity feature: a robot-state column
    tgt_obs[:, 6] = 2.0
    act = torch.rand(n, 2) * 2 - 1
    clf = DomainClassifiers(config=ClassifierConfig(noise_std=0.1, lr=1e-3))
    for _ in range(300):
        m = clf.update(src_obs, act, src_obs, tgt_obs, act, tgt_obs)
    # a second softmax on probabilities floors the 2-class CE at ~0.313 per classifier
    assert float(m["loss_sa"]) < 0.05 and float(m["loss_sas"]) < 0.05, m
    assert float(m["acc_sa"]) == 1.0 and float(m["acc_sas"]) == 1.0


def test_noise_only_during_training(arm_data):
    torch.manual_seed(0)
    clf = DomainClassifiers(config=ClassifierConfig(noise_std=0.5))
    obs, act, nxt = (x[:64] for x in arm_data["arm1_a"])
    seen: list[torch.Tensor] = []
    # the stacked network sees (seeds, B, features): [0] is the only seed's input
    hook = clf.q_sa.register_forward_hook(lambda mod, inp, out: seen.append(inp[0][0].clone()))
    d1 = clf.delta_r_dynamics(obs, act, nxt)
    d2 = clf.delta_r_dynamics(obs, act, nxt)
    clean_sa, _ = clf.inputs(obs, act, nxt)
    assert torch.equal(d1, d2)
    assert torch.equal(seen[0], clean_sa) and torch.equal(seen[1], clean_sa)
    clf.update(obs, act, nxt, obs, act, nxt)
    hook.remove()
    noisy = seen[2]
    assert noisy.shape == (128, clean_sa.shape[1])
    diff = noisy - torch.cat([clean_sa, clean_sa])
    assert diff.std().item() == pytest.approx(0.5, rel=0.1)  # the configured input noise
    # the correction is still noise-free after training
    assert torch.equal(clf.delta_r_dynamics(obs, act, nxt), clf.delta_r_dynamics(obs, act, nxt))


def test_clipping_is_off_by_default_and_reported_when_on(arm_data):
    torch.manual_seed(0)
    cfg = ClassifierConfig(noise_std=0.0)
    clf = DomainClassifiers(config=cfg)
    train(clf, arm_data["arm1_a"], arm_data["arm2"], steps=200)
    raw, info = clf.delta_r_dynamics(*arm_data["arm1_a"], with_metrics=True)
    assert float(info["clip_fraction"]) == 0.0
    clip = float(raw.abs().median())
    clf.config.clip = clip
    clipped, info = clf.delta_r_dynamics(*arm_data["arm1_a"], with_metrics=True)
    assert clipped.abs().max() <= clip + 1e-6
    assert float(info["clip_fraction"]) == pytest.approx(float((raw.abs() > clip).float().mean()))
    assert 0.3 < float(info["clip_fraction"]) < 0.7


def test_warm_up_counts_target_transitions():
    clf = DomainClassifiers(config=ClassifierConfig(min_target_transitions=100))
    assert not clf.warmed_up
    clf.observe_target(60)
    assert not clf.warmed_up
    clf.observe_target(40)
    assert clf.warmed_up


def test_default_features_exclude_the_goal(arm_data):
    """Relabelling goals must not change Δr_dyn with the default (robot-state) features."""
    torch.manual_seed(0)
    clf = DomainClassifiers()
    train(clf, arm_data["arm1_a"], arm_data["arm2"], steps=5)
    obs, act, nxt = arm_data["arm1_a"]
    r_obs, r_nxt, _ = relabel_goals(obs, nxt, "manhattan", np.random.default_rng(0))
    assert torch.equal(clf.delta_r_dynamics(obs, act, nxt), clf.delta_r_dynamics(r_obs, act, r_nxt))


def by_hand_reward(card, act: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    vec = next_obs[:, 8:10]  # reward_from: next_state in both shipped cards
    dist = np.sqrt((vec**2).sum(-1)) if card.metric == "euclid" else np.abs(vec).sum(-1)
    return -card.distance_weight * dist - card.control_weight * (act**2).sum(-1)


def test_delta_r_task_matches_the_card_formulas():
    t = rollout(4, seed=0, robot="arm1", task="euclid")
    euclid, manhattan = load_task("euclid"), load_task("manhattan")
    assert euclid.reward_from == manhattan.reward_from == "next_state"
    expected = (by_hand_reward(manhattan, t.action, t.next_observation)
                - by_hand_reward(euclid, t.action, t.next_observation))
    got = delta_r_task("euclid", "manhattan", t.observation, t.action, t.next_observation)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    assert np.abs(expected).mean() > 1e-3  # L1 >= L2: a real correction
    # the env's own reward is the source formula, so r_src + Δr_task = r_tgt by hand
    np.testing.assert_allclose(t.reward + got,
                               by_hand_reward(manhattan, t.action, t.next_observation), atol=1e-5)
    got_t = delta_r_task(euclid, manhattan, *(torch.as_tensor(x) for x in
                                              (t.observation, t.action, t.next_observation)))
    np.testing.assert_allclose(got_t.numpy(), expected, atol=1e-6)
    assert np.all(delta_r_task("euclid", "euclid", t.observation, t.action,
                               t.next_observation) == 0)


def test_relabel_goals_draws_target_goals_and_keeps_the_robot():
    t = rollout(2, seed=0, robot="arm1", task="euclid")
    obs, nxt = t.observation, t.next_observation
    r_obs, r_nxt, goals = relabel_goals(obs, nxt, "manhattan", np.random.default_rng(0))
    card = load_task("manhattan").goals
    radius = np.linalg.norm(goals, axis=-1)
    angle = np.degrees(np.arctan2(goals[:, 1], goals[:, 0])) % 360
    assert np.all((radius >= card.r_min - 1e-6) & (radius <= card.r_max + 1e-6))
    assert np.all((angle >= card.angle_min_deg - 1e-4) & (angle <= card.angle_max_deg + 1e-4))
    np.testing.assert_allclose(r_obs[:, GOAL], r_nxt[:, GOAL])  # one goal per transition
    for a, b in ((obs, r_obs), (nxt, r_nxt)):
        np.testing.assert_allclose(a[:, ROBOT_STATE], b[:, ROBOT_STATE])
        np.testing.assert_allclose(a[:, TIP_MINUS_GOAL] + a[:, GOAL],
                                   b[:, TIP_MINUS_GOAL] + b[:, GOAL], atol=1e-6)  # same tip
    assert r_obs.dtype == obs.dtype


def test_reward_model_fits_target_rewards():
    torch.manual_seed(0)
    train_t = rollout(20, seed=0, robot="arm2", task="manhattan")
    test_t = rollout(4, seed=9, robot="arm2", task="manhattan")
    model = RewardModel()
    m = model.fit(train_t.observation, train_t.action, train_t.next_observation,
                  train_t.reward, steps=800, generator=torch.Generator().manual_seed(0))
    assert math.isfinite(float(m["reward_model_loss"]))
    pred = model.predict(test_t.observation, test_t.action, test_t.next_observation).numpy()
    resid = ((pred - test_t.reward) ** 2).mean()
    r2 = 1 - resid / test_t.reward.var()
    assert r2 > 0.88, r2
    # learned Δr_task against the exact one
    exact = delta_r_task("euclid", "manhattan", test_t.observation, test_t.action,
                         test_t.next_observation)
    learned = delta_r_task_learned(model, "euclid", test_t.observation, test_t.action,
                                   test_t.next_observation).numpy()
    assert np.sqrt(((learned - exact) ** 2).mean()) < 0.5 * np.sqrt((exact**2).mean()) + 0.02


def test_combined_reward_and_alpha_scale():
    r = torch.tensor([1.0, -2.0])
    dd, dt = torch.tensor([0.5, -0.5]), torch.tensor([-1.0, 3.0])
    assert torch.equal(combined_reward(r, dd, dt), torch.tensor([0.5, 0.5]))
    assert torch.equal(combined_reward(r, dd, dt, w_dyn=2.0, w_task=0.0),
                       torch.tensor([2.0, -3.0]))
    assert torch.equal(combined_reward(r, None, None), r)
    assert torch.equal(alpha_scale(dd, theta=0.0), torch.ones(2))
    assert torch.allclose(alpha_scale(dt, theta=0.5, scale=2.0), torch.tensor([1.25, 1.75]))
    with pytest.raises(ValueError):
        alpha_scale(dt, theta=1.0, scale=0.0)
