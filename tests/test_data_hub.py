"""Hub push/pull without a network: offline mode, tokens, repo ids; local reads offline."""

from __future__ import annotations

import os

import pytest

from rc_offline.data import hub
from rc_offline.errors import RcOfflineError


def _tree(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_tests_run_offline():
    assert os.environ["HF_HUB_OFFLINE"] == "1" and hub.hub_offline()


def test_lerobot_reads_local_root_offline(small_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("someone/not-on-the-hub", root=small_dataset)
    assert ds.num_episodes == 6 and ds[0]["observation.state"].shape == (10,)


@pytest.mark.parametrize("repo_id", ["../etc", "/abs/path", "user/../x", "user/a/b", "noslash",
                                     "user/..", "", "user/name.git", "a\\b/c"])
def test_path_tricks_in_repo_ids_are_rejected(repo_id, tmp_path, small_dataset):
    before = _tree(tmp_path)
    with pytest.raises(RcOfflineError, match="is not valid"):
        hub.pull(repo_id, out=tmp_path / "x")
    with pytest.raises(RcOfflineError, match="is not valid"):
        hub.push(small_dataset, repo_id, dry_run=True)
    assert _tree(tmp_path) == before


def test_pull_offline_changes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(RcOfflineError, match="cannot pull: HF_HUB_OFFLINE is set") as err:
        hub.pull("lerobot/pusht")
    assert "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []  # no datasets/ dir, no lock, no partial download


def test_pull_refuses_existing_destination(tmp_path):
    (tmp_path / "pusht").mkdir()
    with pytest.raises(RcOfflineError, match="already exists"):
        hub.pull("lerobot/pusht", out=tmp_path / "pusht")


def test_push_offline_and_without_token(small_dataset, monkeypatch):
    before = _tree(small_dataset)
    monkeypatch.delenv("HF_TOKEN", raising=False)
    with pytest.raises(RcOfflineError, match="no Hugging Face token"):
        hub.push(small_dataset, "me/arm1-euclid")
    monkeypatch.setenv("HF_TOKEN", "hf_not_a_real_token")
    with pytest.raises(RcOfflineError, match="cannot push: HF_HUB_OFFLINE is set"):
        hub.push(small_dataset, "me/arm1-euclid")
    assert _tree(small_dataset) == before


def test_push_dry_run_prints_files_and_card(small_dataset, capsys):
    card = hub.push(small_dataset, "me/arm1-euclid", private=True, dry_run=True)
    out = capsys.readouterr().out
    assert "dry run: would push" in out and "private" in out
    assert "data/chunk-000/file-000.parquet" in out and "meta/rc_offline.json" in out
    for text in (out, card):
        assert "- LeRobot" in text and "- rc-offline" in text
        assert "`arm1`" in text and "`euclid`" in text and "Behaviour policy:** `random`" in text
        assert "Episodes:** 6 (300 transitions)" in text and "Return:** mean" in text


def test_hub_errors_become_one_line():
    from huggingface_hub.errors import OfflineModeIsEnabled

    err = hub._hub_error(OfflineModeIsEnabled("offline"), "a/b", "pull")
    assert "HF_HUB_OFFLINE" in str(err)
    err = hub._hub_error(ConnectionError("Failed to resolve huggingface.co\nmore"), "a/b", "pull")
    assert "check the network" in str(err) and "\n" not in str(err)
