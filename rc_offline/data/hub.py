"""Push datasets to and pull them from the Hugging Face Hub, through lerobot.

``push`` uploads with ``LeRobotDataset.push_to_hub`` (which tags the ``v3.0`` revision) and
the rc-offline dataset card; ``pull`` downloads with ``LeRobotDataset(repo_id, root=...)``
into ``datasets/<name>``. Every failure (offline mode, no network, no token, unknown repo)
is a one-line :class:`RcOfflineError`, checked before anything on disk changes; a pull
downloads beside its destination and renames at the end.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from rc_offline.data import buffer
from rc_offline.data._lerobot import quiet_lerobot
from rc_offline.data.lerobot_io import (
    _remove_stale_partials,
    _replace,
    card_description,
    card_tags,
    check_repo_id,
    dataset_card,
    read_rc_metadata,
    writer_lock,
)
from rc_offline.data.reading import read_info
from rc_offline.errors import RcOfflineError


def hub_offline() -> bool:
    """True when ``HF_HUB_OFFLINE`` is set (now, or when huggingface_hub was imported)."""
    env = os.environ.get("HF_HUB_OFFLINE", "").strip().lower()
    if env in ("1", "true", "yes", "on"):
        return True
    if env in ("0", "false", "no", "off"):
        return False
    from huggingface_hub import constants

    return bool(constants.HF_HUB_OFFLINE)


def _hub_error(err: BaseException, repo_id: str, action: str, kind: str = "dataset"
               ) -> RcOfflineError:
    """One line for an exception raised by huggingface_hub / lerobot while talking to the Hub
    about a ``kind`` (dataset, learner)."""
    from huggingface_hub import errors

    name = err.__class__.__name__
    if isinstance(err, errors.OfflineModeIsEnabled):
        return RcOfflineError(f"{repo_id}: cannot {action}: HF_HUB_OFFLINE is set; unset it "
                              "to use the Hub")
    if isinstance(err, errors.GatedRepoError):
        return RcOfflineError(f"{repo_id}: gated {kind}; accept its terms on the Hub first")
    if isinstance(err, errors.RepositoryNotFoundError):
        return RcOfflineError(f"{repo_id}: no such {kind} on the Hub (or no access with this "
                              "token); check the repo id")
    if isinstance(err, errors.RevisionNotFoundError):
        return RcOfflineError(f"{repo_id}: unknown revision; check --revision")
    if isinstance(err, errors.HfHubHTTPError):
        status = getattr(getattr(err, "response", None), "status_code", "?")
        if status in (401, 403):
            return RcOfflineError(f"{repo_id}: the Hub refused the token (HTTP {status}); "
                                  "log in with `hf auth login` using a token with write access")
        return RcOfflineError(f"{repo_id}: Hub error HTTP {status} while trying to {action}; "
                              "retry later")
    first = str(err).splitlines()[0][:120] if str(err) else ""
    return RcOfflineError(f"{repo_id}: cannot {action} ({name}: {first}); check the network "
                          "connection to huggingface.co or set HF_HUB_OFFLINE=1 to work offline")


def show_dry_run(root: Path, url: str, what: str, files: list[tuple[str, int]],
                 card_name: str, card: str) -> None:
    """What a push would upload: the repo, its files and its card."""
    print(f"dry run: would push {root} to {url} ({what})")
    for name, size in files:
        print(f"  {name}  ({size} bytes)")
    print(f"--- {card_name} (README.md) ---")
    print(card)


def check_can_push(repo_id: str) -> None:
    """A token and the Hub in reach, checked before anything is sent."""
    from huggingface_hub import get_token

    if get_token() is None:
        raise RcOfflineError(f"{repo_id}: no Hugging Face token; run `hf auth login` or set "
                             "HF_TOKEN to a token with write access")
    if hub_offline():
        raise RcOfflineError(f"{repo_id}: cannot push: HF_HUB_OFFLINE is set; unset it to "
                             "use the Hub")


def check_can_pull(repo_id: str, dest: Path, overwrite: bool) -> None:
    """A free destination and the Hub in reach, checked before anything is downloaded."""
    if dest.exists() and not overwrite:
        raise RcOfflineError(f"{dest}: already exists; pass --overwrite or choose --out")
    if hub_offline():
        raise RcOfflineError(f"{repo_id}: cannot pull: HF_HUB_OFFLINE is set; unset it to use "
                             f"the Hub (a local copy in {dest} loads without it)")


def _dataset_files(root: Path) -> list[tuple[str, int]]:
    files = [p for p in sorted(root.rglob("*")) if p.is_file()]
    return [(p.relative_to(root).as_posix(), p.stat().st_size) for p in files
            if not p.relative_to(root).as_posix().startswith("images/")]


def push(dataset_dir: str | Path, repo_id: str, private: bool = False, dry_run: bool = False
         ) -> str:
    """Upload a local dataset to ``repo_id``; returns the card text. ``dry_run`` uploads
    nothing and prints the files and the card."""
    check_repo_id(repo_id)
    root = Path(dataset_dir)
    if not root.is_dir():
        raise RcOfflineError(f"{root}: no such dataset directory")
    read_info(root)  # validates: a LeRobot v3.0 dataset with our features
    meta = read_rc_metadata(root)
    quiet_lerobot()
    from lerobot.datasets.io_utils import load_info

    card = str(dataset_card(load_info(root), meta, repo_id))
    if dry_run:
        show_dry_run(root, f"https://huggingface.co/datasets/{repo_id}",
                     f"{'private' if private else 'public'}, tag v3.0", _dataset_files(root),
                     "dataset card", card)
        return card
    check_can_push(repo_id)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    try:
        ds = LeRobotDataset(repo_id, root=root)
        ds.push_to_hub(tags=card_tags(meta), license="apache-2.0", private=private,
                       dataset_description=card_description(meta))
    except RcOfflineError:
        raise
    except Exception as err:  # network, auth and Hub errors become one line
        raise _hub_error(err, repo_id, "push") from None
    return card


def pull(repo_id: str, revision: str | None = None, out: str | Path | None = None,
         overwrite: bool = False) -> Path:
    """Download ``repo_id`` into ``out`` (default ``datasets/<name>``); returns the path."""
    check_repo_id(repo_id)
    dest = Path(out) if out is not None else buffer.DATASETS_DIR / repo_id.split("/")[1]
    check_can_pull(repo_id, dest, overwrite)
    quiet_lerobot()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    def fetch(tmp: Path) -> None:
        LeRobotDataset(repo_id, root=tmp, revision=revision)
        read_info(tmp)

    return download_into(dest, repo_id, fetch)


def download_into(dest: Path, repo_id: str, fetch, kind: str = "dataset") -> Path:
    """``fetch(tmp)`` downloads and checks ``repo_id`` into a folder beside ``dest``, which
    takes ``dest``'s name only at the end (under its writer lock); Hub errors become one
    line. Returns the absolute ``dest``."""
    dest = Path(dest).absolute()
    with writer_lock(dest):
        _remove_stale_partials(dest)
        tmp = dest.parent / f".{dest.name}.partial-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            fetch(tmp)
            _replace(tmp, dest)
        except RcOfflineError:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        except BaseException as err:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(err, Exception):
                raise _hub_error(err, repo_id, "pull", kind) from None
            raise
    return dest
