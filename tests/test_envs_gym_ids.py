"""Every world as a Gymnasium id: ``rc_offline/World-v0`` for any cards, one id per shipped
robot card, both checkers, ``make_vec`` against single worlds, the single world's own path
against the batched stepper, and ``rc-offline worlds``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import rc_offline  # noqa: F401  (registers the ids)
from rc_offline import cards
from rc_offline.cards import list_cards
from rc_offline.cli import main
from rc_offline.envs import ids
from rc_offline.envs.layout import REACHER_EPISODE_STEPS, layout_of
from rc_offline.envs.locomotion import EPISODE_STEPS, BatchedLocomotionWorlds, LocomotionWorld
from rc_offline.envs.vector import WorldVectorEnv


@pytest.fixture(autouse=True)
def _quiet_mujoco_log(tmp_path, monkeypatch):
    """Compiling HalfCheetah's XML, MuJoCo logs the ``settotalmass`` deprecation to
    MUJOCO_LOG.TXT in the working directory."""
    monkeypatch.chdir(tmp_path)


# -- the ids ---------------------------------------------------------------------------------
def test_generic_id_makes_a_shifted_world_by_name_or_path(tmp_path):
    env = gym.make("rc_offline/World-v0", robot="halfcheetah-gravity-0.5",
                   task="halfcheetah-forward")
    np.testing.assert_allclose(env.unwrapped.model.opt.gravity, [0.0, 0.0, -4.905])
    assert env.spec.max_episode_steps == EPISODE_STEPS
    assert env.reset(seed=0)[0].shape == (17,)

    card = tmp_path / "cheetah-quarter-gravity.yaml"  # a card no one shipped: by its path
    card.write_text(yaml.safe_dump({"name": "cheetah-quarter-gravity", "description": "t",
                                    "base": "HalfCheetah-v5", "gravity_scale": 0.25}))
    env = gym.make("rc_offline/World-v0", robot=str(card), task="halfcheetah-forward",
                   episode_steps=5)
    np.testing.assert_allclose(env.unwrapped.model.opt.gravity, [0.0, 0.0, -9.81 / 4])
    env.reset(seed=0)
    flags = [env.step(env.action_space.sample())[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]

    reacher = gym.make("rc_offline/World-v0", robot="arm2", task="manhattan")
    assert reacher.spec.max_episode_steps == REACHER_EPISODE_STEPS
    assert reacher.unwrapped.robot.name == "arm2"


def test_every_shipped_robot_card_has_an_id_with_its_worlds_time_limit():
    registered = {k for k in gym.registry if k.startswith("rc_offline/")}
    card_ids = [w for w in ids.world_ids(rc_offline.ENV_IDS) if w.max_episode_steps is not None]
    assert {w.kwargs["robot"] for w in card_ids} == set(list_cards("robots"))
    assert registered == {w.id for w in ids.world_ids(rc_offline.ENV_IDS)}
    for world in card_ids:
        layout = layout_of(cards.load_robot(world.kwargs["robot"]),
                           cards.load_task(world.kwargs["task"]))
        assert gym.spec(world.id).max_episode_steps == layout.episode_steps, world.id
    names = {w.id: (w.kwargs["robot"], w.kwargs["task"]) for w in card_ids}
    assert names["rc_offline/HalfCheetah-gravity-0.5-v0"] == ("halfcheetah-gravity-0.5",
                                                              "halfcheetah-forward")
    assert names["rc_offline/Hopper-v5-v0"] == ("hopper-v5", "hopper-forward")
    assert names["rc_offline/Reacher-v5-v0"] == ("reacher-v5", "reacher-v5")
    assert names["rc_offline/Reacher-arm1-broken-v0"] == ("arm1-broken", "euclid")


def test_ids_read_the_cards_folder_and_time_limits_the_worlds_use():
    assert ids.CARDS_DIR == cards.CARDS_DIR
    assert ids.EPISODE_STEPS == {"reacher": REACHER_EPISODE_STEPS, "locomotion": EPISODE_STEPS}


def test_the_ids_line_reader_agrees_with_pyyaml_on_every_shipped_card():
    for path in sorted(cards.CARDS_DIR.glob("*/*.yaml")):
        if path.parent.name not in ("robots", "tasks"):
            continue
        parsed = yaml.safe_load(path.read_text())
        read = ids.top_level_scalars(path.read_text())
        for key in ("name", "base", "reward", *ids._V5_OVERRIDES):
            value = parsed.get(key)
            expected = None if value is None else str(value).lower() if isinstance(value, bool) \
                else str(value)
            assert read.get(key) == expected, (path.name, key)
    quoted = "name: 'x'  # a comment\nbase: \"Hopper-v5\"\nnested:\n  base: no\nreward: ~\n"
    assert ids.top_level_scalars(quoted) == {"name": "x", "base": "Hopper-v5", "nested": None,
                                             "reward": None}


def test_a_shipped_worlds_id_steps_like_the_generic_one():
    shipped = gym.make("rc_offline/Walker2d-gravity-0.5-v0")
    generic = gym.make("rc_offline/World-v0", robot="walker2d-gravity-0.5",
                       task="walker2d-forward")
    np.testing.assert_allclose(shipped.unwrapped.model.opt.gravity, [0.0, 0.0, -4.905])
    np.testing.assert_array_equal(shipped.reset(seed=3)[0], generic.reset(seed=3)[0])
    action = np.full(6, 0.3, np.float32)
    for _ in range(20):
        ours, theirs = shipped.step(action), generic.step(action)
        np.testing.assert_array_equal(ours[0], theirs[0])
        assert ours[1:4] == theirs[1:4]
    short = gym.make("rc_offline/HalfCheetah-v5-v0", max_episode_steps=3)  # Gymnasium's limit
    short.reset(seed=0)
    assert [short.step(np.zeros(6, np.float32))[3] for _ in range(3)] == [False, False, True]


@pytest.mark.parametrize("env_id, kwargs", [
    ("rc_offline/Reacher-arm1-obstacle-v0", {}),
    ("rc_offline/Hopper-gravity-0.5-v0", {}),
    ("rc_offline/World-v0", {"robot": "ant-friction-0.5", "task": "ant-forward"}),
    ("rc_offline/Reacher-v0", {"robot": "arm2", "task": "manhattan"}),
])
def test_gymnasium_and_sb3_check_env(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    sb3_check_env(env, warn=False)  # as a user passes it, wrappers and all


# -- vector envs -------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id, n", [("rc_offline/Hopper-kinematic-medium-v0", 3),
                                       ("rc_offline/Ant-gravity-0.5-v0", 2),
                                       ("rc_offline/Reacher-arm2-v0", 3)])
def test_make_vec_steps_like_single_worlds_for_200_steps_with_resets(env_id, n):
    """Hopper falls every ~20 random steps and the reacher truncates at 50, so 200 steps
    cover several autoresets; Ant covers the stepper's MjData loop, the others its batch."""
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    assert isinstance(vec.unwrapped, WorldVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    singles = [gym.make(env_id) for _ in range(n)]
    assert vec.single_observation_space == singles[0].observation_space
    assert vec.single_action_space == singles[0].action_space
    assert vec.action_space == gym.vector.utils.batch_space(singles[0].action_space, n)

    obs, _ = vec.reset(seed=5)
    np.testing.assert_array_equal(obs, [env.reset(seed=5 + i)[0] for i, env in enumerate(singles)])
    rng = np.random.default_rng(0)
    space, ended, resets = vec.single_action_space, np.zeros(n, bool), 0
    for step in range(200):
        actions = rng.uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)
        obs, reward, terminated, truncated, info = vec.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:  # next-step autoreset: the world resets instead of stepping
                expected = (env.reset()[0], 0.0, False, False)
                resets += 1
            else:
                expected = env.step(actions[i])[:4]
            np.testing.assert_array_equal(obs[i], expected[0], err_msg=f"{step}, {i}")
            assert (reward[i], terminated[i], truncated[i]) == expected[1:], (step, i)
        masks = [v for k, v in info.items() if k.startswith("_")]
        assert all((mask == ~ended).all() for mask in masks) and (masks or ended.all())
        ended = terminated | truncated
    assert resets >= 2 * n, resets


def test_make_vec_seeds_and_time_limit():
    vec = gym.make_vec("rc_offline/HalfCheetah-morph-medium-v0", num_envs=2,
                       vectorization_mode="vector_entry_point", max_episode_steps=4)
    first, _ = vec.reset(seed=[7, 9])
    again, _ = vec.reset(seed=7)  # an int seeds world i with 7 + i
    np.testing.assert_array_equal(first[0], again[0])
    assert not np.array_equal(first[1], again[1])
    truncated = [vec.step(np.zeros((2, 6), np.float32))[3].tolist() for _ in range(5)]
    assert truncated == [[False, False]] * 3 + [[True, True], [False, False]]
    unseeded = gym.make_vec("rc_offline/World-v0", num_envs=2, robot="arm1", task="euclid",
                            vectorization_mode="vector_entry_point")
    obs, _ = unseeded.reset()  # never seeded: each world draws a seed of its own
    assert not np.array_equal(obs[0], obs[1])


def test_make_vec_on_two_threads_gives_the_same_bits():
    make = lambda threads: gym.make_vec(  # noqa: E731
        "rc_offline/Hopper-friction-0.5-v0", num_envs=4, num_threads=threads,
        vectorization_mode="vector_entry_point")
    one, two = make(1), make(2)
    np.testing.assert_array_equal(one.reset(seed=0)[0], two.reset(seed=0)[0])
    actions = np.random.default_rng(3).uniform(-1, 1, (60, 4, 3)).astype(np.float32)
    for a in actions:
        for ours, theirs in zip(one.step(a)[:4], two.step(a)[:4], strict=True):
            np.testing.assert_array_equal(ours, theirs)


# -- the single world's own path against the batched stepper ---------------------------------
@pytest.mark.parametrize("robot, task", [("halfcheetah-friction-0.5", "halfcheetah-backward"),
                                         ("hopper-morph-medium", "hopper-target-speed"),
                                         ("walker2d-kinematic-medium", "walker2d-forward"),
                                         ("ant-gravity-0.5", "ant-forward")])
def test_single_world_steps_bit_for_bit_like_the_batched_stepper(robot, task):
    """The single world steps its own MjData (no batch beneath it): the same observations,
    rewards, flags and signals as world 0 of the batched stepper, across resets."""
    single = LocomotionWorld(robot, task, episode_steps=30)
    batched = BatchedLocomotionWorlds(robot, task, 1, episode_steps=30)
    np.testing.assert_array_equal(single.reset(seed=4)[0], batched.reset([4])[0])
    rng = np.random.default_rng(1)
    low, high = batched.action_low_high
    for _ in range(100):
        action = rng.uniform(low, high).astype(np.float32)
        obs, reward, terminated, truncated, info = single.step(action)
        b_obs, b_reward, b_term, b_trunc, b_signals = batched.step(action[None])
        np.testing.assert_array_equal(obs, b_obs[0])
        assert (reward, terminated, truncated) == (b_reward[0], b_term[0], b_trunc[0])
        assert tuple(info["signals"]) == tuple(b_signals.index(0))
        if terminated or truncated:
            np.testing.assert_array_equal(single.reset()[0], batched.reset_worlds([0])[0])


@pytest.mark.parametrize("robot, task", [("ant-friction-0.5", "ant-forward"),
                                         ("hopper-v5", "hopper-forward")])
def test_single_world_resumes_bit_for_bit_from_its_checkpoint(robot, task):
    """What a resumed transfer's budgeted target world relies on (transfer/budget.py)."""
    world, resumed = LocomotionWorld(robot, task), LocomotionWorld(robot, task)
    world.reset(seed=2)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (17, world.action_space.shape[0]))
    for a in actions[:7]:
        world.step(a.astype(np.float32))
    resumed.restore_checkpoint_state(world.checkpoint_state())
    for a in actions[7:]:
        ours, theirs = world.step(a.astype(np.float32)), resumed.step(a.astype(np.float32))
        np.testing.assert_array_equal(ours[0], theirs[0])
        assert ours[1:4] == theirs[1:4] and tuple(ours[4]["signals"]) == tuple(theirs[4]["signals"])


# -- rc-offline worlds ---------------------------------------------------------------------------
def test_worlds_command_lists_every_registered_id(capsys):
    assert main(["worlds"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert set(listed) == {k for k in gym.registry if k.startswith("rc_offline/")}
    assert listed[:2] == list(rc_offline.ENV_IDS)


def test_a_listing_cut_short_by_its_reader_is_no_error():
    """``rc-offline worlds | head -1``: the reader left before the listing was written; no
    traceback, exit 0."""
    import os
    import subprocess
    import sys

    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line: every write meets EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "rc_offline.cli", "worlds"], stdout=write,
                              stderr=subprocess.PIPE, timeout=60)
    finally:
        os.close(write)
    err = proc.stderr.decode()
    assert proc.returncode == 0 and "Traceback" not in err, err
