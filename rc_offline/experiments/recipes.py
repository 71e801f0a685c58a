"""Recipes: one YAML per experiment of SPEC section 6, expanded into one run per variant and seed.

A recipe names its source datasets (collected on demand into ``datasets/``), its target
world(s), the algorithm, the low/high-resource budgets, TransferConfig settings shared by
all variants, the variants themselves (each a small override of TransferConfig fields) and
the number of seeds. Every variant is resolved into a validated :class:`TransferConfig` when
the recipe is loaded, so a bad recipe fails with one line before anything runs.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Any

from rc_offline.config import from_mapping, read_yaml, spec
from rc_offline.errors import RcOfflineError, suggest
from rc_offline.transfer.config import TransferConfig, parse_budget

RECIPES_DIR = Path(os.environ.get("RC_OFFLINE_RECIPES",
                                  Path(__file__).resolve().parents[2] / "recipes"))
DEFAULT_EPISODES = 1000  # the size of the default source dataset (datasets/arm1-euclid-mixed)
REPLAY_PREFIX = "replay:"  # a source that is a training run's replay buffer (export-replay)
SAFE_NAME = re.compile(r"[a-z0-9][a-z0-9_]*")
SAFE_DATASET = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
RECIPE_ID = re.compile(r"[a-z0-9][a-z0-9_-]*")  # ids are folder names: dyn-stop, v5a
# set by the recipe's own fields (algorithm, sources, targets), not by its shared config
RECIPE_LEVEL = ("algorithm", "source", "robot", "task")
TRANSFER_FIELDS = [f.name for f in dataclasses.fields(TransferConfig)]
PRETRAINED = "pretrained"  # init: pretrained -- the learner pretrained on the variant's source
LEARNERS_DIR = "learners"


DATASET_ORIGINS = ("minari", "repo_id", "folder")  # a dataset that exists elsewhere


@dataclasses.dataclass(frozen=True)
class DatasetSpec:
    """A source dataset: collected with a behaviour policy if it is not on disk yet, or one
    that exists elsewhere (a local Minari id, a Hub repo id, a folder), brought in as is."""

    robot: str = spec("robot card the data is collected on (a minari, repo_id or folder "
                      "dataset names its own)", "")
    task: str = spec("task card (reward, goals) the data is collected on", "")
    policy: str = spec("behaviour policy: expert, noisy-expert, mixed, random, zero, human-like, "
                       "expert-any-branch, noisy-expert-any-branch, mixed-any-branch "
                       "(either elbow branch), *-minus-branch (either, the minus one in 65% "
                       "of episodes; *-minus-branch-80: in 80%); a locomotion robot: random, "
                       "zero, run:RUN / run-stochastic:RUN (a trained run's policy) or "
                       "replay:RUN (the replay buffer of that run's training, D4RL's "
                       "medium-replay)", "mixed")
    episodes: int = spec("episodes (a reacher's are 50 steps, a locomotion robot's up to "
                         "1000; unused by replay:RUN)", DEFAULT_EPISODES, min=1)
    seed: int = spec("collection seed", 0, min=0)
    dataset: str = spec("the folder name under datasets/ (default: made from robot, task, "
                        "policy, episodes and seed, or from the minari or repo id), e.g. "
                        "hopper-medium", "")
    minari: str = spec("a local Minari dataset id, e.g. mujoco/halfcheetah/medium-v0, imported "
                       "into datasets/ on first use (its cards: rc-offline's metadata, else "
                       "the Gymnasium env its spec names)", "")
    repo_id: str = spec("a LeRobot dataset on the Hugging Face Hub (USER/NAME), pulled into "
                        "datasets/ on first use", "")
    folder: str = spec("an existing LeRobot dataset folder, read where it is", "")

    def validate(self) -> None:
        given = [k for k in DATASET_ORIGINS if getattr(self, k)]
        if len(given) > 1:
            raise ValueError(f"give one of minari, repo_id and folder, got {' and '.join(given)}")
        if given and (self.robot or self.task):
            raise ValueError(f"a {given[0]} dataset names its own robot and task cards; drop "
                             "'robot' and 'task'")
        if not given and not (self.robot and self.task):
            raise ValueError("give 'robot' and 'task' (to collect the dataset), or one of "
                             "'minari', 'repo_id', 'folder' (a dataset that exists)")

    @property
    def origin(self) -> str:
        """How the dataset gets on disk: "collect", "minari", "repo_id" or "folder"."""
        return next((k for k in DATASET_ORIGINS if getattr(self, k)), "collect")

    @property
    def replay_run(self) -> str | None:
        """RUN of a ``replay:RUN`` source, else None."""
        return self.run_policy if self.policy.startswith(REPLAY_PREFIX) else None

    @property
    def run_policy(self) -> str | None:
        """The run directory a ``run:``/``run-stochastic:``/``replay:`` source needs."""
        if self.origin != "collect":
            return None
        for prefix in ("run:", "run-stochastic:", REPLAY_PREFIX):
            if self.policy.startswith(prefix):
                return self.policy[len(prefix):]
        return None

    @property
    def name(self) -> str:
        """``dataset``, else ``<robot>-<task>-<policy>[-<episodes>][-s<seed>]`` (defaults
        left out), the Minari id with ``-`` for ``/``, the repo's or the folder's name."""
        if self.dataset:
            return self.dataset
        if self.minari:
            return self.minari.replace("/", "-")
        if self.repo_id or self.folder:
            return Path(self.repo_id or self.folder).name
        policy = self.policy
        if self.run_policy is not None:  # run-stochastic:runs/sources/x -> run-stochastic-x
            policy = f"{policy.split(':', 1)[0]}-{Path(self.run_policy).name}"
        name = f"{self.robot}-{self.task}-{policy}"
        if self.episodes != DEFAULT_EPISODES:
            name += f"-{self.episodes}"
        if self.seed != 0:
            name += f"-s{self.seed}"
        return name

    def path(self, datasets_dir: str | Path = "datasets") -> Path:
        return Path(self.folder) if self.folder else Path(datasets_dir) / self.name


@dataclasses.dataclass(frozen=True)
class SourceRun:
    """A source policy the recipe trains when a dataset it collects from it is missing: SAC
    on the source world alone (``rc-offline transfer --baseline target``), resumable."""

    out: str = spec("the run directory, as the datasets' policy names it (run-stochastic:OUT, "
                    "replay:OUT), e.g. runs/sources/hopper-v5-utd0.5")
    robot: str = spec("robot card it trains on")
    task: str = spec("task card (its reward)")
    budget: Any = spec("world steps, e.g. 480k (2 per update)")
    updates: int = spec("SAC updates at most", min=1)
    stop_score: float | None = spec("end at the first evaluation scoring this much (33: a "
                                    "D4RL-style 'medium' policy); null: every update", None)
    seed: int = spec("training seed", 0, min=0)
    start_updates: int = spec("updates on random actions first (SAC's warm-up)", 1000, min=0)
    eval_every: int = spec("updates between evaluations", 5000, min=1)
    eval_episodes: int = spec("episodes per evaluation", 5, min=1)
    checkpoint_every: int = spec("updates between checkpoints (for resuming)", 5000, min=1)

    def config(self, where: str) -> TransferConfig:
        fields = dataclasses.asdict(self)
        del fields["out"], fields["seed"]
        fields["budget"] = _steps(self.budget, f"{where}: field 'budget'")
        return TransferConfig.from_dict({"baseline": "target", **fields}, where)

    def run_spec(self, recipe_id: str, where: str) -> RunSpec:
        return RunSpec(recipe_id, "source-run", self.seed, self.config(where), Path(self.out),
                       title=f"source run {self.out}")


def _steps(value: Any, where: str) -> int:
    try:
        return parse_budget(value)
    except RcOfflineError as err:
        raise RcOfflineError(f"{where}: {err}") from None


@dataclasses.dataclass(frozen=True)
class World:
    """A (robot, task) pair."""

    robot: str = spec("robot card")
    task: str = spec("task card")

    def __str__(self) -> str:
        return f"{self.robot}/{self.task}"


@dataclasses.dataclass(frozen=True)
class Budgets:
    """Target budgets the variants refer to by name (``budget: low_r``)."""

    low_r: int = spec("low-resource target budget in steps", 1000, min=0)
    high_r: int = spec("high-resource target budget in steps ('one-to-one': equal to the "
                       "updates)", 10_000, min=0)


@dataclasses.dataclass(kw_only=True)
class Recipe:
    """One experiment: variants x seeds runs of the transfer, written under runs/<id>/."""

    id: str = spec("recipe id, the runs/<id>/ folder and the legend prefix, e.g. v5a")
    title: str = spec("one line shown above the figure")
    description: str = spec("what the experiment measures, as in the paper")
    algorithm: str = spec("single (Alg. 1), cotrain (Alg. 2) or multi (Alg. 3)",
                          choices=("single", "cotrain", "multi"))
    sources: list[DatasetSpec] = spec("source datasets (each robot, task, policy, episodes, "
                                      "seed; or a minari id, repo id or folder); variants "
                                      "pick them by name", [])
    source_runs: list[SourceRun] = spec("source policies trained first when a dataset collected "
                                        "from one (run-stochastic:OUT, replay:OUT) is missing",
                                        [])
    targets: list[World] = spec("target world(s); the first is the default of every variant")
    variants: dict = spec("variant name -> TransferConfig overrides (budget/updates may name "
                          "a budget: low_r, high_r)")
    budgets: Budgets = spec("the named target budgets", Budgets())
    config: dict = spec("TransferConfig settings shared by every variant", {})
    pretrain: dict = spec("rc-offline pretrain settings (updates, bc_weight, ...) of the "
                          "learner each source dataset gets for the variants with 'init: "
                          "pretrained' (pretrained once, kept in learners/<dataset>)", {})
    start_learners: dict = spec("name -> rc-offline pretrain settings of another learner each "
                                "source dataset gets (kept in learners/<dataset>-<name>), for "
                                "variants' 'init: name' or 'start_candidates: [name]', e.g. "
                                "clone: {bc_weight: 2.5, updates: 20000}, or policy: "
                                "{from_run: runs/sources/RUN} (the policy that wrote the data)",
                                {})
    seeds: int = spec("seeds per variant (0 .. seeds-1)", 5, min=1)

    def validate(self) -> None:
        if not RECIPE_ID.fullmatch(self.id):
            raise ValueError("field 'id' must be lower-case letters, digits, _ and -, got "
                             f"{self.id!r}")
        if not self.targets:
            raise ValueError("field 'targets' is empty; name at least one (robot, task)")
        if not self.variants:
            raise ValueError("field 'variants' is empty; name at least one variant")
        for key in self.config:
            if key in RECIPE_LEVEL:
                raise ValueError(f"field 'config': {key!r} is set by the recipe's "
                                 "algorithm/sources/targets fields, not here")
            if key not in TRANSFER_FIELDS:
                raise ValueError(f"field 'config': unknown TransferConfig field {key!r} "
                                 f"({suggest(str(key), TRANSFER_FIELDS)})")
        from rc_offline.transfer.pretrain import PretrainSpec

        known = [f.name for f in dataclasses.fields(PretrainSpec)]
        for key in self.pretrain:
            if key not in known:
                raise ValueError(f"field 'pretrain': unknown setting {key!r} "
                                 f"({suggest(str(key), known)})")
        for name, settings in self.start_learners.items():
            if name == PRETRAINED:
                raise ValueError(f"field 'start_learners': {name!r} is the name of the "
                                 "learner 'init: pretrained' names; call it otherwise")
            if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
                raise ValueError(f"field 'start_learners': names are lower-case letters, digits "
                                 f"and _, got {name!r}")
            if not isinstance(settings, dict):
                raise ValueError(f"field 'start_learners': {name!r} must be a mapping of "
                                 f"pretrain settings, got {settings!r}")
            for key in settings:
                if key not in known:
                    raise ValueError(f"field 'start_learners': {name!r}: unknown setting "
                                     f"{key!r} ({suggest(str(key), known)})")
        names = [s.name for s in self.sources]
        if len(set(names)) != len(names):
            raise ValueError("field 'sources' lists the same dataset twice")
        outs = [str(Path(r.out)) for r in self.source_runs]
        if len(set(outs)) != len(outs):
            raise ValueError("field 'source_runs' lists the same run twice")
        for name, overrides in self.variants.items():
            if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
                raise ValueError(f"variant {name!r}: names are lower-case letters, digits and _")
            if overrides is not None and not isinstance(overrides, dict):
                raise ValueError(f"variant {name!r} must be a mapping of TransferConfig "
                                 f"fields, got {overrides!r}")


@dataclasses.dataclass(frozen=True)
class LearnerSpec:
    """A learner a recipe pretrains (once) for its variants with ``init: pretrained``, or
    makes of a trained run (``start_learners: {NAME: {from_run: RUN}}``)."""

    source: str  # the dataset path
    path: str  # the learner folder
    settings: tuple[tuple[str, Any], ...]  # the recipe's PretrainSpec overrides, sorted

    def pretrain_spec(self):
        from rc_offline.transfer.pretrain import PretrainSpec

        return PretrainSpec(**dict(self.settings))

    @property
    def from_run(self) -> str:
        """The trained run the learner is made of (``from_run``), or ''."""
        return str(dict(self.settings).get("from_run", ""))


def pretrained_learner(source: str, learners_dir: str | Path = LEARNERS_DIR) -> str:
    """The learner folder of dataset ``source``: ``learners/<dataset folder name>``."""
    return str(Path(learners_dir) / Path(source).name)


def start_learner(source: str, name: str, learners_dir: str | Path = LEARNERS_DIR) -> str:
    """The folder of dataset ``source``'s start learner ``name``:
    ``learners/<dataset folder name>-<name>``."""
    return f"{pretrained_learner(source, learners_dir)}-{name}"


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a recipe: the directory ``out_dir`` it writes, from (config, seed)."""

    recipe_id: str
    variant: str
    seed: int
    config: TransferConfig
    out_dir: Path
    title: str = ""  # what the logs call it, where not <recipe>/<variant>/seed<k>

    @property
    def label(self) -> str:
        return self.title or f"{self.recipe_id}/{self.variant}/seed{self.seed}"


# -- loading ----------------------------------------------------------------------------------
def list_recipes(recipes_dir: Path = RECIPES_DIR) -> list[str]:
    """Ids of the shipped recipes."""
    return sorted(p.stem for p in Path(recipes_dir).glob("*.yaml"))


def recipe_path(name_or_path: str | Path, recipes_dir: Path = RECIPES_DIR) -> Path:
    """``v5a`` -> ``recipes/v5a.yaml``; a path is used as is."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        if not candidate.exists():
            raise RcOfflineError(f"{candidate}: recipe file not found")
        return candidate
    path = Path(recipes_dir) / f"{name_or_path}.yaml"
    if not path.exists():
        name = str(name_or_path)
        raise RcOfflineError(f"unknown recipe {name!r}: {suggest(name, list_recipes(recipes_dir))}")
    return path


class LoadedRecipe:
    """A validated recipe with its source file and every variant's resolved TransferConfig."""

    def __init__(self, recipe: Recipe, path: Path, configs: dict[str, TransferConfig],
                 learners: dict[str, LearnerSpec] | None = None):
        self.recipe, self.path, self.configs = recipe, path, configs
        self.learners = learners or {}  # learner path -> what pretrains it

    @property
    def id(self) -> str:
        return self.recipe.id

    def expand(self, runs_dir: str | Path = "runs", seeds: int | None = None,
               updates: int | None = None, variants: list[str] | None = None) -> list[RunSpec]:
        """Runs ordered seed-major (every variant's seed 0 first), so partial results
        already cover all variants. ``updates`` shortens every run for a quick look,
        scaling start_updates, eval_every and checkpoint_every with it; ``variants`` keeps
        only those variants."""
        unknown = sorted(set(variants or ()) - set(self.configs))
        if unknown:
            from rc_offline.errors import suggest

            raise RcOfflineError(f"recipe {self.id}: unknown variant {unknown[0]!r} "
                                 f"({suggest(unknown[0], list(self.configs))})")
        n_seeds = self.recipe.seeds if seeds is None else seeds
        if n_seeds < 1:
            raise RcOfflineError(f"--seeds must be >= 1, got {n_seeds}")
        if updates is not None and updates < 1:
            raise RcOfflineError(f"--updates must be >= 1, got {updates}")
        root = Path(runs_dir) / self.id
        specs = []
        for seed in range(n_seeds):
            for variant, config in self.configs.items():
                if variants and variant not in variants:
                    continue
                if updates is not None:
                    config = shortened(config, updates)
                specs.append(RunSpec(self.id, variant, seed, config,
                                     root / variant / f"seed{seed}"))
        return specs

    def datasets(self, datasets_dir: str | Path = "datasets") -> list[tuple[DatasetSpec, Path]]:
        return [(s, s.path(datasets_dir)) for s in self.recipe.sources]

    def source_runs(self) -> list[RunSpec]:
        """The runs of the recipe's ``source_runs`` (a training each, seed as given)."""
        return [r.run_spec(self.id, f"{self.path}: field 'source_runs'[{i}]")
                for i, r in enumerate(self.recipe.source_runs)]


def shortened(config: TransferConfig, updates: int) -> TransferConfig:
    """The same run with ``updates`` updates; schedule fields scale with it."""
    factor = updates / config.updates
    return dataclasses.replace(
        config, updates=updates,
        start_updates=round(config.start_updates * factor),
        eval_every=max(1, round(config.eval_every * factor)),
        checkpoint_every=max(1, round(config.checkpoint_every * factor)))


def load_recipe(name_or_path: str | Path, recipes_dir: Path = RECIPES_DIR,
                datasets_dir: str | Path = "datasets",
                learners_dir: str | Path = LEARNERS_DIR) -> LoadedRecipe:
    """Read, validate and resolve a recipe; any problem is one line naming file and field."""
    path = recipe_path(name_or_path, recipes_dir)
    recipe = from_mapping(Recipe, read_yaml(path), path)
    _check_cards(recipe, path)
    configs = {name: variant_config(recipe, name, path, datasets_dir, learners_dir)
               for name in recipe.variants}
    settings = tuple(sorted(recipe.pretrain.items()))
    learners = {c.init: LearnerSpec(c.source[0], c.init, settings) for name, c in configs.items()
                if _init_of(recipe, name) == PRETRAINED}
    for c in configs.values():  # the variants' named starting candidates
        for name, settings in recipe.start_learners.items():
            path = start_learner(c.source[0], name, learners_dir) if c.source else None
            if path in c.start_candidates or path == c.init:
                learners[path] = LearnerSpec(c.source[0], path, tuple(sorted(settings.items())))
    loaded = LoadedRecipe(recipe, path, configs, learners)
    loaded.source_runs()  # their settings resolve, or the recipe fails here with one line
    return loaded


def _init_of(recipe: Recipe, variant: str):
    """The variant's ``init`` as the recipe writes it (before it is resolved to a folder)."""
    return (recipe.variants[variant] or {}).get("init", recipe.config.get("init"))


def _check_cards(recipe: Recipe, path: Path) -> None:
    from rc_offline.cards import check_pair, list_cards, load_robot, load_task

    robots, tasks = list_cards("robots"), list_cards("tasks")
    worlds = [("sources", i, s) for i, s in enumerate(recipe.sources) if s.origin == "collect"] + \
             [("targets", i, t) for i, t in enumerate(recipe.targets)] + \
             [("source_runs", i, r) for i, r in enumerate(recipe.source_runs)]
    for field, i, w in worlds:
        if w.robot not in robots:
            raise RcOfflineError(f"{path}: field '{field}'[{i}]: unknown robot {w.robot!r} "
                                 f"({suggest(w.robot, robots)})")
        if w.task not in tasks:
            raise RcOfflineError(f"{path}: field '{field}'[{i}]: unknown task {w.task!r} "
                                 f"({suggest(w.task, tasks)})")
        try:  # a reacher task on a locomotion robot, or a task for another base
            check_pair(load_robot(w.robot), load_task(w.task))
        except RcOfflineError as err:
            raise RcOfflineError(f"{path}: field '{field}'[{i}]: {err}") from None
    from rc_offline.envs.policies import BEHAVIOUR_POLICIES

    for i, s in enumerate(recipe.sources):
        if s.dataset and not SAFE_DATASET.fullmatch(s.dataset):
            raise RcOfflineError(f"{path}: field 'sources'[{i}]: dataset {s.dataset!r} must be "
                                 "a folder name (letters, digits, ., _ and -)")
        _check_origin(s, f"{path}: field 'sources'[{i}]")
        if s.origin != "collect":
            continue
        if s.run_policy is not None:
            if not s.run_policy:
                raise RcOfflineError(f"{path}: field 'sources'[{i}]: policy {s.policy!r} names "
                                     "no run directory, e.g. run-stochastic:runs/sources/NAME")
            continue
        if s.policy not in BEHAVIOUR_POLICIES:
            raise RcOfflineError(f"{path}: field 'sources'[{i}]: unknown policy {s.policy!r} "
                                 f"({suggest(s.policy, list(BEHAVIOUR_POLICIES))})")


def _check_origin(source: DatasetSpec, where: str) -> None:
    """A minari or repo id that cannot be one, said when the recipe is read."""
    from rc_offline.data.lerobot_io import check_repo_id
    from rc_offline.data.minari_io import check_dataset_id

    for value, check in ((source.minari, check_dataset_id), (source.repo_id, check_repo_id)):
        try:
            if value:
                check(value)
        except RcOfflineError as err:
            raise RcOfflineError(f"{where}: {err}") from None


def _budget_value(recipe: Recipe, value: Any, where: str) -> Any:
    """``low_r``/``high_r`` name a recipe budget; other values are steps (1k, 1000, 1e3)."""
    named = dataclasses.asdict(recipe.budgets)
    if isinstance(value, str) and value in named:
        return named[value]
    if isinstance(value, str) and SAFE_NAME.fullmatch(value) and not value[0].isdigit():
        raise RcOfflineError(f"{where}: unknown budget name {value!r} ({suggest(value, list(named))})")
    try:
        return parse_budget(value)
    except RcOfflineError as err:
        raise RcOfflineError(f"{where}: {err}") from None


def variant_config(recipe: Recipe, name: str, path: Path,
                   datasets_dir: str | Path = "datasets",
                   learners_dir: str | Path = LEARNERS_DIR) -> TransferConfig:
    """defaults <- recipe (algorithm, sources, first target) <- shared config <- variant;
    ``init: pretrained`` names the learner folder of the variant's source dataset."""
    where = f"{path}: variant {name!r}"
    overrides = dict(recipe.variants[name] or {})
    by_name = {s.name: str(s.path(datasets_dir)) for s in recipe.sources}
    data: dict[str, Any] = {"algorithm": recipe.algorithm, "robot": recipe.targets[0].robot,
                            "task": recipe.targets[0].task}
    if by_name:  # else TransferConfig's default, as `rc-offline transfer` would write it
        data["source"] = list(by_name.values())
    data.update(recipe.config)
    data.update(overrides)
    for key in ("budget", "updates"):
        if key in data:
            data[key] = _budget_value(recipe, data[key], f"{where}: field {key!r}")
    if "source" in overrides:
        if not isinstance(overrides["source"], list):
            raise RcOfflineError(f"{where}: field 'source' must be a list of the recipe's "
                                 f"source names, got {overrides['source']!r}")
        paths = []
        for item in overrides["source"]:
            if isinstance(item, str) and item in by_name:
                paths.append(by_name[item])
            elif isinstance(item, str) and item in by_name.values():
                paths.append(item)
            else:
                raise RcOfflineError(f"{where}: field 'source': {item!r} is not one of the "
                                     f"recipe's sources ({suggest(str(item), list(by_name))})")
        data["source"] = paths
    if data.get("init") == PRETRAINED:
        if len(data.get("source", [])) != 1:
            raise RcOfflineError(f"{where}: field 'init': 'pretrained' is the learner of the "
                                 "variant's one source dataset; give it one source (or name "
                                 "a learner folder)")
        data["init"] = pretrained_learner(data["source"][0], learners_dir)
    elif data.get("init") in recipe.start_learners:
        if len(data.get("source", [])) != 1:
            raise RcOfflineError(f"{where}: field 'init': {data['init']!r} is a learner of the "
                                 "variant's one source dataset; give it one source")
        data["init"] = start_learner(data["source"][0], data["init"], learners_dir)
    named = [c for c in data.get("start_candidates") or [] if c in recipe.start_learners]
    if named:
        if len(data.get("source", [])) != 1:
            raise RcOfflineError(f"{where}: field 'start_candidates': {named[0]!r} is a learner "
                                 "of the variant's one source dataset; give it one source")
        data["start_candidates"] = [
            start_learner(data["source"][0], c, learners_dir) if c in recipe.start_learners
            else c for c in data["start_candidates"]]
    config = TransferConfig.from_dict(data, where)
    world = World(config.robot, config.task)
    if world not in recipe.targets:
        raise RcOfflineError(f"{where}: target {world} is not one of the recipe's targets "
                             f"({', '.join(map(str, recipe.targets))}); add it to 'targets'")
    if config.baseline != "target" and not config.source_online:
        n = len(config.source)
        unknown = [p for p in config.source if p not in by_name.values()]
        if n == 0 or unknown:
            raise RcOfflineError(f"{where}: source {unknown[0] if unknown else '[]'!r} is not "
                                 "one of the recipe's datasets; add it to 'sources'")
        algo = config.algorithm if config.baseline == "none" else "single"
        if algo == "multi" and n < 2:
            raise RcOfflineError(f"{where}: algorithm multi (Alg. 3) needs two sources, got {n}")
        if algo == "cotrain" and n > 2:
            raise RcOfflineError(f"{where}: algorithm cotrain (Alg. 2) takes one or two "
                                 f"sources, got {n}")
        if algo == "single" and n != 1:
            raise RcOfflineError(f"{where}: algorithm {config.algorithm} takes one source "
                                 f"world, got {n}; pick one with 'source: [NAME]'")
    return config
