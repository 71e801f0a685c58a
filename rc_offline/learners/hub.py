"""Learners to and from the Hugging Face Hub, as model repos (datasets go as dataset repos:
:mod:`rc_offline.data.hub`).

``push`` uploads the folder (model.safetensors, config.json, the README.md model card and the
pretraining's metrics; not its resume checkpoint); ``pull`` downloads beside its
destination, checks the folder (format, hash) and renames at the end. Every failure
(offline mode, no network, no token, unknown repo) is one line, checked before anything on
disk changes.
"""

from __future__ import annotations

from pathlib import Path

from rc_offline.data.hub import (
    _hub_error,
    check_can_pull,
    check_can_push,
    download_into,
    show_dry_run,
)
from rc_offline.data.lerobot_io import check_repo_id
from rc_offline.learners.folder import CARD_FILE, LEARNERS_DIR, TRAINING_DIR, read_learner

# the pretraining's resume state stays home: a learner is its model, config and card
LEFT_HOME = (f"{TRAINING_DIR}/checkpoint.safetensors", f"{TRAINING_DIR}/checkpoint.json",
             f"{TRAINING_DIR}/.lock")


def learner_files(root: Path) -> list[tuple[str, int]]:
    """(relative path, bytes) of the files a push uploads."""
    files = [p for p in sorted(root.rglob("*")) if p.is_file()]
    names = [(p.relative_to(root).as_posix(), p.stat().st_size) for p in files]
    return [(name, size) for name, size in names if name not in LEFT_HOME]


def push_learner(path: str | Path, repo_id: str, private: bool = False,
                 dry_run: bool = False) -> str:
    """Upload a learner folder to the model repo ``repo_id``; returns its model card.
    ``dry_run`` uploads nothing and prints the files and the card."""
    check_repo_id(repo_id)
    info = read_learner(path)  # a damaged folder is refused before anything is sent
    card = (info.path / CARD_FILE).read_text()
    files = learner_files(info.path)
    if dry_run:
        show_dry_run(info.path, f"https://huggingface.co/{repo_id}",
                     f"{'private' if private else 'public'} model repo", files, "model card",
                     card)
        return card
    check_can_push(repo_id)
    from huggingface_hub import HfApi

    try:
        api = HfApi()
        api.create_repo(repo_id, repo_type="model", private=private, exist_ok=True)
        api.upload_folder(folder_path=str(info.path), repo_id=repo_id, repo_type="model",
                          ignore_patterns=list(LEFT_HOME),
                          commit_message="rc-offline: upload learner")
    except Exception as err:  # network, auth and Hub errors become one line
        raise _hub_error(err, repo_id, "push", "learner") from None
    return card


def pull_learner(repo_id: str, revision: str | None = None, out: str | Path | None = None,
                 overwrite: bool = False) -> Path:
    """Download the learner ``repo_id`` into ``out`` (default ``learners/<name>``)."""
    check_repo_id(repo_id)
    dest = Path(out) if out is not None else LEARNERS_DIR / repo_id.split("/")[1]
    check_can_pull(repo_id, dest, overwrite)
    from huggingface_hub import snapshot_download

    def fetch(tmp: Path) -> None:
        snapshot_download(repo_id, repo_type="model", revision=revision, local_dir=tmp)
        read_learner(tmp)  # format and hash, before it takes the destination's name

    return download_into(dest, repo_id, fetch, "learner")
