"""Property-based fuzzing of every loader of user files: each random corruption ends in a
clean one-line :class:`RcOfflineError` or in a valid load, never another exception.

- datasets: bits flipped in, or truncation of, the data parquet, ``meta/info.json`` and
  ``meta/rc_offline.json``; fields removed or replaced by random JSON; files deleted
  (``rc_offline.data.buffer.load_dataset``);
- MCAP logs: bits flipped and truncation (``rc_offline.data.mcap_io.read_mcap``);
- robot and task cards, recipes: random field removals, random values, unknown fields and
  random text (``rc_offline.cards.load_robot/load_task``,
  ``rc_offline.experiments.recipes.load_recipe``).

Examples are derandomized (the same on every run, so CI is reproducible) and small; each
target prints how many examples it ran (``pytest -s``), and checks that they all ran.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rc_offline.errors import RcOfflineError

# Profiles: "ci" (the default, 60 examples per target, what `make test` runs) and "long"
# (1000 per target, `make fuzz-long`), picked with RC_OFFLINE_HYPOTHESIS_PROFILE. Both are
# derandomized, so a failure found by either is found again by the same command.
PROFILE_ENV = "RC_OFFLINE_HYPOTHESIS_PROFILE"
_COMMON = {"deadline": None, "derandomize": True, "database": None,
           "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large]}
settings.register_profile("ci", max_examples=60, **_COMMON)
settings.register_profile("long", max_examples=1000, **_COMMON)
FUZZ = settings.get_profile(os.environ.get(PROFILE_ENV, "ci"))  # unknown name: InvalidArgument
DATA = "data/chunk-000/file-000.parquet"
FILES = [DATA, "meta/info.json", "meta/rc_offline.json"]
_names = itertools.count()

# plausible words get past the type checks, so the fuzzer reaches the deeper validation
WORDS = ["low_r", "high_r", "1k", "0", "-1", "2.5k", "arm1", "arm2", "human", "euclid",
         "manhattan", "target", "source", "none", "single", "cotrain", "multi", "robot", "all",
         "auto", "cpu", "random", "arm1-euclid-random", "datasets/arm1-euclid-random"]
json_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                         st.integers(0, 100), st.floats(allow_nan=True, allow_infinity=True),
                         st.floats(0, 1), st.text(max_size=8), st.sampled_from(WORDS))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=8)


def _check(err: RcOfflineError) -> None:
    text = str(err)
    assert text and "\n" not in text, repr(text)


def _ran(target: str, examples: int) -> None:
    """Print how many examples ``target`` ran and fail if far fewer than the profile's: the
    count recorded in docs/RELIABILITY.md comes from here."""
    print(f"fuzz {target}: {examples} examples (profile max_examples={FUZZ.max_examples})")
    assert examples >= 0.8 * FUZZ.max_examples, (target, examples)


# -- datasets ---------------------------------------------------------------------------------
def _paths(tree, prefix=()):
    """Every key path of a JSON tree (dicts only)."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))


def _edit_json(path: Path, draw, op: str) -> None:
    tree = json.loads(path.read_text())
    keys = list(_paths(tree))
    if not keys:
        return
    where = draw(st.sampled_from(keys))
    parent = tree
    for k in where[:-1]:
        parent = parent[k]
    if op == "remove":
        del parent[where[-1]]
    else:
        parent[where[-1]] = draw(json_values)
    path.write_text(json.dumps(tree))


@st.composite
def corruptions(draw):
    """A list of 1-3 operations, applied by :func:`_corrupt`."""
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["flip", "truncate", "remove", "replace", "delete"]))
        name = draw(st.sampled_from(FILES))
        if kind in ("remove", "replace") and name == DATA:
            name = "meta/info.json"
        ops.append((kind, name, draw(st.randoms(use_true_random=False))))
    return ops, draw


def _corrupt(root: Path, ops, draw) -> None:
    for kind, name, rnd in ops:
        path = root / name
        if not path.exists():
            continue
        data = bytearray(path.read_bytes())
        if kind == "flip" and data:
            for _ in range(rnd.randint(1, 8)):
                data[rnd.randrange(len(data))] ^= 1 << rnd.randrange(8)
            path.write_bytes(bytes(data))
        elif kind == "truncate":
            path.write_bytes(bytes(data[:rnd.randrange(len(data) + 1)]))
        elif kind == "delete":
            path.unlink()
        else:
            with contextlib.suppress(ValueError, UnicodeDecodeError):  # corrupted by an earlier op
                _edit_json(path, draw, kind)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Path:
    from conftest import random_transitions

    from rc_offline.data.lerobot_io import write_dataset

    return write_dataset(random_transitions(2, seed=3),
                         tmp_path_factory.mktemp("fuzz") / "arm1-euclid-random")


def test_corrupt_datasets_load_or_fail_cleanly(tiny_dataset):
    from rc_offline.data.buffer import TransitionBuffer, load_dataset

    outcomes = {"loaded": 0, "refused": 0}

    @FUZZ
    @given(corruptions())
    def fuzz(case):
        ops, draw = case
        with tempfile.TemporaryDirectory() as tmp:
            root = shutil.copytree(tiny_dataset, Path(tmp) / "ds")
            _corrupt(root, ops, draw)
            try:
                buffer = load_dataset(root)
            except RcOfflineError as err:
                _check(err)
                outcomes["refused"] += 1
            else:
                assert isinstance(buffer, TransitionBuffer) and len(buffer) > 0
                outcomes["loaded"] += 1

    fuzz()
    _ran("datasets", sum(outcomes.values()))  # the examples really ran
    assert outcomes["refused"] > outcomes["loaded"] // 4, outcomes  # the fuzzer breaks things
    print(f"corrupt datasets: {outcomes}")


def test_corrupt_mcap_logs_read_or_fail_cleanly(tiny_dataset, tmp_path):
    from rc_offline.data.mcap_io import export_mcap, read_mcap

    good = export_mcap(tiny_dataset, tmp_path / "log.mcap").read_bytes()
    examples = itertools.count()

    @FUZZ
    @given(st.randoms(use_true_random=False), st.booleans())
    def fuzz(rnd, truncate):
        next(examples)
        data = bytearray(good)
        if truncate:
            data = data[:rnd.randrange(len(data))]
        else:
            for _ in range(rnd.randint(1, 6)):
                data[rnd.randrange(len(data))] ^= 1 << rnd.randrange(8)
        path = tmp_path / f"f{next(_names)}.mcap"
        path.write_bytes(bytes(data))
        try:
            read_mcap(path)
        except RcOfflineError as err:
            _check(err)
        finally:
            path.unlink()

    fuzz()
    _ran("mcap", next(examples))


# -- cards and recipes ------------------------------------------------------------------------
CARDS = Path(__file__).resolve().parents[1] / "cards"


@st.composite
def mutated(draw, base: dict, extra_keys: list[str], max_ops: int = 4):
    """``base`` with up to ``max_ops`` random fields dropped, replaced by random values, or
    added."""
    data = dict(base)
    for _ in range(draw(st.integers(0, max_ops))):
        op = draw(st.sampled_from(["drop", "set", "add"]))
        key = draw(st.sampled_from(sorted({*data, *extra_keys}) or ["x"]))
        if op == "drop":
            data.pop(key, None)
        elif op == "set":
            data[key] = draw(json_values)
        else:
            data[draw(st.text(min_size=1, max_size=10))] = draw(json_values)
    return data


def _write_yaml(tmp: Path, data, raw: str | None) -> Path:
    path = tmp / f"case{next(_names)}.yaml"  # a new path per case: cards are cached by path
    path.write_text(raw if raw is not None else yaml.safe_dump(data, allow_unicode=True))
    return path


# one case in five is raw text instead of a YAML dump of a mutated mapping
raw_texts = st.integers(0, 4).flatmap(lambda k: st.none() if k else st.one_of(
    st.text(max_size=60),
    st.sampled_from(["[", "a: b: c", "- 1\n- 2", "{x: [1, 2", "\x00", "...", "&a [*a]"])))


@pytest.mark.parametrize("kind", ["robots", "tasks"])
def test_random_cards_load_or_fail_cleanly(kind, tmp_path):
    from rc_offline.cards import RobotCard, TaskCard, load_robot, load_task

    base = yaml.safe_load((CARDS / kind / ("arm1.yaml" if kind == "robots" else "euclid.yaml"))
                          .read_text())
    goal_keys = ["r_min", "r_max", "angle_min_deg", "angle_max_deg", "sampler"]
    load, cls = (load_robot, RobotCard) if kind == "robots" else (load_task, TaskCard)
    examples = itertools.count()

    @FUZZ
    @given(mutated(base, goal_keys), raw_texts, st.data())
    def fuzz(data, raw, more):
        next(examples)
        if kind == "tasks" and "goals" in data and isinstance(data["goals"], dict) and \
                more.draw(st.booleans()):
            data["goals"] = more.draw(mutated(data["goals"], goal_keys))
        path = _write_yaml(tmp_path, data, raw)
        try:
            card = load(path)
        except RcOfflineError as err:
            _check(err)
        else:
            assert isinstance(card, cls)
            for value in (getattr(card, f) for f in card.__dataclass_fields__):
                if isinstance(value, float):
                    assert math.isfinite(value)

    fuzz()
    _ran(kind, next(examples))


RECIPE = {"id": "fz", "title": "t", "description": "d", "algorithm": "single",
          "sources": [{"robot": "arm1", "task": "euclid", "policy": "random", "episodes": 2}],
          "targets": [{"robot": "arm2", "task": "euclid"}], "seeds": 1,
          "budgets": {"low_r": 20, "high_r": 40}, "config": {"updates": 20},
          "variants": {"a": {"budget": "low_r"}, "t": {"baseline": "target"}}}


def test_random_recipes_load_or_fail_cleanly(tmp_path):
    from rc_offline.experiments.recipes import LoadedRecipe, load_recipe
    from rc_offline.transfer.config import TransferConfig

    fields = list(TransferConfig.__dataclass_fields__)
    examples = itertools.count()

    @FUZZ
    @given(mutated(RECIPE, [], max_ops=1), mutated(RECIPE["variants"]["a"], fields),
           mutated(RECIPE["config"], fields, max_ops=2), raw_texts)
    def fuzz(recipe, variant, config, raw):
        next(examples)
        if isinstance(recipe.get("variants"), dict):
            recipe["variants"] = {**recipe["variants"], "a": variant}
        if isinstance(recipe.get("config"), dict):
            recipe["config"] = config
        path = _write_yaml(tmp_path, recipe, raw)
        try:
            loaded = load_recipe(path, datasets_dir=tmp_path / "datasets")
        except RcOfflineError as err:
            _check(err)
        else:
            assert isinstance(loaded, LoadedRecipe) and loaded.configs

    fuzz()
    _ran("recipes", next(examples))


@pytest.mark.parametrize("item", [{"robot": "arm1"}, ["arm1-euclid-random-2"]])
def test_recipe_source_item_that_is_not_a_name(item, tmp_path):
    from rc_offline.experiments.recipes import load_recipe

    path = _write_yaml(tmp_path, {**RECIPE, "variants": {"a": {"source": [item]}}}, None)
    with pytest.raises(RcOfflineError, match="field 'source'.* is not one of the recipe's"):
        load_recipe(path, datasets_dir=tmp_path / "datasets")
