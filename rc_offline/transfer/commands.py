"""CLI subcommands of the transfer domain: ``transfer``, ``pretrain``, ``evaluate`` and
``export-replay``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

from rc_offline.transfer.config import add_config_flags, config_from_args


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("transfer", help="train a target policy from source data + a target budget",
                       description="Algorithm 1 (single transfer) and its baselines. With no "
                       "flags: arm1/euclid mixed dataset -> arm2/manhattan, budget 1k (V5a).")
    groups = add_config_flags(p)
    output, execution = groups["evaluation and output"], groups["execution"]
    output.add_argument("--out", type=Path, default=None,
                        help="run directory (default runs/<kind>-<robot>-<task>-b<budget>-"
                        "s<seed>); with --seeds, the folder of their seed<k> directories")
    output.add_argument("--overwrite", action="store_true",
                        help="replace an existing run directory")
    output.add_argument("--no-video", dest="video", action="store_false",
                        help="skip the final policy video (policy-ROBOT-TASK.mp4/.png, ~1 s)")
    execution.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    execution.add_argument("--seeds", default=None, metavar="0-4|0,2,5",
                           help="several seeds in this one process, their updates stacked "
                           "into one batched update (the seed axis); each seed still writes "
                           "its own run directory: OUT/seed<k> with --out, else the default "
                           "per seed")
    execution.add_argument("--resume", type=Path, nargs="+", default=None, metavar="RUN",
                           help="continue interrupted runs from their last checkpoints "
                           "(several runs of one config continue together, as --seeds)")
    execution.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=cmd_transfer)
    add_pretrain_command(sub)

    e = sub.add_parser("evaluate", help="normalised score of a run's or a pretrained "
                       "learner's policy on any world whose layout it fits")
    e.add_argument("run", type=Path, help="run directory or learner folder")
    e.add_argument("--robot", default=None,
                   help="robot card (default: the run's target, the learner's source world)")
    e.add_argument("--task", default=None,
                   help="task card (default: the run's target, the learner's source world)")
    e.add_argument("--episodes", type=int, default=50)
    e.add_argument("--video", action="store_true",
                   help="also write policy-ROBOT-TASK.mp4 (3 evaluation episodes, goal "
                   "marked) and its still .png into the run directory")
    e.set_defaults(handler=cmd_evaluate)

    r = sub.add_parser("export-replay", help="a run's target steps as a LeRobot dataset "
                       "(a source policy's training buffer: D4RL's medium-replay)",
                       description="Every target step a run took, in order, as episodes: "
                       "the replay buffer of `transfer --baseline target` on a source world.")
    r.add_argument("run", type=Path, help="run directory")
    r.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    r.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    r.set_defaults(handler=cmd_export_replay)


def seed_list(text: str) -> list[int]:
    """``0-4`` -> [0, 1, 2, 3, 4]; ``0,2,5`` -> [0, 2, 5]; distinct seeds >= 0."""
    from rc_offline.errors import RcOfflineError

    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            seeds += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise RcOfflineError(f"--seeds: expected distinct seeds >= 0 like 0-4 or 0,2,5, got "
                             f"{text!r}")
    return seeds


def default_out(config, seed: int) -> Path:
    kind = config.baseline if config.baseline != "none" else config.algorithm
    return Path("runs") / f"{kind}-{config.robot}-{config.task}-b{config.budget}-s{seed}"


def partial_of(path: Path) -> Path:
    """The ``NAME.partial`` directory a run at ``path`` (finished name or partial) lives in
    while it runs."""
    from rc_offline.transfer.rundir import PARTIAL, finished_path

    final = finished_path(Path(path))
    return final.with_name(final.name + PARTIAL)


def after_write_error(partial: Path) -> str:
    """What to run once a failed write (full disk, ...) is fixed: resume the run where its
    directory survived (it has a checkpoint, or it is a resumed run), else start it again."""
    from rc_offline.transfer.rundir import CHECKPOINT

    if (partial / CHECKPOINT).exists():
        return f"continue from its last checkpoint with rc-offline transfer --resume {partial}"
    if (partial / "config.yaml").exists():
        return f"continue with rc-offline transfer --resume {partial}"
    return "run the same transfer again (no checkpoint had been written, so nothing was kept)"


def run_outs(config, seeds: list[int] | None, seed: int, out: Path | None) -> list[Path]:
    """The run directory of each seed: ``--out`` itself for one ``--seed``, ``OUT/seed<k>``
    for ``--seeds`` (the layout of ``rc-offline run``), else the default per seed."""
    if seeds is None:
        return [out or default_out(config, seed)]
    return [out / f"seed{k}" if out else default_out(config, k) for k in seeds]


def cmd_transfer(args: argparse.Namespace) -> int:
    from rc_offline.errors import as_write_error, release_frames
    from rc_offline.transfer.loop import resume_transfers, run_transfer_seeds

    partial = None
    try:
        if args.resume is not None:
            partial = partial_of(args.resume[0])
            results = resume_transfers(args.resume, progress=not args.quiet, video=args.video)
        else:
            config = config_from_args(args)
            several = None if args.seeds is None else seed_list(args.seeds)
            seeds = several or [args.seed]
            outs = run_outs(config, several, args.seed, args.out)
            partial = partial_of(outs[0])
            results = run_transfer_seeds(config, seeds, outs, overwrite=args.overwrite,
                                         progress=not args.quiet, video=args.video)
    except Exception as err:
        # one place for every write of a run (config, metrics, checkpoint, plots, video,
        # summary, online source rollouts): the run's own files say the failing path, a
        # library's OSError (matplotlib's savefig) its filename, else the run directory
        if partial is None:
            raise
        failed = as_write_error(err, getattr(err, "filename", None) or partial)
        if failed is None:
            raise
        release_frames(err)  # a Ray worker lives on: close what the failed write held open
        raise failed.instead(after_write_error(partial)) from None
    for path, summary in results:
        print(f"run: {path}")
        success = float(summary["final_success"])  # NaN where a task has no success radius
        print(f"target {summary['target_world']}: normalised score "
              f"{float(summary['final_score']):.1f}, "
              + ("" if math.isnan(success) else f"success {success:.2f}, ")
              + f"return {float(summary['final_return']):.2f} (expert "
              f"{float(summary['expert_return']):.2f}), target steps "
              f"{summary['target_steps_used']}/{summary['target_budget']}, "
              f"{summary['wall_s']:.0f} s")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from rc_offline.config import read_yaml
    from rc_offline.envs.evaluation import ActorPolicy, evaluate, references
    from rc_offline.errors import RcOfflineError
    from rc_offline.learners.folder import is_learner
    from rc_offline.transfer.config import TransferConfig
    from rc_offline.transfer.rundir import load_policy

    if is_learner(args.run):
        robot, task, agent = learner_to_evaluate(args.run, args.robot, args.task)
    else:
        config_path = args.run / "config.yaml"
        if not config_path.exists():
            raise RcOfflineError(f"{args.run}: not a run directory (no config.yaml) nor a "
                                 "learner folder (no config.json)")
        data = read_yaml(config_path)  # one line for bad YAML or a file that is not a mapping
        config = TransferConfig.from_dict({k: v for k, v in data.items() if k != "seed"},
                                          str(config_path))
        robot, task = args.robot or config.robot, args.task or config.task
        agent = load_policy(args.run)
    result = evaluate(ActorPolicy(agent.act), robot, task, args.episodes)
    score = references(robot, task, args.episodes).score(result.mean_return)
    video = {}
    if args.video:
        from rc_offline.errors import writing
        from rc_offline.transfer.rundir import write_policy_video

        with writing(args.run, f"run rc-offline evaluate {args.run} --video again",
                     override=True):
            video = write_policy_video(args.run, ActorPolicy(agent.act), robot, task)
            video["video_episodes"] = video.pop("episodes")  # "episodes" is the evaluation's
    printed = {"world": f"{robot}/{task}", "normalised_score": round(score, 2),
               **result.as_dict(), **video}
    # strict JSON: a world without a success radius (locomotion) or a reference has null
    print(json.dumps({k: None if isinstance(v, float) and math.isnan(v) else v
                      for k, v in printed.items()}))
    return 0


def learner_to_evaluate(path: Path, robot: str | None, task: str | None):
    """(robot, task, agent) for ``evaluate LEARNER``: the learner's source world unless
    named, refused in one line where the learner's layout does not fit the world."""
    from rc_offline.learners.folder import check_init, load_agent, read_learner

    dataset = read_learner(path).config["dataset"]
    robot, task = robot or dataset["robot"], task or dataset["task"]
    return robot, task, load_agent(check_init(path, robot, task))


def cmd_export_replay(args: argparse.Namespace) -> int:
    from rc_offline.data.lerobot_io import write_dataset
    from rc_offline.transfer.replay import replay_transitions

    transitions = replay_transitions(args.run)
    out = write_dataset(transitions, args.out, overwrite=args.overwrite)
    print(json.dumps({"dataset": str(out), "frames": len(transitions),
                      "episodes": transitions.num_episodes,
                      "return_mean": round(float(transitions.episode_returns().mean()), 2)}))
    return 0

_PRETRAIN_HELP = {
    "updates": "gradient updates (the default: where the pretrained learners' curves level "
               "off, docs/RESULTS.md 'Pretrained learners')",
    "bc_weight": "weight of the TD3+BC-style term towards the data's actions",
    "batch_size": "transitions per update",
    "init_alpha": "SAC's initial entropy coefficient",
    "critic_layer_norm": "LayerNorm on the critics' hidden layers (transfers from the "
                         "learner keep it)",
    "eval_every": "updates between evaluations on the dataset's world (10 episodes each)",
    "eval_episodes": "episodes per evaluation during training",
    "score_episodes": "episodes of the final score in the model card (the evaluation set "
                      "goals are decided on)",
    "checkpoint_every": "updates between checkpoints (for --resume)",
    "threads": "torch CPU threads",
    "device": "auto, cpu or cuda",
    "source_robot": "robot card of a dataset without meta/rc_offline.json",
    "source_task": "task card of a dataset without meta/rc_offline.json",
    "from_run": "a trained run directory: its final policy becomes the learner, no update "
                "(the behaviour policy itself as a start; --source names the data transfers "
                "from it learn from)",
}


def add_pretrain_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pretrain", help="an offline learner trained on a source dataset alone",
                       description="Train the learner transfers start from (transfer --init) "
                       "on one dataset, once: a folder with model.safetensors, config.json and "
                       "a README.md model card.")
    p.add_argument("--source", default=None, help="dataset path or repo id")
    p.add_argument("--out", type=Path, default=None,
                   help="learner folder (default learners/<dataset name>)")
    from rc_offline.transfer.pretrain import PretrainSpec

    defaults = PretrainSpec()
    for f in dataclasses.fields(PretrainSpec):
        default = getattr(defaults, f.name)
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):  # a switch: type=bool would read "False" as True
            p.add_argument(flag, action="store_true", help=_PRETRAIN_HELP[f.name])
            continue
        p.add_argument(flag, type=type(default), default=default,
                       help=f"{_PRETRAIN_HELP[f.name]} (default {default!r})")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing learner")
    p.add_argument("--resume", type=Path, default=None, metavar="LEARNER",
                   help="continue an interrupted pretraining of this learner folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=cmd_pretrain)


def cmd_pretrain(args: argparse.Namespace) -> int:
    from rc_offline.errors import RcOfflineError
    from rc_offline.transfer.pretrain import (
        PretrainSpec,
        command_line,
        pretrain,
        resume_pretrain,
    )

    if args.resume is not None:
        out = resume_pretrain(args.resume, progress=not args.quiet, command=command_line())
    else:
        if not args.source:
            raise RcOfflineError("--source: name the dataset to pretrain on (a path or repo "
                                 "id), or continue one with --resume LEARNER")
        spec = PretrainSpec(**{f.name: getattr(args, f.name)
                               for f in dataclasses.fields(PretrainSpec)})
        if spec.updates < 1:
            raise RcOfflineError(f"--updates {spec.updates}: must be >= 1")
        out = args.out or Path("learners") / Path(str(args.source).rstrip("/")).name
        out = pretrain(args.source, out, spec, seed=args.seed, overwrite=args.overwrite,
                       progress=not args.quiet, command=command_line())
    config = json.loads((out / "config.json").read_text())
    print(json.dumps({"learner": str(out), "updates": config["updates"],
                      "scores": config["scores"], "wall_s": round(config["wall_s"], 1)}))
    return 0
