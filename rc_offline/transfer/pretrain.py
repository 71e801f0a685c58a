"""``rc-offline pretrain``: an offline learner trained on a source dataset alone, once.

The learner is the one every transfer uses (:class:`~rc_offline.agents.sac.SAC` with the
TD3+BC-style behaviour term, observation statistics from the data), trained by the same run
loop as a transfer with no target world (``--baseline source`` on the dataset's own world):
progress bar, checkpoints, ``--resume`` and determinism come from there. The stop rule needs
no simulator, a fixed update count (:data:`PRETRAIN_UPDATES`, chosen by measurement); where
the dataset's cards name a world, the learner is scored on it and the score goes into its
model card.

While it trains, the run lives in ``NAME.training.partial/`` beside the learner folder; at
the end it moves into the folder as ``training/`` and the folder is written whole.

``--from-run RUN`` makes a learner of a trained run's final policy instead (no offline update):
the behaviour policy itself, for a user who holds the policy that wrote the data as well as the
data. Under a shift it may start far above any learner of its data (Hopper under half gravity,
docs/RESULTS.md "The field's shifts from a pretrained start").
"""

from __future__ import annotations

import dataclasses
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from rc_offline.errors import RcOfflineError
from rc_offline.learners.folder import dataset_fingerprint, write_learner

# Updates of a pretraining run: the HalfCheetah `medium` curve (100k frames, seed 0) still
# rose by 0.5-1 point per 10k updates at 30k with bc_weight 0.4, and 60k fit the 30-minute
# budget of a 100k-frame dataset on two cores (docs/RESULTS.md, "Pretrained learners")
PRETRAIN_UPDATES = 60_000
# TD3+BC's balance: its alpha 2.5 on the normalised Q against BC weight 1 is BC weight 0.4
# against Q here. The transfers' default 2.5 held HalfCheetah at the data's level (33.1 at
# 10k and 20k updates, 10 episodes, one seed); 0.4 reached 34.9 at 30k and kept rising
PRETRAIN_BC_WEIGHT = 0.4
SCORE_EPISODES = 50  # the evaluation set every goal is decided on (rc-offline evaluate's)
ALGORITHM = "sac+bc"  # SAC with the TD3+BC-style term towards the data's actions
RUN_ALGORITHM = "sac"  # --from-run: SAC trained online by the run, no offline update


@dataclass
class PretrainSpec:
    """What a pretraining depends on besides the data: each field is a ``pretrain`` flag."""

    updates: int = PRETRAIN_UPDATES
    bc_weight: float = PRETRAIN_BC_WEIGHT
    batch_size: int = 256
    init_alpha: float = 0.1
    critic_layer_norm: bool = False
    eval_every: int = 10_000
    eval_episodes: int = 10
    score_episodes: int = SCORE_EPISODES
    checkpoint_every: int = 5_000
    threads: int = 1
    device: str = "auto"
    source_robot: str = ""
    source_task: str = ""
    from_run: str = ""  # a trained run whose final policy is the learner, no update made


# what a learner made --from-run does not depend on: the settings of an offline training
TRAINING_SETTINGS = ("updates", "bc_weight", "batch_size", "init_alpha", "critic_layer_norm")


def training_dir(out: Path) -> Path:
    """Where the pretraining run of learner folder ``out`` lives until it is done."""
    out = Path(out)
    return out.with_name(out.name + ".training")


def _card_name(card, kind: str, root: Path) -> str:
    """A dataset card as a name ``load_robot``/``load_task`` gives back the same card for."""
    from rc_offline.cards import load_robot, load_task

    load = load_robot if kind == "robot" else load_task
    try:
        if load(card.name) == card:
            return card.name
    except RcOfflineError:
        pass
    raise RcOfflineError(f"{root}: its {kind} card {card.name!r} is not a shipped card; pass "
                         f"the card's YAML with --source-{kind} PATH")


def dataset_world(source: str, spec: PretrainSpec) -> tuple[str, str, Path]:
    """The (robot, task) names of the dataset's own world, and its local root."""
    from rc_offline.cards import load_robot, load_task
    from rc_offline.data.buffer import resolve_root
    from rc_offline.data.lerobot_io import read_rc_metadata
    from rc_offline.data.reading import cards_of_meta

    root = resolve_root(source)
    if spec.source_robot and spec.source_task:
        load_robot(spec.source_robot), load_task(spec.source_task)  # one line if unknown
        return spec.source_robot, spec.source_task, root
    meta = read_rc_metadata(root, missing_ok=True)
    if meta is None or meta.get("annotated") and "robot" not in meta:
        raise RcOfflineError(f"{root}: no robot and task cards; name both with --source-robot "
                             "CARD --source-task CARD")
    robot, task = cards_of_meta(root, meta)
    return _card_name(robot, "robot", root), _card_name(task, "task", root), root


def pretrain_config(source: str, spec: PretrainSpec):
    """The run that pretrains: the source baseline on the dataset's own world, no target
    steps, evaluated every ``eval_every`` updates."""
    from rc_offline.transfer.config import TransferConfig

    robot, task, _ = dataset_world(source, spec)
    return TransferConfig(
        baseline="source", source=[source], robot=robot, task=task, budget=0,
        updates=spec.updates, batch_size=spec.batch_size, bc_weight=spec.bc_weight,
        init_alpha=spec.init_alpha, critic_layer_norm=spec.critic_layer_norm, start_updates=0,
        eval_every=min(spec.eval_every, spec.updates),
        eval_episodes=spec.eval_episodes, checkpoint_every=spec.checkpoint_every,
        threads=spec.threads, device=spec.device, source_robot=spec.source_robot,
        source_task=spec.source_task)


def pretrain(source: str, out: Path, spec: PretrainSpec | None = None, seed: int = 0,
             overwrite: bool = False, progress: bool = True, command: str | None = None) -> Path:
    """Pretrain a learner on ``source`` into the folder ``out``; returns ``out``."""
    from rc_offline.transfer.loop import run_transfer

    spec = spec or PretrainSpec()
    out = Path(out)
    if out.exists() and not overwrite:
        raise RcOfflineError(f"{out}: already exists; pass --overwrite or choose --out")
    if spec.from_run:
        return learner_from_run(source, out, spec, command)
    partial = training_dir(out).with_name(training_dir(out).name + ".partial")
    if partial.exists() and not overwrite:
        raise RcOfflineError(f"{out}: a pretraining of it was interrupted ({partial}); "
                             f"continue it with rc-offline pretrain --resume {out}, or pass "
                             "--overwrite to start again")
    config = pretrain_config(source, spec)
    training, _ = run_transfer(config, seed, training_dir(out), overwrite=True,
                               progress=progress, video=False)
    return finish_learner(out, training, spec, command)


def resume_pretrain(out: Path, progress: bool = True, command: str | None = None) -> Path:
    """Continue an interrupted pretraining of learner folder ``out`` from its checkpoint
    (the same bits as an uninterrupted run), then write the folder."""
    from rc_offline.transfer.loop import resume_transfer
    from rc_offline.transfer.rundir import PARTIAL

    out = Path(out)
    run = training_dir(out)
    partial = run.with_name(run.name + PARTIAL)
    if partial.exists():
        run, _ = resume_transfer(partial, progress=progress, video=False)
    elif not run.exists():
        raise RcOfflineError(f"{out}: no pretraining to resume (no {partial} or {run}); start "
                             "one with rc-offline pretrain --source DATASET --out " + str(out))
    spec = _spec_of_run(run)
    return finish_learner(out, run, spec, command)


def _spec_of_run(run: Path) -> PretrainSpec:
    from rc_offline.config import read_yaml

    data = read_yaml(run / "config.yaml")
    fields = {f.name for f in dataclasses.fields(PretrainSpec)}
    return PretrainSpec(**{k: v for k, v in data.items() if k in fields})


def finish_learner(out: Path, training: Path, spec: PretrainSpec, command: str | None) -> Path:
    """Score the trained learner on its source world and write the learner folder."""
    import json

    from rc_offline.config import read_yaml
    from rc_offline.transfer.rundir import load_checkpoint_meta, load_policy

    agent, meta = load_policy(training), load_checkpoint_meta(training)
    run_config = read_yaml(training / "config.yaml")
    summary = json.loads((training / "summary.json").read_text())
    config = learner_config(agent, run_config["source"][0], run_config["robot"],
                            run_config["task"], spec, meta, command,
                            wall_s=float(summary.get("wall_s", 0.0)))
    return write_learner(out, agent.state_dict(), config, model_card(out, config), training)


def learner_from_run(source: str, out: Path, spec: PretrainSpec, command: str | None) -> Path:
    """The learner folder ``out`` holding the final policy of the trained run
    ``spec.from_run`` (actor, critics, temperature, statistics), scored on the world of
    ``source``, the dataset transfers from it learn from (typically the data that policy
    wrote). Its layout must be the dataset's."""
    from rc_offline.config import read_yaml
    from rc_offline.learners.folder import file_sha256
    from rc_offline.transfer.rundir import CHECKPOINT, load_checkpoint_meta, load_policy

    run = Path(spec.from_run)
    if not (run / "summary.json").is_file():
        raise RcOfflineError(f"--from-run {run}: not a finished run (no summary.json); train "
                             "it first (rc-offline transfer --baseline target ... --out "
                             f"{run}) or name a run directory that has one")
    robot, task, _ = dataset_world(source, spec)
    run_config = read_yaml(run / "config.yaml")
    ours, theirs = (_layout(robot, task),
                    _layout(run_config["robot"], run_config["task"]))
    if (ours.observation_names, ours.action_names) != (theirs.observation_names,
                                                       theirs.action_names):
        raise RcOfflineError(f"--from-run {run}: a policy of {run_config['robot']}/"
                             f"{run_config['task']} does not fit the layout of {source} "
                             f"({robot}/{task}); name a run of that robot family")
    agent, meta = load_policy(run), load_checkpoint_meta(run)
    config = learner_config(agent, source, robot, task, spec, meta, command, wall_s=0.0)
    config["algorithm"] = RUN_ALGORITHM
    config["run"] = {"path": str(run), "world": f"{run_config['robot']}/{run_config['task']}",
                     "checkpoint_sha256": file_sha256(run / CHECKPOINT)}
    return write_learner(out, agent.state_dict(), config, model_card(out, config))


def learner_config(agent, source: str, robot: str, task: str, spec: PretrainSpec, meta: dict,
                   command: str | None, wall_s: float) -> dict:
    """A learner folder's config.json (less its format and model hash): the networks'
    shape, the dataset's fingerprint and layout, the score on (``robot``, ``task``)."""
    from rc_offline.data.buffer import resolve_root
    from rc_offline.data.reading import read_info

    root = resolve_root(source)
    info = read_info(root)
    layout = _layout(robot, task)
    return {
        "algorithm": ALGORITHM,
        "learner": agent.hparams(),
        "updates": int(meta["updates"]),
        "seed": int(meta["seed"]),
        "dataset": {"source": str(source), "root": str(root),
                    "fingerprint": dataset_fingerprint(root),
                    "frames": int(info.get("total_frames", 0)),
                    "episodes": int(info.get("total_episodes", 0)),
                    "robot": robot, "task": task},
        "layout": {"family": layout.family,
                   "observation_names": list(layout.observation_names),
                   "action_names": list(layout.action_names)},
        "scores": {f"{robot}/{task}": source_world_score(agent, robot, task,
                                                         spec.score_episodes)},
        "pretrain": dataclasses.asdict(spec),
        "wall_s": wall_s,
        "command": command,
    }


def _layout(robot: str, task: str):
    from rc_offline.cards import load_robot, load_task
    from rc_offline.envs.layout import layout_of

    return layout_of(load_robot(robot), load_task(task))


def source_world_score(agent, robot: str, task: str, episodes: int) -> dict:
    """The learner's deterministic policy on the fixed evaluation set of ``robot/task``."""
    from rc_offline.envs.evaluation import ActorPolicy, evaluate, normalised_score

    result = evaluate(ActorPolicy(agent.act), robot, task, episodes)
    score = normalised_score(result.mean_return, robot, task, episodes)
    return {"episodes": episodes, "return": round(result.mean_return, 3),
            "return_std": round(result.std_return, 3),
            "score": None if score != score else round(score, 3)}  # NaN: no reference


def model_card(out: Path, config: dict) -> str:
    """README.md of a learner folder: what it learned from, how, and how well."""
    dataset, world = config["dataset"], f"{config['dataset']['robot']}/{config['dataset']['task']}"
    score = config["scores"][world]
    shown = "no reference" if score["score"] is None else f"{score['score']:.1f}"
    hidden = "x".join(str(h) for h in config["learner"]["config"]["hidden_sizes"])
    if config["learner"]["config"].get("critic_layer_norm"):
        hidden += " with LayerNorm"
    command = config.get("command") or f"rc-offline pretrain --source {dataset['source']}"
    data = (f"the dataset `{dataset['source']}` ({dataset['frames']} frames, "
            f"{dataset['episodes']} episodes; fingerprint `{dataset['fingerprint'][:16]}`)")
    run = config.get("run")
    if run:
        origin = (f"The final policy of the trained run `{run['path']}` ({run['world']}), no "
                  f"offline update: a start for transfers that learn from\n{data}.")
        algorithm = f"{config['algorithm']} (twin critics {hidden}, trained online by the run)"
    else:
        origin = f"Pretrained by rc-offline on {data} alone,\nto start transfers from."
        algorithm = (f"{config['algorithm']} (SAC, twin critics {hidden}, TD3+BC-style term, "
                     f"weight {config['pretrain']['bc_weight']})")
    kind = "a trained run's policy" if run else "an offline learner"
    return f"""---
library_name: rc-offline
tags: [robotics, reinforcement-learning, offline-rl, rc-offline]
---
# {out.name}: {kind} of {world}

{origin}

| | |
|---|---|
| algorithm | {algorithm} |
| updates | {config['updates']} (seed {config['seed']}, {config['wall_s']:.0f} s) |
| observations / actions | {len(config['layout']['observation_names'])} / {len(config['layout']['action_names'])} ({config['layout']['family']}) |
| {world}, {score['episodes']} evaluation episodes | return {score['return']:.1f} ± {score['return_std']:.1f}, normalised score {shown} |

Made with:

```bash
{command}
```

Use it:

```bash
rc-offline evaluate {shlex.quote(str(out))} --robot ROBOT --task TASK
rc-offline transfer --init {shlex.quote(str(out))} --source {dataset['source']} --robot ROBOT --task TASK --budget 1k
```
"""


def command_line() -> str:
    """This process's command line, for the model card."""
    return " ".join(["rc-offline", *map(shlex.quote, sys.argv[1:])])
