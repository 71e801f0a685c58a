"""Gymnasium MuJoCo v5 locomotion robots as cards: exactness against Gymnasium, ODRL's shifts
read back from the compiled model, one-line refusals, rewards from recorded signals, and the
batched stepper."""

from __future__ import annotations

import dataclasses
import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
import yaml

from rc_offline.base_models import BASE_MODELS
from rc_offline.base_models.mjspec import reference_model
from rc_offline.cards import (
    BaseModelCard,
    LocomotionTaskCard,
    card_dict,
    list_cards,
    load_robot,
    load_task,
    robot_from_dict,
    task_from_dict,
)
from rc_offline.envs.locomotion import (
    BatchedLocomotionWorlds,
    LocomotionSignals,
    LocomotionWorld,
    build_locomotion_model,
    locomotion_reward,
)
from rc_offline.errors import RcOfflineError

UNSHIFTED = {"HalfCheetah-v5": ("halfcheetah-v5", "halfcheetah-forward"),
             "Hopper-v5": ("hopper-v5", "hopper-forward"),
             "Walker2d-v5": ("walker2d-v5", "walker2d-forward"),
             "Ant-v5": ("ant-v5", "ant-forward")}
ODRL_MEDIUM = [f"{r}-{s}" for r in ("halfcheetah", "hopper", "walker2d")
               for s in ("gravity-0.5", "friction-0.5", "kinematic-medium", "morph-medium")] + [
    "ant-gravity-0.5", "ant-friction-0.5"]  # ODRL's ant kinematic and morph levels: not built


@pytest.fixture
def gym_make(tmp_path, monkeypatch):
    """``gymnasium.make`` run from ``tmp_path``: compiling HalfCheetah's XML, MuJoCo logs the
    ``settotalmass`` deprecation to MUJOCO_LOG.TXT in the working directory."""
    monkeypatch.chdir(tmp_path)
    return gym.make


# -- exactness against Gymnasium ---------------------------------------------------------------
@pytest.mark.parametrize("base", list(UNSHIFTED))
def test_unshifted_card_steps_exactly_like_gymnasium(base, gym_make):
    """1000 random steps from the same seed; after a termination or truncation both reset
    without a seed, continuing their seed streams (Hopper and Walker2d fall every ~20 steps,
    so this covers ~45 episodes and their reset draws).

    Tolerance: none, the arrays are equal. The compiled model is Gymnasium's array for
    array, the MuJoCo calls are the same in the same order on the same MjData fields, and
    the numpy arithmetic follows Gymnasium's order and dtypes (the float32 control cost)."""
    robot, task = UNSHIFTED[base]
    theirs, ours = gym_make(base), LocomotionWorld(robot, task)
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    obs_theirs, _ = theirs.reset(seed=7)
    obs_ours, _ = ours.reset(seed=7)
    np.testing.assert_array_equal(obs_ours, obs_theirs)
    rng = np.random.default_rng(0)
    ends = 0
    for step in range(1000):
        action = rng.uniform(theirs.action_space.low, theirs.action_space.high).astype(np.float32)
        o_t, r_t, term_t, trunc_t, _ = theirs.step(action)
        o_o, r_o, term_o, trunc_o, info = ours.step(action)
        np.testing.assert_array_equal(o_o, o_t, err_msg=f"step {step}")
        assert (r_o, term_o, trunc_o) == (r_t, term_t, trunc_t), step
        assert isinstance(info["signals"], LocomotionSignals)
        if term_t or trunc_t:
            ends += 1
            np.testing.assert_array_equal(ours.reset()[0], theirs.reset()[0])
    assert ends >= (10 if base in ("Hopper-v5", "Walker2d-v5") else 0), ends


def test_time_limit_truncates_apart_from_termination():
    world = LocomotionWorld("halfcheetah-v5", "halfcheetah-forward", episode_steps=3)
    world.reset(seed=0)
    flags = [world.step(np.zeros(6, np.float32))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    hopper = LocomotionWorld("hopper-v5", "hopper-forward")
    hopper.reset(seed=0)
    for _ in range(200):  # full torque on every joint: it falls long before 1000 steps
        _, _, terminated, truncated, info = hopper.step(np.ones(3, np.float32))
        if terminated:
            break
    assert terminated and not truncated and not info["signals"].healthy


# -- the shifts, read back from the compiled model --------------------------------------------
MASS_DERIVED = {"body_mass", "body_inertia", "body_subtreemass", "body_invweight0",
                "dof_invweight0", "dof_M0", "actuator_acc0", "stat.meaninertia",
                "stat.meanmass"}
GEOMETRY = MASS_DERIVED | {"body_pos", "body_ipos", "body_iquat", "body_sameframe",
                           "geom_pos", "geom_quat", "geom_size", "geom_aabb", "geom_rbound",
                           "geom_sameframe", "bvh_aabb", "cam_poscom0", "light_poscom0",
                           "dof_length", "stat.meansize"}


def _arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {n: getattr(model, n) for n in dir(model)
           if not n.startswith("_") and isinstance(getattr(model, n), np.ndarray)}
    for group in ("opt", "stat"):
        obj = getattr(model, group)
        out |= {f"{group}.{n}": np.asarray(getattr(obj, n)) for n in dir(obj)
                if not n.startswith("_") and isinstance(getattr(obj, n), float | int | np.ndarray)}
    return out


def _changed(model: mujoco.MjModel, base: str) -> set[str]:
    ours, ref = _arrays(model), _arrays(reference_model(base))
    return {k for k in ref if not np.array_equal(ours[k], ref[k], equal_nan=True)}


def _card(base: str, **shifts) -> BaseModelCard:
    """A validated card with these shifts (through the YAML loader's path)."""
    return robot_from_dict({"name": "t", "description": "t", "base": base, **shifts})


@pytest.mark.parametrize("base", list(UNSHIFTED))
def test_unshifted_card_compiles_to_gymnasiums_model(base, gym_make):
    model = build_locomotion_model(load_robot(UNSHIFTED[base][0]))
    theirs = gym_make(base).unwrapped.model
    ours, ref = _arrays(model), _arrays(theirs)
    assert [k for k in ref if not np.array_equal(ours[k], ref[k], equal_nan=True)] == []


def test_gravity_shift():
    for name, base in (("halfcheetah-gravity-0.5", "HalfCheetah-v5"),
                       ("hopper-gravity-0.5", "Hopper-v5"),
                       ("walker2d-gravity-0.5", "Walker2d-v5"), ("ant-gravity-0.5", "Ant-v5")):
        model = build_locomotion_model(load_robot(name))
        np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -4.905])
        assert _changed(model, base) == {"opt.gravity"}


def test_friction_shift_matches_odrl():
    cheetah = build_locomotion_model(load_robot("halfcheetah-friction-0.5"))
    np.testing.assert_array_equal(cheetah.geom_friction, np.tile([0.2, 0.05, 0.05],
                                                                 (cheetah.ngeom, 1)))
    assert _changed(cheetah, "HalfCheetah-v5") == {"geom_friction"}
    hopper = build_locomotion_model(load_robot("hopper-friction-0.5"))
    ref = reference_model("Hopper-v5")
    floor = hopper.geom("floor").id
    np.testing.assert_array_equal(hopper.geom_friction[floor], ref.geom_friction[floor])
    slide = {hopper.geom(i).name: hopper.geom_friction[i, 0] for i in range(hopper.ngeom)}
    assert slide == {"floor": 1.0, "torso_geom": 0.45, "thigh_geom": 0.45, "leg_geom": 0.45,
                     "foot_geom": 1.0}  # hopper_friction_0.5.xml
    assert _changed(hopper, "Hopper-v5") == {"geom_friction"}
    walker = build_locomotion_model(load_robot("walker2d-friction-0.5"))
    slide = {walker.geom(i).name: walker.geom_friction[i, 0] for i in range(walker.ngeom)}
    assert slide == {"floor": 0.35, "torso_geom": 0.45, "thigh_geom": 0.45, "leg_geom": 0.45,
                     "foot_geom": 0.95, "thigh_left_geom": 0.45, "leg_left_geom": 0.45,
                     "foot_left_geom": 0.95}  # walker2d_friction_0.5.xml on v5's 1.9 feet
    np.testing.assert_array_equal(walker.geom_friction[:, 1:], 0.05)
    assert _changed(walker, "Walker2d-v5") == {"geom_friction"}
    ant = build_locomotion_model(load_robot("ant-friction-0.5"))  # ant_friction_0.5.xml
    np.testing.assert_array_equal(ant.geom_friction, np.tile([0.5, 0.25, 0.25], (ant.ngeom, 1)))
    assert _changed(ant, "Ant-v5") == {"geom_friction"}


def test_kinematic_shift_matches_odrl():
    cheetah = build_locomotion_model(load_robot("halfcheetah-kinematic-medium"))
    np.testing.assert_allclose(cheetah.joint("bthigh").range, [-0.26, 0.525], rtol=1e-15)
    np.testing.assert_allclose(cheetah.joint("fthigh").range, [-0.5, 0.35], rtol=1e-15)
    assert _changed(cheetah, "HalfCheetah-v5") == {"jnt_range"}
    hopper = build_locomotion_model(load_robot("hopper-kinematic-medium"))
    np.testing.assert_allclose(np.degrees(hopper.joint("leg_joint").range), [-75.0, 0.0])
    ref = reference_model("Hopper-v5")
    others = [j for j in range(hopper.njnt) if hopper.joint(j).name != "leg_joint"]
    np.testing.assert_array_equal(hopper.jnt_range[others], ref.jnt_range[others])
    assert _changed(hopper, "Hopper-v5") == {"jnt_range"}
    walker = build_locomotion_model(load_robot("walker2d-kinematic-medium"))
    for joint in ("foot_joint", "foot_left_joint"):  # walker2d_kinematic_footjnt_medium.xml
        np.testing.assert_allclose(np.degrees(walker.joint(joint).range), [-22.5, 22.5])
    assert _changed(walker, "Walker2d-v5") == {"jnt_range"}


def _ends(model: mujoco.MjModel, geom: str) -> np.ndarray:
    """World-frame end points of a capsule at qpos0, and its radius."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    g = model.geom(geom).id
    axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
    return np.concatenate([data.geom_xpos[g] - axis, data.geom_xpos[g] + axis,
                           [model.geom_size[g, 0]]])


def test_morph_shift_matches_odrl():
    """The numbers of ODRL's morph XMLs (commit 34bba73), in world coordinates at qpos0."""
    cheetah = build_locomotion_model(load_robot("halfcheetah-morph-medium"))
    np.testing.assert_allclose(sorted(_ends(cheetah, "torso")[[0, 3]]), [-0.25, 0.25])
    assert cheetah.geom("torso").size[0] == 0.046
    np.testing.assert_allclose(cheetah.geom("head").pos, [0.35, 0.0, 0.1])
    np.testing.assert_allclose(cheetah.body("bthigh").pos, [-0.25, 0, 0], atol=1e-15)
    np.testing.assert_allclose(cheetah.body("fthigh").pos, [0.25, 0, 0], atol=1e-15)
    np.testing.assert_allclose(cheetah.body_mass.sum(), 14.0)  # settotalmass, as in ODRL
    assert _changed(cheetah, "HalfCheetah-v5") <= GEOMETRY
    hopper = build_locomotion_model(load_robot("hopper-morph-medium"))
    z = sorted(_ends(hopper, "torso_geom")[[2, 5]])
    np.testing.assert_allclose(z + [hopper.geom("torso_geom").size[0]], [1.05, 1.69, 0.1])
    walker = build_locomotion_model(load_robot("walker2d-morph-medium"))
    z = sorted(_ends(walker, "torso_geom")[[2, 5]])  # walker2d_morph_torso_medium.xml
    np.testing.assert_allclose(z + [walker.geom("torso_geom").size[0]], [1.05, 1.69, 0.1])
    assert {"geom_size", "body_mass"} <= _changed(walker, "Walker2d-v5") <= GEOMETRY
    foot = build_locomotion_model(_card("Hopper-v5", geom_size_scale={"foot": 0.6}))
    ends = _ends(foot, "foot_geom")  # hopper_morph_foot_medium.xml: -0.078 .. 0.156, r 0.036
    np.testing.assert_allclose(sorted(ends[[0, 3]]) + [ends[2], ends[6]],
                               [-0.078, 0.156, 0.1, 0.036], atol=1e-12)
    for model in (hopper, foot):
        changed = _changed(model, "Hopper-v5")
        assert {"geom_size", "body_mass"} <= changed <= GEOMETRY
    ref = reference_model("Hopper-v5")
    untouched = [i for i in range(ref.ngeom) if ref.geom(i).name != "foot_geom"]
    np.testing.assert_array_equal(foot.geom_size[untouched], ref.geom_size[untouched])


def test_actuator_gain_and_mass_shifts():
    broken = build_locomotion_model(_card("HalfCheetah-v5", actuator_gains={"bthigh": 0.0}))
    ref = reference_model("HalfCheetah-v5")
    expected = ref.actuator_gear.copy()
    expected[0] = 0.0
    np.testing.assert_array_equal(broken.actuator_gear, expected)
    assert _changed(broken, "HalfCheetah-v5") == {"actuator_gear", "actuator_acc0"}
    weak = build_locomotion_model(_card("Hopper-v5", actuator_gains={"foot_joint": 0.5}))
    assert weak.actuator_gear[:, 0].tolist() == [200.0, 200.0, 100.0]  # unnamed: by joint
    for base in ("HalfCheetah-v5", "Hopper-v5", "Ant-v5"):
        heavy = build_locomotion_model(_card(base, mass_scale=2.0))
        ref = reference_model(base)
        np.testing.assert_allclose(heavy.body_mass, 2 * ref.body_mass, rtol=1e-12)
        np.testing.assert_allclose(heavy.body_inertia, 2 * ref.body_inertia, rtol=1e-12)
        assert {"body_mass", "body_inertia"} <= _changed(heavy, base) <= MASS_DERIVED


# -- refusals --------------------------------------------------------------------------------
@pytest.mark.parametrize("changes, message", [
    ({"base": "Humanoid-v5"}, "field 'base' must be one of"),
    ({"gravity_scale": 0.0}, "field 'gravity_scale' must be > 0.0"),
    ({"friction_scale": -1.0}, "field 'friction_scale' must be > 0.0"),
    ({"mass_scale": "heavy"}, "field 'mass_scale' must be a number"),
    ({"joint_range_scale": {"bthig": 0.5}}, "field 'joint_range_scale': unknown joint 'bthig' "
                                            "of HalfCheetah-v5 (did you mean 'bthigh'"),
    ({"joint_range_scale": {"rootx": 0.5}}, "field 'joint_range_scale': joint 'rootx' of "
                                            "HalfCheetah-v5 has no range"),
    ({"joint_range_scale": {"bthigh": 0.0}}, "field 'joint_range_scale': 'bthigh' must be > 0"),
    ({"joint_range_scale": {"bthigh": 0.05}}, "field 'joint_range_scale': 'bthigh' x 0.05 "
                                              "gives range"),
    ({"joint_range_scale": [0.5]}, "field 'joint_range_scale' must be a mapping"),
    ({"geom_size_scale": {"torsoo": 0.5}}, "field 'geom_size_scale': unknown body 'torsoo'"),
    ({"geom_size_scale": {"torso": [0.5, 1.0, 2.0]}}, "must be one factor or [length, radius]"),
    ({"geom_size_scale": {"torso": -0.5}}, "field 'geom_size_scale': 'torso' must be > 0"),
    ({"actuator_gains": {"bthi": 0.0}}, "field 'actuator_gains': unknown actuator 'bthi'"),
    ({"actuator_gains": {"bthigh": -1.0}}, "field 'actuator_gains': 'bthigh' must be >= 0"),
    ({"actuator_gains": {a: 0.0 for a in ("bthigh", "bshin", "bfoot", "fthigh", "fshin",
                                          "ffoot")}}, "must leave at least one actuator"),
    ({"gravity": 0.5}, "unknown field 'gravity'"),
])
def test_bad_robot_card_one_line_error(tmp_path, changes, message):
    data = {"name": "bad", "description": "d", "base": "HalfCheetah-v5", **changes}
    _refused_in_one_line(load_robot, tmp_path / "bad.yaml", data, message)


def _refused_in_one_line(load, path, data: dict, message: str) -> None:
    """``load`` refuses the card ``data`` written at ``path`` in one line naming the file."""
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RcOfflineError) as err:
        load(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text and message in text, text


def test_a_card_check_leaves_gymnasium_registration_in_place():
    """Checking a base-model card reads Gymnasium's XML without importing Gymnasium or
    probing the import system, so the hook of ``import rc_offline`` still registers the
    ids when Gymnasium is imported afterwards."""
    from conftest import run_python

    code = ("import rc_offline, sys\nfrom rc_offline.cards import load_robot\n"
            "load_robot('hopper-v5')\nassert 'gymnasium' not in sys.modules\n"
            "import gymnasium as gym\n"
            "assert any(k.startswith('rc_offline/') for k in gym.registry), 'not registered'\n")
    done = run_python(code)
    assert done.returncode == 0, done.stderr[-2000:]


def test_a_shifted_model_mujoco_refuses_is_one_line_naming_the_card():
    """A card the checks against its base pass but MuJoCo cannot compile (a mass scaled to
    almost nothing) is refused where the world builds it, in one line."""
    card = _card("Hopper-v5", mass_scale=1e-20)
    with pytest.raises(RcOfflineError) as err:
        build_locomotion_model(card)
    text = str(err.value)
    assert "\n" not in text and "robot card 't'" in text and "does not compile" in text


def test_start_pose_rule_allows_hoppers_knee_at_its_limit(tmp_path):
    """Hopper's knee starts at its 0 limit and Ant's ankles outside theirs: a cut range passes
    as long as it keeps what the unshifted range held of the reset interval."""
    assert _card("Hopper-v5", joint_range_scale={"leg_joint": 0.01}).joint_range_scale
    assert _card("Ant-v5", joint_range_scale={"ankle_1": 0.5}).joint_range_scale
    with pytest.raises(RcOfflineError, match="'foot_joint' x 0.001 gives range"):
        _card("Hopper-v5", joint_range_scale={"foot_joint": 0.001})


@pytest.mark.parametrize("changes, message", [
    ({"reward": "sideways"}, "field 'reward' must be one of"),
    ({"reward": "target_speed"}, "field 'target_speed' is required"),
    ({"target_speed": 2.0}, "field 'target_speed' applies to reward 'target_speed' only"),
    ({"ctrl_cost_weight": -0.1}, "field 'ctrl_cost_weight' must be >= 0.0"),
    ({"base": "Hoper-v5"}, "field 'base' must be one of"),
])
def test_bad_task_card_one_line_error(tmp_path, changes, message):
    data = {"name": "bad", "description": "d", "base": "Hopper-v5", "reward": "forward",
            **changes}
    _refused_in_one_line(load_task, tmp_path / "bad-task.yaml", data, message)


@pytest.mark.parametrize("robot, task, message", [
    ("arm1", "halfcheetah-forward", "robot 'arm1' is a reacher robot but task"),
    ("halfcheetah-v5", "euclid", "robot 'halfcheetah-v5' is a locomotion robot but task"),
    ("hopper-v5", "halfcheetah-forward", "is built on Hopper-v5 but task"),
])
def test_mismatched_pair_refused_in_one_line(robot, task, message):
    with pytest.raises(RcOfflineError, match=message) as err:
        LocomotionWorld(robot, task)
    assert "\n" not in str(err.value)


# -- cards as data ---------------------------------------------------------------------------
def test_shipped_cards_listed_round_trip_and_hash():
    robots, tasks = list_cards("robots", "locomotion"), list_cards("tasks", "locomotion")
    assert {"halfcheetah-v5", "hopper-v5", "walker2d-v5", "ant-v5", *ODRL_MEDIUM} == set(robots)
    assert set(tasks) == {"halfcheetah-forward", "halfcheetah-backward", "hopper-forward",
                          "hopper-target-speed", "walker2d-forward", "ant-forward"}
    assert set(robots).isdisjoint(list_cards("robots", "reacher"))
    assert set(robots + list_cards("robots", "reacher")) == set(list_cards("robots"))
    for name in robots:
        card = load_robot(name)
        assert isinstance(card, BaseModelCard) and card.base in BASE_MODELS
        assert robot_from_dict(yaml.safe_load(yaml.safe_dump(card_dict(card)))) == card
        assert pickle.loads(pickle.dumps(card)) == card and hash(card) == hash(
            robot_from_dict(card_dict(card)))
        with pytest.raises(TypeError):
            card.geom_size_scale["torso"] = 2.0  # type: ignore[index]
    for name in tasks:
        card = load_task(name)
        assert isinstance(card, LocomotionTaskCard) and card.ctrl_cost_weight is not None
        assert task_from_dict(yaml.safe_load(yaml.safe_dump(card_dict(card)))) == card
    for name in ODRL_MEDIUM:
        assert "34bba73" in load_robot(name).description


def test_task_weights_default_to_the_bases_v5_values():
    assert (load_task("ant-forward").contact_cost_weight, load_task("ant-forward").ctrl_cost_weight,
            load_task("halfcheetah-forward").healthy_reward) == (5e-4, 0.5, 0.0)
    custom = task_from_dict({"name": "t", "description": "t", "base": "Hopper-v5",
                             "reward": "forward", "ctrl_cost_weight": 0.01})
    assert (custom.ctrl_cost_weight, custom.healthy_reward) == (0.01, 1.0)


# -- rewards from recorded signals -----------------------------------------------------------
@pytest.mark.parametrize("robot, tasks", [
    ("halfcheetah-friction-0.5", ["halfcheetah-forward", "halfcheetah-backward"]),
    ("hopper-morph-medium", ["hopper-forward", "hopper-target-speed"]),
    ("ant-v5", ["ant-forward"]),
])
def test_reward_from_recorded_signals_equals_the_worlds(robot, tasks):
    rng = np.random.default_rng(1)
    rewards = {}
    for task in tasks:
        worlds = BatchedLocomotionWorlds(robot, task, 4)
        worlds.reset([0, 1, 2, 3])
        low, high = worlds.action_low_high
        recorded, actions, live = [], [], []
        for _ in range(30):
            a = rng.uniform(low, high, (4, len(low))).astype(np.float32)
            _, reward, _, _, signals = worlds.step(a)
            recorded.append(signals)
            actions.append(a)
            live.append(reward)
        stacked = LocomotionSignals(*(np.stack(v) for v in zip(*recorded, strict=True)))
        card = load_task(task)
        np.testing.assert_array_equal(locomotion_reward(card, stacked, np.stack(actions)),
                                      np.stack(live))
        as_torch = LocomotionSignals(*(torch.as_tensor(v) for v in stacked))
        np.testing.assert_allclose(locomotion_reward(card, as_torch,
                                                     torch.as_tensor(np.stack(actions))).numpy(),
                                   np.stack(live), rtol=1e-6, atol=1e-6)
        rewards[task] = locomotion_reward(card, stacked, np.stack(actions))
        forward = dataclasses.replace(card, reward="forward", target_speed=None)
        if card.reward != "forward":
            assert not np.allclose(rewards[task], locomotion_reward(forward, stacked,
                                                                    np.stack(actions)))
    if robot == "ant-v5":  # the contact cost is there and counts
        assert (stacked.contact_sq > 0).any()


# -- batched stepping ------------------------------------------------------------------------
@pytest.mark.parametrize("robot, task", [("hopper-v5", "hopper-forward"),
                                         ("ant-v5", "ant-forward")])
def test_batched_world_i_equals_single_world_seeded_i(robot, task):
    seeds = [11, 12, 13]
    worlds = BatchedLocomotionWorlds(robot, task, len(seeds), episode_steps=40)
    singles = [LocomotionWorld(robot, task, episode_steps=40) for _ in seeds]
    obs = worlds.reset(seeds)
    for i, (world, seed) in enumerate(zip(singles, seeds, strict=True)):
        np.testing.assert_array_equal(obs[i], world.reset(seed=seed)[0])
    rng = np.random.default_rng(2)
    low, high = worlds.action_low_high
    for _ in range(60):
        actions = rng.uniform(low, high, (len(seeds), len(low))).astype(np.float32)
        obs, reward, terminated, truncated, _ = worlds.step(actions)
        restarted = {}
        for i, world in enumerate(singles):
            o, r, term, trunc, _ = world.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (reward[i], terminated[i], truncated[i]) == (r, term, trunc)
            if term or trunc:  # both continue their seed stream, as gymnasium's reset()
                restarted[i] = world.reset()[0]
        obs = worlds.reset_worlds(np.flatnonzero(terminated | truncated))
        for i, o in restarted.items():
            np.testing.assert_array_equal(obs[i], o)
        assert worlds.t[list(restarted)].tolist() == [0] * len(restarted)


def test_batched_halfcheetah_steps_fast_enough():
    """The brief's floor (>= 1500 env steps/s on one core) with a wide margin for a loaded CI
    machine; benchmarks/bench_locomotion.py measures the real rate against Gymnasium's."""
    import time

    worlds = BatchedLocomotionWorlds("halfcheetah-v5", "halfcheetah-forward", 64)
    worlds.reset(np.arange(64))
    actions = np.random.default_rng(0).uniform(-1, 1, (10, 64, 6)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        worlds.step(a)
    assert 640 / (time.perf_counter() - start) > 1500
