"""Recipes: every shipped recipe validates; bad recipes fail with one line; expansion."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rc_offline.errors import RcOfflineError
from rc_offline.experiments.recipes import (
    RECIPES_DIR,
    list_recipes,
    load_recipe,
    shortened,
)

SPEC_IDS = ["h1", "h2", "v1", "v10", "v2", "v3", "v4", "v5a", "v5b", "v6", "v7", "v8", "v9"]
GAPS = {"broken": "arm1-broken", "friction": "arm1-friction", "obstacle": "arm1-obstacle",
        "stop": "arm1-stop"}
DYN_IDS = [f"dyn-{g}{t}" for g in GAPS for t in ("", "-task")]
BUDGET_IDS = [f"budget-{r}" for r in ("dyn-broken", "dyn-friction", "dyn-obstacle", "dyn-stop",
                                             "v1", "v5a")]
ABLATION_IDS = ["ablation-dyn-stop", "ablation-dyn-stop-any-branch"]
ODRL_SHIFTS = {"gravity": "gravity-0.5", "friction": "friction-0.5",
               "kinematic": "kinematic-medium", "morph": "morph-medium"}
ODRL_IDS = [f"odrl-{r}-{k}" for r in ("halfcheetah", "hopper")
            for k in (*ODRL_SHIFTS, "gravity-replay", "task", "both")] + [
    f"odrl-walker2d-{k}" for k in ODRL_SHIFTS]

GOOD = {
    "id": "tiny",
    "title": "tiny",
    "description": "a small recipe",
    "algorithm": "single",
    "sources": [{"robot": "arm1", "task": "euclid", "policy": "mixed", "episodes": 4}],
    "targets": [{"robot": "arm2", "task": "manhattan"}],
    "budgets": {"low_r": 100, "high_r": 400},
    "config": {"updates": 400, "eval_episodes": 2},
    "seeds": 2,
    "variants": {
        "tiny_low_r_algo": {"budget": "low_r"},
        "tiny_high_r_algo": {"budget": "high_r", "updates": "high_r"},
        "target": {"baseline": "target", "budget": "low_r"},
        "source": {"baseline": "source"},
    },
}


def write(tmp_path: Path, data: dict, name: str = "tiny") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_shipped_recipes_cover_spec_and_validate():
    assert list_recipes() == sorted(SPEC_IDS + DYN_IDS + BUDGET_IDS + ABLATION_IDS + ODRL_IDS)
    for name in SPEC_IDS:
        loaded = load_recipe(name)
        r = loaded.recipe
        assert r.id == name and r.seeds == 5
        assert r.budgets.low_r == 1000
        # legend tags of the paper, plus both baselines
        assert {f"{name}_low_r_algo", f"{name}_high_r_algo", "target", "source"} <= set(r.variants)
        high = loaded.configs[f"{name}_high_r_algo"]
        assert high.budget == high.updates == r.budgets.high_r  # one-to-one
        assert loaded.configs["target"].baseline == "target"
        assert loaded.configs["source"].baseline == "source"
        assert loaded.configs[f"{name}_low_r_algo"].budget == 1000
        for variant, config in loaded.configs.items():
            if config.baseline != "none":
                assert config.algorithm == "single", (name, variant)
            else:
                assert config.algorithm == r.algorithm


@pytest.mark.parametrize("name", ODRL_IDS)
def test_odrl_recipes_name_their_shift_source_and_variants(name):
    """Each ODRL recipe: one source of the robot's medium data (or its replay), the target
    card of its shift, both budgets on every compensated variant, and the baselines."""
    loaded = load_recipe(name)
    robot, kind = name.split("-", 2)[1:]
    (src,) = loaded.recipe.sources
    assert src.robot == f"{robot}-v5" and src.name == f"{robot}-medium" + (
        "-replay" if kind.endswith("replay") else "")
    # medium and medium-replay: the final policy and the buffer of one training with more
    # target steps per update (>= 100k transitions)
    source_run = {"halfcheetah": "halfcheetah-v5-utd0.25", "hopper": "hopper-v5-utd0.5",
                  "walker2d": "walker2d-v5-utd0.5"}
    assert src.run_policy == "runs/sources/" + source_run[robot]
    config = loaded.configs["low_r_algo"]
    # every transfer starts from the source dataset's pretrained learner, ending no worse
    # than it; the baselines learn from scratch
    assert config.init == f"learners/{src.name}" and loaded.learners[config.init]
    assert config.select_steps == 250 and loaded.configs["high_r_algo"].select_steps == 2000
    # the start is kept only where it wins by more than one standard error of the episodes
    assert config.select_margin == loaded.configs["high_r_algo"].select_margin == 1.0
    assert not loaded.configs["low_r_scratch"].init and not loaded.configs["target"].init
    assert not loaded.configs["source"].init
    shift = ODRL_SHIFTS.get(kind.removesuffix("-replay"), "gravity-0.5")
    assert config.robot == (f"{robot}-v5" if kind == "task" else f"{robot}-{shift}")
    assert (config.task == f"{robot}-forward") == (kind not in ("task", "both"))
    assert {"low_r_algo", "high_r_algo", "target", "target_high_r", "target_100k",
            "source"} <= set(loaded.configs)
    assert loaded.configs["target_100k"].budget == 100_000
    assert loaded.configs["high_r_algo"].budget == 10 * config.budget == 10_000
    if kind != "task":  # a dynamics gap: both modes of dynamics compensation and the ablation
        assert loaded.configs["low_r_model"].compensation == "model"
        assert loaded.configs["high_r_both"].compensation == "both"
        assert not loaded.configs["low_r_no_dyn"].dynamics_compensation
        assert loaded.configs["high_r_online"].source_online
    if kind in ODRL_SHIFTS:  # the inverse mode, and the policy that wrote the data as a start
        assert loaded.configs["high_r_inverse"].compensation == "inverse"
        averaged = loaded.configs["high_r_inverse_avg"]
        assert averaged.actor_average == 0.001 and averaged.compensation == "inverse"
        assert loaded.configs["high_r_inverse"].actor_average == 0.0
        policy = loaded.configs["low_r_algo_policy"].init
        assert policy == f"learners/{src.name}-policy"
        assert loaded.learners[policy].from_run == src.run_policy
        assert not loaded.configs["high_r_no_dyn_policy"].dynamics_compensation


def test_a_replay_source_is_compared_by_world_only(tmp_path):
    from rc_offline.experiments.recipes import DatasetSpec

    spec = DatasetSpec(robot="hopper-v5", task="hopper-forward",
                       policy="replay:runs/sources/hopper-v5", dataset="hopper-medium-replay")
    assert spec.replay_run == "runs/sources/hopper-v5" and spec.name == "hopper-medium-replay"
    assert DatasetSpec(robot="arm1", task="euclid").name == "arm1-euclid-mixed"


def test_a_source_from_an_untrained_run_names_the_training_command(tmp_path):
    from rc_offline.experiments.jobs import collect_dataset
    from rc_offline.experiments.recipes import DatasetSpec

    spec = DatasetSpec(robot="hopper-v5", task="hopper-forward",
                       policy=f"run-stochastic:{tmp_path / 'nope'}", episodes=3,
                       dataset="hopper-medium")
    with pytest.raises(RcOfflineError, match="not trained yet.*--stop-score 33"):
        collect_dataset(spec, tmp_path / "hopper-medium", log=lambda line: None)
    assert not (tmp_path / "hopper-medium").exists()


@pytest.mark.parametrize("name", DYN_IDS)
def test_dynamics_gap_recipes_follow_the_convention(name):
    loaded = load_recipe(name)
    vid = name.replace("-", "_")
    convention = {f"{vid}_low_r_algo", f"{vid}_low_r_no_dyn", f"{vid}_low_r_online",
                  f"{vid}_low_r_online_no_dyn", "target", "target_high_r", "source"}
    # the stop and broken recipes ship learner changes, so they also carry DARC's setting
    plain = {f"{vid}_low_r_plain"} if name.startswith(("dyn-stop", "dyn-broken", "dyn-obstacle")) else set()
    # the four base gaps also carry the model mode of dynamics compensation, alone and both
    model = ({f"{vid}_low_r_model", f"{vid}_low_r_both"} if not name.endswith("-task")
             else set())
    assert convention | plain | model == set(loaded.configs)
    for variant in model:
        assert loaded.configs[variant].compensation == variant.rsplit("_", 1)[1]
    algo = loaded.configs[f"{vid}_low_r_algo"]
    gap = name.split("-")[1]
    assert (algo.robot, algo.task) == (GAPS[gap], "manhattan" if name.endswith("-task")
                                       else "euclid")
    assert algo.budget == 1000 and algo.dynamics_compensation
    assert not loaded.configs[f"{vid}_low_r_no_dyn"].dynamics_compensation
    assert loaded.configs[f"{vid}_low_r_online"].source_online
    online_no_dyn = loaded.configs[f"{vid}_low_r_online_no_dyn"]
    assert online_no_dyn.source_online and not online_no_dyn.dynamics_compensation
    if plain:
        assert algo.bc_feasibility and algo.classifier_noise == 0.3
        darc = loaded.configs[f"{vid}_low_r_plain"]
        assert not darc.bc_feasibility and darc.classifier_noise == 1.0


@pytest.mark.parametrize("name", ABLATION_IDS)
def test_ablation_recipe_changes_one_thing_per_variant(name):
    loaded = load_recipe(name)
    plain = loaded.configs["plain"]
    assert (plain.robot, plain.budget) == ("arm1-stop", 1000)
    for variant, config in loaded.configs.items():
        changed = {k for k, v in vars(config).items() if v != vars(plain)[k]}
        assert len(changed) <= 3, (variant, changed)


@pytest.mark.parametrize("name", BUDGET_IDS)
def test_budget_recipes_span_the_budgets(name):
    configs = load_recipe(name).configs
    budgets = {c.budget for c in configs.values() if c.baseline == "none"}
    assert budgets == {0, 50, 100, 250, 1000, 10000}
    assert not configs["b0_no_dyn"].dynamics_compensation


def test_recipe_specifics():
    def cfg(name, variant):
        return load_recipe(name).configs[variant]

    v5a = cfg("v5a", "v5a_low_r_algo")
    assert (v5a.robot, v5a.task, v5a.source) == ("arm2", "manhattan", ["datasets/arm1-euclid-mixed"])
    v5b = cfg("v5b", "v5b_low_r_algo")
    assert (v5b.robot, v5b.task, v5b.source) == ("arm1", "euclid", ["datasets/arm2-manhattan-mixed"])
    assert cfg("v2", "v2_low_r_algo").robot == "arm1" and cfg("v2", "v2_low_r_algo").task == "manhattan"
    for name in ("v6", "v9", "v10"):
        assert cfg(name, f"{name}_low_r_algo").explore_theta > 0
    for name in ("v1", "v5a", "v7", "v8"):
        assert cfg(name, f"{name}_low_r_algo").explore_theta == 0
    assert cfg("v7", "v7_low_r_algo").algorithm == "cotrain"
    assert cfg("v8", "v8_low_r_algo").algorithm == "multi"
    assert len(cfg("v8", "v8_low_r_algo").source) == 2
    vica = cfg("v6", "v6_vica_low_r_algo")
    assert (vica.robot, vica.task, vica.source) == ("arm1", "euclid", ["datasets/arm2-manhattan-mixed"])
    h1, h2 = load_recipe("h1"), load_recipe("h2")
    assert h1.recipe.sources[0].policy == "human-like" and h1.recipe.sources[0].robot == "human"
    assert (h1.configs["target"].robot, h1.configs["target"].task) == ("arm1", "euclid")
    assert (h2.configs["target"].robot, h2.configs["target"].task) == ("arm2", "manhattan")
    assert h1.configs["h1_reward_free_low_r_algo"].source_rewards is False
    assert [str(p) for _, p in h1.datasets()] == ["datasets/human-euclid-human-like"]


def test_expand_runspecs(tmp_path):
    loaded = load_recipe(write(tmp_path, GOOD), datasets_dir=tmp_path / "ds")
    specs = loaded.expand(tmp_path / "runs")
    assert len(specs) == 4 * 2
    assert [s.seed for s in specs] == [0] * 4 + [1] * 4  # seed-major
    first = specs[0]
    assert first.recipe_id == "tiny" and first.variant == "tiny_low_r_algo"
    assert first.out_dir == tmp_path / "runs" / "tiny" / "tiny_low_r_algo" / "seed0"
    assert first.config.source == [str(tmp_path / "ds" / "arm1-euclid-mixed-4")]
    assert first.config.budget == 100 and first.config.updates == 400
    assert first.config.eval_episodes == 2
    by = {(s.variant, s.seed): s.config for s in specs}
    assert by[("tiny_high_r_algo", 1)].budget == 400
    assert by[("target", 0)].baseline == "target"
    # overrides for quick runs
    quick = loaded.expand(tmp_path / "runs", seeds=1, updates=40)
    assert len(quick) == 4 and all(s.config.updates == 40 for s in quick)
    s = shortened(loaded.configs["tiny_low_r_algo"], 40)
    assert (s.start_updates, s.eval_every, s.checkpoint_every) == (100, 100, 200)  # x 0.1


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("targets"), "missing field 'targets'"),
    (lambda d: d.update(colour="red"), "unknown field 'colour'"),
    (lambda d: d["variants"]["target"].update(budgte=5), "variant 'target': unknown field 'budgte' (did you mean 'budget'"),
    (lambda d: d["variants"]["target"].update(budget="mid_r"), "unknown budget name 'mid_r'"),
    (lambda d: d["config"].update(update=5), "unknown TransferConfig field 'update'"),
    (lambda d: d["config"].update(robot="arm1"), "'robot' is set by the recipe"),
    (lambda d: d.update(algorithm="quad"), "field 'algorithm' must be one of"),
    (lambda d: d["sources"][0].update(episodes=0), "field 'sources'[0]: field 'episodes' must be >= 1"),
    (lambda d: d["sources"][0].update(policy="expret"), "unknown policy 'expret'"),
    (lambda d: d["targets"][0].update(robot="arm3"), "unknown robot 'arm3'"),
    (lambda d: d["variants"]["source"].update(robot="arm1"), "target arm1/manhattan is not one of the recipe's targets"),
    (lambda d: d["variants"]["source"].update(source=["nope"]), "'nope' is not one of the recipe's sources"),
    (lambda d: d["variants"].update({"Bad Name": {}}), "names are lower-case"),
    (lambda d: d.update(seeds=0), "field 'seeds' must be >= 1"),
])
def test_bad_recipe_one_line_error(tmp_path, change, message):
    import copy

    data = copy.deepcopy(GOOD)
    change(data)
    path = write(tmp_path, data)
    with pytest.raises(RcOfflineError) as err:
        load_recipe(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(str(path)), text
    assert message in text, text


def test_unknown_recipe_name_suggests():
    with pytest.raises(RcOfflineError, match=r"unknown recipe 'v5': did you mean .*'v5a'"):
        load_recipe("v5")
    assert (RECIPES_DIR / "v5a.yaml").exists()


def test_cli_dry_run(capsys):
    from rc_offline.cli import main

    assert main(["run", "v5a", "--dry-run", "--seeds", "2", "--updates", "50"]) == 0
    out = capsys.readouterr().out
    assert "runs/v5a/v5a_low_r_algo/seed1" in out and "v5a: 12 runs" in out
    assert main(["run", "v5a", "--dry-run", "--seeds", "2", "--variants", "source",
                 "target"]) == 0
    assert "v5a: 4 runs" in capsys.readouterr().out
    assert main(["run", "v5a", "--dry-run", "--variants", "sauce"]) == 2
    assert "unknown variant 'sauce'" in capsys.readouterr().err
    assert main(["run", "v55"]) == 2
    assert "did you mean" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["odrl-hopper-gravity", "odrl-halfcheetah-task",
                                  "dyn-obstacle"])
def test_cli_dry_run_of_the_model_mode_recipes(capsys, name):
    from rc_offline.cli import main

    assert main(["run", name, "--dry-run", "--seeds", "3"]) == 0
    out = capsys.readouterr().out
    runs = len(load_recipe(name).configs) * 3
    assert f"{name}: {runs} runs" in out
    if name != "odrl-halfcheetah-task":
        assert "model" in out  # the model-mode variants are listed


def test_a_replay_source_is_exported_from_its_training_run(tmp_path):
    """``policy: replay:RUN`` makes the dataset from the run's target buffer on demand
    (D4RL's medium-replay), and a run's policy source rolls that run's policy out."""
    from rc_offline.data.buffer import load_dataset
    from rc_offline.experiments.jobs import collect_dataset
    from rc_offline.experiments.recipes import DatasetSpec
    from rc_offline.transfer.config import TransferConfig
    from rc_offline.transfer.loop import run_transfer

    config = TransferConfig(robot="hopper-v5", task="hopper-forward", baseline="target",
                            budget=60, updates=60, batch_size=32, eval_every=60,
                            eval_episodes=1, checkpoint_every=60)
    run, _ = run_transfer(config, 0, tmp_path / "source-run", progress=False, video=False)
    replay = DatasetSpec(robot="hopper-v5", task="hopper-forward", policy=f"replay:{run}",
                         dataset="hopper-replay")
    collect_dataset(replay, tmp_path / "hopper-replay", log=lambda line: None)
    assert len(load_dataset(tmp_path / "hopper-replay").observation) == 60
    rolled = DatasetSpec(robot="hopper-v5", task="hopper-forward",
                         policy=f"run-stochastic:{run}", episodes=2, dataset="hopper-rolled")
    collect_dataset(rolled, tmp_path / "hopper-rolled", log=lambda line: None)
    assert load_dataset(tmp_path / "hopper-rolled").episode_index.max() == 1
