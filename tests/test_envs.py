"""Worlds: Gymnasium equivalence, batching, seeding, card validation, reward formulas."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rc_offline.envs  # noqa: F401  (registers rc_offline/Reacher-v0)
from rc_offline.cards import list_cards, load_robot, load_task
from rc_offline.config import read_yaml
from rc_offline.envs.mjcf import build_model, can_collide, capsule_volume, sphere_volume
from rc_offline.envs.tasks import (
    relabel_goal,
    relabel_transitions,
    rotate_about_base,
    task_reward,
)
from rc_offline.envs.world import BatchedWorlds, ReacherWorld
from rc_offline.errors import RcOfflineError

ROBOTS = ["reacher-v5", "arm1", "arm2", "human"]
TASKS = ["reacher-v5", "euclid", "manhattan"]


def test_shipped_cards_listed():
    assert set(ROBOTS) <= set(list_cards("robots"))
    assert {"euclid", "manhattan", "reacher-v5"} <= set(list_cards("tasks"))


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("task", TASKS)
def test_check_env_every_world(robot, task):
    env = gym.make("rc_offline/Reacher-v0", robot=robot, task=task).unwrapped
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (10,)


def test_reacher_v5_card_reproduces_gymnasium():
    ours = ReacherWorld("reacher-v5", "reacher-v5")
    theirs = gym.make("Reacher-v5").unwrapped
    rng = np.random.default_rng(0)
    for seed in range(3):
        o1, _ = ours.reset(seed=seed)
        o2, _ = theirs.reset(seed=seed)
        np.testing.assert_allclose(o1, o2, atol=1e-6, rtol=0)
        for _ in range(50):
            action = rng.uniform(-1, 1, 2)
            o1, r1, *_ = ours.step(action)
            o2, r2, *_ = theirs.step(action)
            np.testing.assert_allclose(o1, o2, atol=1e-6, rtol=0)
            assert abs(r1 - r2) < 1e-6


def test_batched_equals_sequential():
    n, rng = 5, np.random.default_rng(1)
    batched = BatchedWorlds("arm2", "manhattan", n)
    seeds = [11, 12, 13, 14, 15]
    ob = batched.reset(seeds)
    singles = [ReacherWorld("arm2", "manhattan") for _ in range(n)]
    os_ = np.stack([w.reset(seed=s)[0] for w, s in zip(singles, seeds, strict=True)])
    np.testing.assert_array_equal(ob, os_)
    for t in range(50):
        actions = rng.uniform(-1, 1, (n, 2))
        ob, rb, _, tb = batched.step(actions)
        steps = [w.step(a) for w, a in zip(singles, actions, strict=True)]
        np.testing.assert_array_equal(ob, np.stack([s[0] for s in steps]))
        np.testing.assert_array_equal(rb, np.array([s[1] for s in steps]))
        assert tb.all() == (t == 49) == steps[0][3]


def test_same_seed_same_trajectory_and_different_seed_differs():
    def run(seed):
        w = ReacherWorld("arm1", "euclid")
        obs = [w.reset(seed=seed)[0]]
        for _ in range(20):
            obs.append(w.step(np.array([0.3, -0.2]))[0])
        return np.stack(obs)

    np.testing.assert_array_equal(run(3), run(3))
    assert np.abs(run(3) - run(4)).max() > 1e-3


@pytest.mark.parametrize("robot", ["arm1", "arm2", "human"])
def test_body_masses_are_density_times_volume(robot):
    card = load_robot(robot)
    model = build_model(card)
    r = card.link_radius
    expected = {
        "body0": card.density * capsule_volume(r, card.link_lengths[0]),
        "body1": card.density * capsule_volume(r, card.link_lengths[1]),
        "fingertip": card.density * sphere_volume(r),
    }
    for body, mass in expected.items():
        assert model.body_mass[model.body(body).id] == pytest.approx(mass, rel=1e-9)


def _joint_trajectory(robot: str, actions: np.ndarray) -> np.ndarray:
    world = ReacherWorld(robot, "euclid")
    world.reset(seed=0)
    world.set_state(np.array([0.0, 0.5, 0.1, 0.1]), np.zeros(4))
    qs = []
    for a in actions:
        world.step(a)
        qs.append(world.data.qpos[:2].copy())
    return np.stack(qs)


def test_dynamics_gap_is_real():
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    gap = np.abs(_joint_trajectory("arm1", actions) - _joint_trajectory("arm2", actions)).max()
    # Density alone in Reacher-v5 moves a 50-step trajectory by < 0.05 rad (SPEC §2).
    assert gap > 0.5, f"arm1 vs arm2 joint trajectories differ by only {gap:.3f} rad"


@pytest.mark.parametrize("robot", ["arm1", "arm2", "human", "reacher-v5"])
def test_worlds_are_symmetric_about_the_base_joint(robot):
    """A transition turned about the base is one the robot really makes (what the rotate
    relabelling relies on): step a world and its turned copy with the same actions."""
    rng = np.random.default_rng(1)
    angle = 2.3
    goal = np.array([0.08, 0.05])
    turned_goal = np.array([[math.cos(angle), -math.sin(angle)],
                            [math.sin(angle), math.cos(angle)]]) @ goal
    worlds = [ReacherWorld(robot, "euclid"), ReacherWorld(robot, "euclid")]
    for world, q0, g in zip(worlds, (0.4, 0.4 + angle), (goal, turned_goal), strict=True):
        world.reset(seed=0)
        world.set_state(np.array([q0, 2.5, *g]), np.array([1.0, -2.0, 0.0, 0.0]))
    worst = 0.0
    for action in rng.uniform(-1, 1, (50, 2)):  # q1 starts near its 3.0 limit: limits too
        obs, *_ = worlds[0].step(action)
        turned, *_ = worlds[1].step(action)
        worst = max(worst, float(np.abs(rotate_about_base(obs, angle) - turned).max()))
    assert worst < 1e-6, f"{robot}: turned world drifts {worst:.2e} from the turned observation"


def test_rotate_relabelling_points_the_goal_and_keeps_its_distance():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 10))
    q0 = rng.uniform(-3, 3, 64)
    obs[:, 0], obs[:, 2] = np.cos(q0), np.sin(q0)
    nxt = obs + 0.01 * rng.normal(size=obs.shape)
    nxt[:, 0], nxt[:, 2] = np.cos(q0 + 0.05), np.sin(q0 + 0.05)
    nxt[:, 4:6] = obs[:, 4:6]  # goals do not move
    goals = rng.normal(size=(64, 2))
    new_obs, new_next = relabel_transitions(obs, nxt, goals, rotate=True)
    direction = new_obs[:, 4:6] / np.linalg.norm(new_obs[:, 4:6], axis=1, keepdims=True)
    np.testing.assert_allclose(direction, goals / np.linalg.norm(goals, axis=1, keepdims=True),
                               atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(new_obs[:, 4:6], axis=1),
                               np.linalg.norm(obs[:, 4:6], axis=1), atol=1e-12)
    np.testing.assert_array_equal(new_next[:, 4:6], new_obs[:, 4:6])
    for a in (new_obs, new_next):  # still a unit (cos q0, sin q0) pair; q1, velocities kept
        np.testing.assert_allclose(a[:, 0] ** 2 + a[:, 2] ** 2, 1.0, atol=1e-12)
    for before, after in ((obs, new_obs), (nxt, new_next)):
        np.testing.assert_array_equal(after[:, [1, 3, 6, 7]], before[:, [1, 3, 6, 7]])
        np.testing.assert_allclose(np.linalg.norm(after[:, 8:10], axis=1),
                                   np.linalg.norm(before[:, 8:10], axis=1), atol=1e-12)
    goal_only, _ = relabel_transitions(obs, nxt, goals, rotate=False)
    np.testing.assert_array_equal(goal_only[:, 4:6], goals)


def test_reward_formulas_by_hand():
    euclid, manhattan = load_task("euclid"), load_task("manhattan")
    obs = np.zeros(10)
    nxt = np.zeros(10)
    nxt[8:10] = [0.03, -0.04]
    a = np.array([0.5, -1.0])
    assert task_reward(euclid, obs, a, nxt) == pytest.approx(-0.05 - 0.05 * 1.25)
    assert task_reward(manhattan, obs, a, nxt) == pytest.approx(-0.07 - 0.05 * 1.25)


def test_relabel_goal_keeps_fingertip():
    obs = np.arange(10, dtype=float) / 10
    out = relabel_goal(obs, np.array([0.05, -0.1]))
    np.testing.assert_allclose(out[8:10] + out[4:6], obs[8:10] + obs[4:6])
    np.testing.assert_allclose(out[[0, 1, 2, 3, 6, 7]], obs[[0, 1, 2, 3, 6, 7]])


@pytest.mark.parametrize("task", ["euclid", "manhattan"])
def test_goals_reachable_by_every_robot(task):
    card = load_task(task)
    for robot in ROBOTS:
        r = load_robot(robot)
        l0, l1 = r.link_lengths[0], r.link_lengths[1] + r.fingertip_offset
        assert abs(l0 - l1) < card.goals.r_min and card.goals.r_max < l0 + l1, robot
    world = ReacherWorld("arm1", task)
    lo, hi = math.radians(card.goals.angle_min_deg), math.radians(card.goals.angle_max_deg)
    for seed in range(50):
        goal = world.reset(seed=seed)[0][4:6]
        radius, angle = np.hypot(*goal), math.atan2(goal[1], goal[0])
        angle = angle if angle >= lo else angle + 2 * math.pi
        assert card.goals.r_min <= radius <= card.goals.r_max and lo <= angle <= hi


def _write_card(tmp_path, **changes):
    data = read_yaml(load_robot.__globals__["CARDS_DIR"] / "robots" / "arm1.yaml")
    data.update(changes)
    path = tmp_path / "bad.yaml"
    import yaml

    path.write_text(yaml.safe_dump({k: v for k, v in data.items() if v is not None}))
    return path


@pytest.mark.parametrize("changes, message", [
    ({"density": -1.0}, "field 'density' must be > 0.0"),
    ({"armature": None}, "missing field 'armature'"),
    ({"densty": 3.0}, "unknown field 'densty' (did you mean 'density'"),
    ({"link_lengths": [0.1]}, "field 'link_lengths' must have 2 entries"),
    ({"gear": "strong"}, "field 'gear' must be a number"),
])
def test_bad_robot_card_one_line_error(tmp_path, changes, message):
    path = _write_card(tmp_path, **changes)
    with pytest.raises(RcOfflineError) as err:
        load_robot(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text and message in text


def test_unknown_card_name_suggests():
    with pytest.raises(RcOfflineError, match="did you mean 'arm1'"):
        load_robot("armm1")


def test_invalid_yaml_names_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\n  bad: [\n")
    with pytest.raises(RcOfflineError, match="broken.yaml: not valid YAML at line"):
        load_robot(path)


def test_model_compiles_for_every_robot():
    for robot in ROBOTS:
        model = build_model(load_robot(robot))
        assert model.nq == 4 and model.nu == 2
        assert mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_QPOS) == 4


def test_collision_detection_is_off_only_when_nothing_can_collide():
    for name in ("reacher-v5", "arm1", "arm2", "human"):
        model = build_model(load_robot(name))
        assert not can_collide(model), name
        assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT, name
    touching = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='.1'/><body><freejoint/><geom size='.1'/></body>"
        "</worldbody></mujoco>")
    assert can_collide(touching)
