"""A pretrained learner as a folder a user can share, after LeRobot's ``pretrained_model/``:

- ``model.safetensors``: actor, twin critics and target critics, the temperature
  (``log_alpha``) and the observation statistics each network standardises with, in the
  single-seed checkpoint layout of :class:`~rc_offline.agents.sac.SAC` (no optimiser moments:
  a transfer fine-tunes with fresh ones);
- ``config.json``: the format, the learner's architecture and algorithm, its update count,
  the source dataset's fingerprint and layout (observation and action names), its scores,
  the SHA-256 of ``model.safetensors`` (so a damaged file is refused, not half-loaded);
- ``README.md``: a model card (dataset, commands, source-world score).

A folder is written into ``NAME.partial`` beside its destination and renamed at the end, so a
learner folder without ``.partial`` is always complete. File I/O only: no learning here.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rc_offline.errors import RcOfflineError, writing

LEARNER_FORMAT = "rc-offline-learner"
LEARNER_FORMAT_VERSION = 1
MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
CARD_FILE = "README.md"
TRAINING_DIR = "training"  # the pretraining run directory (metrics, checkpoint for --resume)
LEARNERS_DIR = Path("learners")
if TYPE_CHECKING:  # torch is imported where tensors are made: the CLI starts without it
    import torch

_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[A-Za-z0-9][\w.-]*$")


@dataclass(frozen=True)
class LearnerInfo:
    """A learner folder's ``config.json``, checked, with the folder it was read from."""

    path: Path
    config: dict

    @property
    def observation_names(self) -> tuple[str, ...]:
        return tuple(self.config["layout"]["observation_names"])

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(self.config["layout"]["action_names"])

    @property
    def hparams(self) -> dict:
        """What :meth:`SAC.from_hparams` rebuilds the learner from."""
        return self.config["learner"]

    @property
    def source_world(self) -> str:
        dataset = self.config["dataset"]
        return f"{dataset['robot']}/{dataset['task']}"


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def dataset_fingerprint(root: Path) -> str:
    """SHA-256 over a LeRobot dataset's metadata and data files (names and bytes; videos and
    images left out): two datasets with the same fingerprint hold the same transitions."""
    root = Path(root)
    digest = hashlib.sha256()
    files = sorted(p for p in (root / "meta").rglob("*") if p.is_file() and p.suffix == ".json")
    files += sorted(p for p in (root / "data").rglob("*") if p.is_file())
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(file_sha256(path).encode())
    return digest.hexdigest()


def learner_tensors(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A learner checkpoint's networks, temperature and statistics: no optimiser moments,
    no update counter (the folder's config.json says how many updates made it)."""
    return {k: v.contiguous() for k, v in state.items()
            if not k.startswith("optim.") and k != "num_updates"}


def write_learner(path: Path, state: dict[str, torch.Tensor], config: dict, card: str,
                  training: Path | None = None) -> Path:
    """Write a learner folder at ``path`` whole: ``state`` (:func:`learner_tensors`),
    ``config`` (config.json without the model's hash, added here), ``card`` (README.md) and
    the pretraining run directory ``training``, moved in. Returns ``path``."""
    from safetensors.torch import save_file

    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    with writing(path, f"run the same command again (nothing was written to {path})"):
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        try:
            save_file(learner_tensors(state), str(partial / MODEL_FILE),
                      metadata={"format": LEARNER_FORMAT})
            full = {"format": LEARNER_FORMAT, "format_version": LEARNER_FORMAT_VERSION,
                    **config, "model_sha256": file_sha256(partial / MODEL_FILE)}
            (partial / CONFIG_FILE).write_text(json.dumps(full, indent=2) + "\n")
            (partial / CARD_FILE).write_text(card)
            if training is not None:
                shutil.move(str(training), str(partial / TRAINING_DIR))
            if path.exists():
                shutil.rmtree(path)
            os.replace(partial, path)
        except BaseException:
            if training is not None and (partial / TRAINING_DIR).exists():
                shutil.move(str(partial / TRAINING_DIR), str(training))  # keep it resumable
            shutil.rmtree(partial, ignore_errors=True)
            raise
    return path


def is_learner(path: str | Path) -> bool:
    """Whether ``path`` is a learner folder (its config.json names the learner format)."""
    config = Path(path) / CONFIG_FILE
    if not config.is_file():
        return False
    try:
        return json.loads(config.read_text()).get("format") == LEARNER_FORMAT
    except (ValueError, OSError, AttributeError):
        return False


def resolve_learner(name: str | Path) -> Path:
    """A local learner folder for a path or a ``USER/NAME`` Hub repo id (never downloads:
    ``rc-offline pull --learner`` does, into ``learners/NAME``)."""
    path = Path(name)
    if path.exists():
        return path
    text = str(name)
    if _REPO_ID.match(text) and ".." not in text:
        local = LEARNERS_DIR / text.split("/")[1]
        if local.exists():
            return local
        raise RcOfflineError(f"{text}: no local learner (looked in {local}); download it "
                             f"with: rc-offline pull {text} --learner")
    raise RcOfflineError(f"{path}: no such learner folder; make one with rc-offline pretrain "
                         "--source DATASET --out learners/NAME")


def _damaged(path: Path, what: str) -> RcOfflineError:
    return RcOfflineError(f"{path}: {what}; the learner folder is damaged, pretrain it again "
                          "or pull it again")


def read_learner(name: str | Path) -> LearnerInfo:
    """The checked config.json of a learner folder (path or pulled repo id): the format,
    the fields a transfer reads, and the model file's hash."""
    path = resolve_learner(name)
    config_path, model_path = path / CONFIG_FILE, path / MODEL_FILE
    if not config_path.is_file():
        if (path / "meta" / "info.json").exists():
            raise RcOfflineError(f"{path}: a dataset, not a learner; pretrain one with "
                                 f"rc-offline pretrain --source {path}")
        raise RcOfflineError(f"{path}: not a learner folder (no {CONFIG_FILE}); make one with "
                             "rc-offline pretrain")
    try:
        config = json.loads(config_path.read_text())
    except ValueError as err:
        raise _damaged(config_path, f"not valid JSON ({err})") from None
    if not isinstance(config, dict) or config.get("format") != LEARNER_FORMAT:
        raise RcOfflineError(f"{config_path}: not a learner's config (no \"format\": "
                             f"\"{LEARNER_FORMAT}\"); give a folder written by rc-offline "
                             "pretrain")
    version = config.get("format_version")
    if version != LEARNER_FORMAT_VERSION:
        raise RcOfflineError(f"{config_path}: learner format version {version!r}, this "
                             f"rc-offline reads {LEARNER_FORMAT_VERSION}; upgrade rc-offline "
                             "or pretrain the learner again")
    for key, kind in (("learner", dict), ("layout", dict), ("dataset", dict),
                      ("model_sha256", str)):
        if not isinstance(config.get(key), kind):
            raise _damaged(config_path, f"field {key!r} is missing or not a {kind.__name__}")
    if not model_path.is_file():
        raise _damaged(path, f"no {MODEL_FILE}")
    if file_sha256(model_path) != config["model_sha256"]:
        raise _damaged(model_path, f"its SHA-256 differs from the one in {CONFIG_FILE}")
    return LearnerInfo(path, config)


def load_learner_state(info: LearnerInfo) -> dict[str, torch.Tensor]:
    """The learner's tensors (checked by hash in :func:`read_learner`)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(info.path / MODEL_FILE))
    except (SafetensorError, OSError) as err:
        raise _damaged(info.path / MODEL_FILE, f"unreadable ({err})") from None


def check_fits(info: LearnerInfo, observation_names: tuple[str, ...],
               action_names: tuple[str, ...], world: str) -> None:
    """Refuse, in one line, a learner whose observation or action layout is not the
    target world's: its networks would read the wrong numbers."""
    if (info.observation_names, info.action_names) == (observation_names, action_names):
        return
    ours = f"{len(info.observation_names)} observations and {len(info.action_names)} actions"
    theirs = f"{len(observation_names)} and {len(action_names)}"
    if len(info.observation_names) == len(observation_names) and len(
            info.action_names) == len(action_names):
        ours, theirs = "observations and actions named differently", "its own names"
    raise RcOfflineError(f"{info.path}: a learner of {info.source_world} ({ours}) does not fit "
                         f"{world} ({theirs}); pretrain one on a dataset of that robot family")


def check_init(name: str | Path, robot, task) -> LearnerInfo:
    """The learner a transfer on (``robot``, ``task``) starts from, read and checked to fit
    that world: before a run directory is made."""
    from rc_offline.cards import load_robot, load_task
    from rc_offline.envs.layout import layout_of

    info = read_learner(name)
    robot, task = load_robot(robot), load_task(task)
    layout = layout_of(robot, task)
    check_fits(info, layout.observation_names, layout.action_names, f"{robot.name}/{task.name}")
    return info


def check_starts(init: str | Path, candidates: list[str], robot, task) -> list[LearnerInfo]:
    """The learners a transfer may start from (``--init``, then ``--start-candidates``),
    each checked to fit (``robot``, ``task``) and to have ``--init``'s network shape."""
    infos = [check_init(path, robot, task) for path in (init, *candidates)]
    shape = infos[0].hparams["config"]["hidden_sizes"]
    for info in infos[1:]:
        other = info.hparams["config"]["hidden_sizes"]
        if other != shape:
            raise RcOfflineError(f"{info.path}: --start-candidates need the network shape of "
                                 f"--init {infos[0].path} ({shape}); this learner has {other}; "
                                 "pretrain it with that shape")
    return infos


def load_agent(info: LearnerInfo, device: str | torch.device = "cpu"):
    """The learner as a single-seed :class:`~rc_offline.agents.sac.SAC` (to act or
    evaluate)."""
    import torch

    from rc_offline.agents.sac import SAC

    try:
        agent = SAC.from_hparams(info.hparams, device=device)
        agent.load_state_dict({**load_learner_state(info),
                               "num_updates": torch.tensor(0, dtype=torch.int64)})
    except (KeyError, RuntimeError, ValueError, TypeError) as err:
        raise _damaged(info.path / MODEL_FILE, f"its tensors do not match {CONFIG_FILE} "
                       f"({str(err).splitlines()[0][:100]})") from None
    return agent
