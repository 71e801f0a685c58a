"""Bad input -> one clear line (which file or field, what is wrong, what to do), exit 2,
nothing lost.

Every case runs the real CLI (``rc_offline.cli.main``) from inside the test's temporary
directory (so default outputs like ``datasets/`` and ``runs/`` would land there) and checks
that no file under it, and no name under the repository's ``datasets/`` and ``runs/``, was
added, changed or removed. The loader-level errors of each dataset breakage are also unit-
tested in ``tests/test_data_buffer.py::test_validation_errors_are_one_line``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from rc_offline.cli import main

DATA = "data/chunk-000/file-000.parquet"
TINY = ["--updates", "20", "--batch-size", "32", "--eval-every", "10", "--eval-episodes", "2",
        "--start-updates", "5", "--device", "cpu", "--quiet"]



@pytest.fixture
def broken(small_dataset, tmp_path):
    """A private copy of the shared 6-episode dataset, to break."""
    return shutil.copytree(small_dataset, tmp_path / "broken")


# -- datasets --------------------------------------------------------------------------------
def _edit_json(path: Path, fn) -> None:
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def _edit_column(root: Path, name: str, fn) -> None:
    table = pq.read_table(root / DATA)
    i = table.schema.get_field_index(name)
    col = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(col.type):
        width = col.type.list_size
        values = col.flatten().to_numpy().reshape(-1, width).copy()
        fn(values)
        new = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), width)
    else:
        values = col.to_numpy().copy()
        fn(values)
        new = pa.array(values, col.type)
    pq.write_table(table.set_column(i, name, new), root / DATA)


def _set(index, value):
    def fn(a):
        a[index] = value
    return fn


def _info(fn):
    return lambda r: _edit_json(r / "meta/info.json", fn)


def _flip_footer(r: Path) -> None:
    data = bytearray((r / DATA).read_bytes())
    for k in range(12, 40):  # inside the footer's metadata
        data[-k] ^= 0xFF
    (r / DATA).write_bytes(bytes(data))


DATASET_CASES = {  # id: (breakage, needles in the one error line)
    "other-codebase-version": (_info(lambda i: i.update(codebase_version="v2.1")),
                               ["meta/info.json", "codebase_version is 'v2.1'", "convert"]),
    "truncated-parquet": (lambda r: (r / DATA).write_bytes((r / DATA).read_bytes()[:1000]),
                          [DATA, "corrupt or unreadable parquet", "re-download"]),
    "corrupt-parquet-footer": (_flip_footer, [DATA, "corrupt or unreadable parquet"]),
    "missing-info-json": (lambda r: (r / "meta/info.json").unlink(),
                          ["meta/info.json: missing", "re-collect"]),
    "info-json-not-json": (lambda r: (r / "meta/info.json").write_text("{\"fps\": 5"),
                           ["meta/info.json: not valid JSON"]),
    "info-json-a-list": (lambda r: (r / "meta/info.json").write_text("[]"),
                         ["meta/info.json: expected a JSON object"]),
    "feature-wrong-shape": (_info(lambda i: i["features"]["action"].update(shape=[3])),
                            ["meta/info.json", "feature 'action'", "expected float32 of shape [2]"]),
    "feature-wrong-dtype": (_info(lambda i: i["features"]["next.reward"].update(dtype="int64")),
                            ["meta/info.json", "feature 'next.reward' is int64"]),
    "feature-not-a-mapping": (_info(lambda i: i["features"].update(action="float32")),
                              ["meta/info.json", "feature 'action' must be a mapping"]),
    "data-wrong-dtype": (lambda r: pq.write_table(
        pq.read_table(r / DATA).cast(pq.read_schema(r / DATA).set(
            pq.read_schema(r / DATA).get_field_index("next.reward"),
            pa.field("next.reward", pa.float64()))), r / DATA),
        [DATA, "column 'next.reward' is float64, expected float32"]),
    "nan-in-state": (lambda r: _edit_column(r, "observation.state", _set((11, 3), np.nan)),
                     ["'observation.state' holds NaN or inf (first at frame 11)"]),
    "inf-in-next-state": (lambda r: _edit_column(r, "next.observation.state",
                                                 _set((5, 0), np.inf)),
                          ["'next.observation.state' holds NaN or inf (first at frame 5)"]),
    "inf-in-reward": (lambda r: _edit_column(r, "next.reward", _set(42, -np.inf)),
                      ["'next.reward' holds NaN or inf (first at frame 42)"]),
    "missing-rc-metadata": (lambda r: (r / "meta/rc_offline.json").unlink(),
                            ["meta/rc_offline.json: missing", "robot and task cards"]),
    "bad-card-in-metadata": (lambda r: _edit_json(r / "meta/rc_offline.json",
                                                  lambda m: m["robot"].update(gear=-1)),
                             ["meta/rc_offline.json: robot: field 'gear' must be > 0.0"]),
    "frames-missing": (lambda r: pq.write_table(pq.read_table(r / DATA).slice(0, 120), r / DATA),
                       ["meta/info.json: total_frames is 300 but the data files hold 120"]),
}


@pytest.mark.parametrize("case", list(DATASET_CASES))
def test_broken_dataset_is_one_line_and_kept(case, broken, cli, tmp_path):
    breakage, needles = DATASET_CASES[case]
    breakage(broken)
    cli(["export", broken, tmp_path / "out.mcap"], str(broken), *needles)


def test_path_that_is_not_a_dataset(cli, tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("not data\n")
    (tmp_path / "file.parquet").write_bytes(b"PAR1")
    cli(["export", tmp_path / "notes", tmp_path / "o.mcap"], "notes",
        "not a LeRobot dataset (no meta/info.json)", "root directory")
    cli(["export", tmp_path / "file.parquet", tmp_path / "o.mcap"], "file.parquet",
        "not a LeRobot dataset")
    cli(["export", tmp_path / "absent", tmp_path / "o.mcap"], "absent",
        "no such dataset directory")
    cli(["transfer", "--source", tmp_path / "notes", "--out", tmp_path / "run", *TINY],
        "notes", "not a LeRobot dataset")


def test_broken_source_of_a_transfer_leaves_no_run(broken, cli, tmp_path):
    _edit_column(broken, "next.reward", _set(3, np.nan))
    cli(["transfer", "--source", broken, "--out", tmp_path / "run", *TINY],
        "'next.reward' holds NaN or inf (first at frame 3)")


def test_observation_layouts_that_differ(broken, cli, tmp_path):
    names = [f"joint{k}" for k in range(10)]
    _edit_json(broken / "meta/info.json",
               lambda i: i["features"]["observation.state"].update(names=names))
    cli(["transfer", "--source", broken, "--out", tmp_path / "run", *TINY],
        "meta/info.json: observation layout ['joint0'", "differs from the target's ['cos_q0'",
        "share the observation layout")


# -- names and files of cards and recipes ------------------------------------------------------
@pytest.mark.parametrize("argv, needles", [
    (["collect", "--robot", "arm3", "--episodes", "1"],
     ["unknown robot 'arm3'", "did you mean 'arm2', 'arm1'?"]),
    (["collect", "--task", "manhatan", "--episodes", "1"],
     ["unknown task 'manhatan'", "did you mean 'manhattan'?"]),
    (["collect", "--policy", "expret", "--episodes", "1"],
     ["unknown policy 'expret'", "did you mean 'expert'"]),
    (["transfer", "--robot", "arm22", "--baseline", "target", "--out", "r", *TINY],
     ["unknown robot 'arm22'", "did you mean 'arm2'"]),
    (["transfer", "--task", "euclidean", "--baseline", "target", "--out", "r", *TINY],
     ["unknown task 'euclidean'", "did you mean 'euclid'"]),
    (["run", "v5", "--dry-run"], ["unknown recipe 'v5'", "did you mean", "'v5a'"]),
    (["run", "qq", "--dry-run"], ["unknown recipe 'qq'", "known: ablation-dyn-stop",
                                 "h1, h2, odrl-", "v1, v10"]),
])
def test_unknown_names_suggest_close_ones(argv, needles, cli):
    cli(argv, *needles)


GOOD_CARD = yaml.safe_load((Path(__file__).resolve().parents[1] / "cards/robots/arm1.yaml")
                           .read_text())


@pytest.mark.parametrize("change, needles", [
    ({"density": "heavy"}, ["field 'density' must be a number, got 'heavy'"]),
    ({"link_lengths": [0.1]}, ["field 'link_lengths' must have 2 entries, got 1"]),
    ({"gear": 0}, ["field 'gear' must be > 0.0, got 0.0"]),
    ({"joint_range": [1.0, -1.0]}, ["field 'joint_range' must be increasing"]),
    ({"integrator": "rk4"}, ["field 'integrator' must be one of ['RK4'"]),
    ({"dampnig": 0.1}, ["unknown field 'dampnig' (did you mean 'damping'?)"]),
    ({"armature": None}, ["field 'armature' must be a number, got None"]),
])
def test_malformed_robot_card_names_file_and_field(change, needles, cli, tmp_path):
    card = tmp_path / "bad-arm.yaml"
    card.write_text(yaml.safe_dump({**GOOD_CARD, **change}))
    cli(["collect", "--robot", card, "--episodes", "1", "--out", tmp_path / "ds"], str(card),
        *needles)


def test_card_missing_field_and_bad_yaml(cli, tmp_path):
    card = tmp_path / "no-gear.yaml"
    card.write_text(yaml.safe_dump({k: v for k, v in GOOD_CARD.items() if k != "gear"}))
    cli(["collect", "--robot", card, "--episodes", "1", "--out", tmp_path / "ds"], str(card),
        "missing field 'gear'")
    task = tmp_path / "broken-task.yaml"
    task.write_text("name: t\nmetric: [euclid\n")
    cli(["collect", "--task", task, "--episodes", "1", "--out", tmp_path / "ds"], str(task),
        "not valid YAML at line", "fix the syntax")
    cli(["collect", "--task", tmp_path / "gone.yaml", "--episodes", "1", "--out",
         tmp_path / "ds"], "gone.yaml: file not found")


RECIPE = {"id": "tiny", "title": "t", "description": "d", "algorithm": "single",
          "sources": [{"robot": "arm1", "task": "euclid", "policy": "random", "episodes": 2}],
          "targets": [{"robot": "arm2", "task": "euclid"}], "seeds": 1,
          "variants": {"a": {"budget": "low_r"}}}


@pytest.mark.parametrize("change, needles", [
    ({"algorithm": "double"}, ["field 'algorithm' must be one of"]),
    ({"seeds": 0}, ["field 'seeds' must be >= 1, got 0"]),
    ({"config": {"updtes": 5}}, ["field 'config': unknown TransferConfig field 'updtes'",
                                 "did you mean 'updates'"]),
    ({"variants": {"a": {"budget": "low"}}}, ["variant 'a': field 'budget': unknown budget "
                                              "name 'low'"]),
    ({"variants": {"a": {"budget": -5}}}, ["variant 'a': field 'budget'", "must be >= 0"]),
    ({"targets": [{"robot": "arm9", "task": "euclid"}]},
     ["field 'targets'[0]: unknown robot 'arm9'"]),
    ({"sources": [{"robot": "arm1", "task": "euclid", "policy": "randm"}]},
     ["field 'sources'[0]: unknown policy 'randm'", "did you mean 'random'"]),
    ({"id": "../../etc"}, ["field 'id' must be lower-case letters"]),
])
def test_malformed_recipe_names_file_and_field(change, needles, cli, tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({**RECIPE, **change}))
    cli(["run", path, "--dry-run", "--runs-dir", tmp_path / "runs"], str(path), *needles)


# -- budgets ------------------------------------------------------------------------------------
@pytest.mark.parametrize("budget, needles", [
    ("-1", ["budget '-1' must be >= 0 target steps"]),
    ("-2k", ["budget '-2k' must be >= 0"]),
    ("lots", ["budget 'lots' is not a number of steps", "e.g. 1k"]),
    ("1.5", ["budget '1.5' must be a whole number of steps"]),
    ("nan", ["budget 'nan' is not a number of steps"]),
    ("1e999", ["must be a whole number"]),
])
def test_bad_budget_is_one_line(budget, needles, cli, small_dataset, tmp_path):
    cli(["transfer", "--source", small_dataset, f"--budget={budget}", "--out", tmp_path / "r",
         *TINY], *needles)


def test_budget_zero_is_fine_for_the_source_baseline(small_dataset, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["transfer", "--no-video", "--baseline", "source", "--source", str(small_dataset),
                 "--budget", "0", "--out", str(tmp_path / "zs"), *TINY]) == 0
    summary = json.loads((tmp_path / "zs" / "summary.json").read_text())
    assert summary["target_steps_used"] == 0 == summary["target_budget"]


@pytest.mark.parametrize("baseline, needle", [("none", "--no-dynamics-compensation"),
                                               ("target", "learns from target steps only")])
def test_budget_zero_is_refused_where_target_steps_are_needed(baseline, needle, cli,
                                                              small_dataset, tmp_path):
    cli(["transfer", "--baseline", baseline, "--source", small_dataset, "--budget", "0",
         "--out", tmp_path / "r0", *TINY], "budget", "0", needle)


# -- outputs ------------------------------------------------------------------------------------
def test_existing_outputs_are_refused_without_overwrite(cli, small_dataset, tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "precious.txt").write_text("keep me")
    (tmp_path / "taken.mcap").write_text("keep me")
    cli(["collect", "--episodes", "1", "--out", tmp_path / "taken"],
        "taken: already exists; pass --overwrite")
    cli(["import", tmp_path / "taken.mcap", "--out", tmp_path / "taken"], "taken.mcap",
        "not a readable rc-offline MCAP file")
    cli(["export", small_dataset, tmp_path / "taken.mcap"], "taken.mcap: already exists")
    cli(["pull", "someone/data", "--out", tmp_path / "taken"], "taken: already exists")
    cli(["transfer", "--source", small_dataset, "--out", tmp_path / "taken", *TINY],
        "taken: run directory exists; use --overwrite")


def test_unwritable_outputs_are_one_line(cli, small_dataset, tmp_path):
    """Root ignores permission bits, so "not writable" is simulated the way it happens to
    anyone: an output path below a regular file (ENOTDIR)."""
    blocker = tmp_path / "a-file"
    blocker.write_text("I am a file\n")
    cli(["collect", "--episodes", "1", "--out", blocker / "ds"], "a-file/ds",
        "cannot create the output directory", "choose a writable --out")
    cli(["export", small_dataset, blocker / "x.mcap"], "a-file/x.mcap",
        "cannot write the MCAP file")
    cli(["transfer", "--source", small_dataset, "--out", blocker / "run", *TINY],
        "a-file/run.partial: cannot create run directory")


@pytest.mark.parametrize("repo_id", ["../evil", "/etc/passwd", "user/../../x", "a/b/c",
                                     "user\\name/x", "user/.git", ".hidden/x", "user/"])
def test_repo_ids_with_path_tricks(repo_id, cli, small_dataset, tmp_path):
    needles = [repr(repo_id), "is not valid", "no '..', no absolute paths"]
    cli(["collect", "--episodes", "1", "--repo-id", repo_id, "--out", tmp_path / "d"], *needles)
    cli(["pull", repo_id], *needles)
    cli(["push", small_dataset, "--repo-id", repo_id, "--dry-run"], *needles)


def test_import_checks_its_repo_id(small_dataset, tmp_path, cli):
    from rc_offline.data.mcap_io import export_mcap

    log = export_mcap(small_dataset, tmp_path / "log.mcap")
    cli(["import", log, "--out", tmp_path / "imported", "--repo-id", "../../x"],
        "repo id '../../x' is not valid")


@pytest.mark.parametrize("command", ["evaluate", "resume"])
@pytest.mark.parametrize("text", ["robot: [arm1\n", "- just\n- a list\n"])
def test_damaged_run_config_is_one_line(command, text, cli, tmp_path):
    run = tmp_path / ("r.partial" if command == "resume" else "r")
    run.mkdir()
    (run / "config.yaml").write_text(text)
    argv = (["evaluate", run, "--episodes", "2"] if command == "evaluate"
            else ["transfer", "--resume", run, "--quiet"])
    cli(argv, str(run / "config.yaml"))
