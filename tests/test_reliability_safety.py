"""No file makes rc-offline run code it did not ship: nothing is unpickled, YAML is safe.

Every payload here is a *live* pickle: unpickling it creates a marker file (each test checks
that first, so a refusal is not an accident of a broken payload). Then the payload is
planted where rc-offline reads a checkpoint, a dataset column or a YAML file, and the
marker must not appear.
"""

from __future__ import annotations

import contextlib
import json
import pathlib
import pickle
import shutil

import pyarrow.parquet as pq
import pytest
import torch
import yaml
from test_reliability_support import one_line_error, repo_snapshot, snapshot

from rc_offline.cli import main
from rc_offline.errors import RcOfflineError
from rc_offline.transfer.config import TransferConfig

DATA = "data/chunk-000/file-000.parquet"


class _Payload:
    """Unpickling this object calls ``Path.touch(marker)``: code the file chose to run."""

    def __init__(self, marker: pathlib.Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


@pytest.fixture
def payload(tmp_path):
    """(pickle bytes, torch.save zip bytes, marker path); both payloads proven live."""
    marker = tmp_path / "PAYLOAD-RAN"
    raw = pickle.dumps(_Payload(marker))
    pickle.loads(raw)
    assert marker.exists()
    marker.unlink()
    zipped = tmp_path / "model.pt"
    torch.save({"agent.actor": _Payload(marker)}, zipped)
    torch.load(zipped, weights_only=False)  # what an unsafe loader would do
    assert marker.exists()
    marker.unlink()
    return raw, zipped.read_bytes(), marker


def _fake_run(root: pathlib.Path, source: pathlib.Path, partial: bool) -> pathlib.Path:
    """A run directory whose config is real and whose checkpoint is to be planted."""
    run = root / ("evil.partial" if partial else "evil")
    run.mkdir(parents=True)
    config = TransferConfig(source=[str(source)], robot="arm2", task="manhattan", updates=20,
                            eval_episodes=2, batch_size=32, device="cpu")
    (run / "config.yaml").write_text(yaml.safe_dump({"seed": 0, **config.resolved()}))
    (run / "checkpoint.json").write_text(json.dumps({"updates": 10}))
    return run


@pytest.mark.parametrize("kind", ["pickle", "torch.save"])
@pytest.mark.parametrize("command", ["evaluate", "resume"])
def test_pickle_checkpoint_is_refused_and_never_run(command, kind, payload, small_dataset,
                                                     tmp_path, capsys):
    raw, zipped, marker = payload
    run = _fake_run(tmp_path / "runs", small_dataset, partial=command == "resume")
    (run / "checkpoint.safetensors").write_bytes(raw if kind == "pickle" else zipped)
    (run / "model.pt").write_bytes(zipped)  # a pickle beside it is never looked at
    before, repo = snapshot(tmp_path, skip=(".lock",)), repo_snapshot()
    argv = (["evaluate", str(run), "--episodes", "2"] if command == "evaluate"
            else ["transfer", "--resume", str(run), "--quiet"])
    assert main(argv) == 2
    one_line_error(capsys.readouterr().err, "checkpoint.safetensors",
                   "not a safetensors checkpoint", "refusing to load it")
    assert not marker.exists()
    assert snapshot(tmp_path, skip=(".lock",)) == before and repo_snapshot() == repo


def test_pickle_in_parquet_extension_metadata_is_never_unpickled(payload, small_dataset,
                                                                 tmp_path):
    """pyarrow's old ``arrow.py_extension_type`` unpickled column metadata (CVE-2023-47248);
    a dataset column carrying such a payload loads as plain data, with lerobot too."""
    raw, _, marker = payload
    root = shutil.copytree(small_dataset, tmp_path / "planted")
    table = pq.read_table(root / DATA)
    i = table.schema.get_field_index("next.reward")
    field = table.schema.field(i).with_metadata({
        b"ARROW:extension:name": b"arrow.py_extension_type",
        b"ARROW:extension:metadata": raw})
    pq.write_table(table.cast(table.schema.set(i, field)), root / DATA)
    assert pq.read_schema(root / DATA).field("next.reward").metadata  # planted
    from rc_offline.data.buffer import load_dataset

    buffer = load_dataset(root)
    assert len(buffer) == 300 and not marker.exists()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    with contextlib.suppress(Exception):  # refusing is fine too; running the payload is not
        LeRobotDataset("local/planted", root=root)[0]
    assert not marker.exists()


YAML_PAYLOADS = [
    "!!python/object/apply:pathlib.Path.touch [{marker}]",
    "name: !!python/object/apply:pathlib.Path.touch [{marker}]\n",
    "!!python/object/new:pathlib.PosixPath [{marker}]",
]


@pytest.mark.parametrize("text", YAML_PAYLOADS)
@pytest.mark.parametrize("loader", ["robot", "task", "recipe"])
def test_yaml_python_tags_are_refused(loader, text, tmp_path):
    from rc_offline.cards import load_robot, load_task
    from rc_offline.experiments.recipes import load_recipe

    marker = tmp_path / "PAYLOAD-RAN"
    path = tmp_path / f"evil-{loader}.yaml"
    path.write_text(text.format(marker=marker))
    load = {"robot": load_robot, "task": load_task, "recipe": load_recipe}[loader]
    with pytest.raises(RcOfflineError, match="not valid YAML at line 1") as err:
        load(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    assert not marker.exists()
    with pytest.raises(yaml.YAMLError):  # what yaml.load would run, safe_load refuses
        yaml.safe_load(path.read_text())
