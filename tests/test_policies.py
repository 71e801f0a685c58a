"""Behaviour policies and evaluation: the expert is far above trivial policies, and the
arm1 expert driving arm2 loses clearly against arm2's own (the dynamics gap)."""

from __future__ import annotations

import numpy as np
import pytest

from rc_offline.envs.evaluation import evaluate, references
from rc_offline.envs.policies import make_policy
from rc_offline.envs.rollout import mixture_counts, rollout_transitions
from rc_offline.envs.tasks import task_reward


@pytest.mark.parametrize("robot, task", [("arm1", "euclid"), ("arm2", "manhattan"),
                                         ("reacher-v5", "reacher-v5")])
def test_expert_far_above_trivial_policies(robot, task):
    ref = references(robot, task)
    # recorded: arm1/euclid expert -1.10, random -10.40, zero -7.60 (50 eval episodes)
    assert ref.expert - ref.floor > 0.5 * abs(ref.floor), ref
    result = evaluate(make_policy("expert", robot, task), robot, task)
    assert result.success_rate >= 0.9


@pytest.mark.parametrize("task", ["euclid", "manhattan"])
def test_arm1_expert_loses_on_arm2(task):
    ref = references("arm2", task)
    foreign = evaluate(make_policy("expert", "arm1", task), "arm2", task)
    own = evaluate(make_policy("expert", "arm2", task), "arm2", task)
    # recorded: normalised 73 (euclid) / 83 (manhattan); success 0.0 vs 1.0
    assert ref.score(foreign.mean_return) < 90
    assert foreign.success_rate < 0.2 and own.success_rate > 0.9


def test_human_like_reaches_imperfectly():
    result = evaluate(make_policy("human-like", "human", "euclid"), "human", "euclid")
    expert = evaluate(make_policy("expert", "human", "euclid"), "human", "euclid")
    assert 0.5 < result.success_rate <= 1.0
    assert result.mean_return < expert.mean_return


def test_mixture_counts_exact():
    counts = mixture_counts(7)
    assert sum(counts.values()) == 7 and counts["expert"] >= counts["random"]


def test_rollout_transitions_layout_and_rewards():
    tr = rollout_transitions("arm1", "euclid", "mixed", 6, seed=3, batch=4)
    assert len(tr) == 300 and tr.num_episodes == 6
    assert tr.truncated.reshape(6, 50)[:, -1].all() and not tr.truncated.reshape(6, 50)[:, :-1].any()
    assert not tr.done.any()
    from rc_offline.cards import load_task

    recomputed = task_reward(load_task("euclid"), tr.observation, tr.action, tr.next_observation)
    np.testing.assert_allclose(recomputed, tr.reward, atol=1e-12)
    np.testing.assert_array_equal(tr.observation[1:50], tr.next_observation[:49])
    again = rollout_transitions("arm1", "euclid", "mixed", 6, seed=3, batch=4)
    np.testing.assert_array_equal(tr.observation, again.observation)
