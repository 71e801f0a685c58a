"""Data subcommands: collect, annotate, export, import, push, pull, datasets."""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

from rc_offline.errors import RcOfflineError


def _rollout_module():
    try:
        from rc_offline.envs import rollout
    except ModuleNotFoundError as err:
        if err.name != "rc_offline.envs.rollout":
            raise
        raise RcOfflineError("rc_offline.envs.rollout is not installed in this checkout; "
                             "collect needs it to run policies") from None
    return rollout


def _rollout_transitions(**kwargs):
    """``rc_offline.envs.rollout.rollout_transitions``, imported when collect runs."""
    return _rollout_module().rollout_transitions(**kwargs)


def _rollout_with_poses(**kwargs):
    """``rollout_with_poses``: the same transitions plus the joint positions that camera
    views are rendered from."""
    return _rollout_module().rollout_with_poses(**kwargs)


def _load_run_policy(run: Path):
    """The policy of a run directory, for ``--policy run:PATH``: read by the layer that owns
    run directories (imported only when a policy names a run: it brings torch)."""
    from rc_offline.transfer.rundir import load_policy

    return load_policy(run)


def _camera_renderer(args: argparse.Namespace):
    """The renderer of ``--camera``, made before the rollout so a machine that cannot render
    fails in a second, not after it; None for state-only collection, which never imports
    the rendering code or creates a GL context."""
    if not args.camera:
        if args.camera_size is not None:
            raise RcOfflineError("--camera-size: give the cameras too, e.g. --camera top")
        return None
    from rc_offline.cards import card_family, load_robot

    if card_family(load_robot(args.robot)) != "reacher":
        raise RcOfflineError(f"--camera: camera views are rendered for reacher robots only; "
                             f"{args.robot} is a locomotion robot (collect it state-only)")
    from rc_offline.envs.render import PoseRenderer, check_cameras, check_image_size, use_egl

    cameras = check_cameras(args.camera)
    size = check_image_size(128 if args.camera_size is None else args.camera_size)
    use_egl()  # before collect's first `import mujoco`
    from rc_offline.cards import load_task

    return PoseRenderer(args.robot, cameras, size,
                        goal_radius=load_task(args.task).success_threshold)


# episodes of `collect` per family when --episodes is not given: a reacher episode is 50
# steps, a locomotion one up to 1000 (100 HalfCheetah episodes = 100k transitions)
DEFAULT_EPISODES = {"reacher": 1000, "locomotion": 100}
DEFAULT_POLICY = {"reacher": "mixed", "locomotion": "random"}


class _DefaultStr(str):
    """A parser default that knows it is one (equal to the plain value): ``collect`` swaps
    a reacher default it finds on a locomotion robot for that family's."""


class _DefaultInt(int):
    """See :class:`_DefaultStr`."""


def default_name(robot: str, task: str, policy: str) -> str:
    """``arm1-euclid-mixed``; a ``checkpoint:PATH`` policy becomes ``checkpoint-STEM``, a
    ``run:PATH`` one ``run-NAME`` (``run-stochastic-NAME``)."""
    if policy.startswith("checkpoint:"):
        policy = "checkpoint-" + Path(policy.split(":", 1)[1]).stem
    elif policy.startswith(("run:", "run-stochastic:")):
        kind, path = policy.split(":", 1)
        policy = f"{kind}-{Path(path.rstrip('/')).name}"
    raw = f"{Path(robot).stem}-{Path(task).stem}-{policy}"
    return re.sub(r"[^A-Za-z0-9._-]+", "-", raw)


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", file=sys.stderr, dynamic_ncols=True,
                disable=None)  # disabled when stderr is not a terminal


def collect_defaults(args: argparse.Namespace) -> None:
    """Fill ``--task``, ``--policy`` and ``--episodes`` left out, per the robot's family:
    a reacher collects ``mixed`` on ``euclid``, 1000 episodes; a locomotion robot ``random``
    on its base's forward task (``halfcheetah-forward``), 100 episodes."""
    defaults = [isinstance(getattr(args, k), _DefaultStr | _DefaultInt)
                for k in ("task", "policy", "episodes")]
    args.task, args.policy = str(args.task), str(args.policy)  # plain values from here on
    args.episodes = int(args.episodes)
    if not any(defaults):
        return
    from rc_offline.cards import card_family, list_cards, load_robot, load_task

    robot = load_robot(args.robot)
    family = card_family(robot)
    if family == "reacher":
        return  # the parser's defaults are the reacher's
    if defaults[0]:
        forward = [n for n in list_cards("tasks", "locomotion")
                   if load_task(n).base == robot.base and load_task(n).reward == "forward"]
        if not forward:
            raise RcOfflineError(f"--task: no shipped forward task for {robot.base}; name "
                                 "one with --task CARD")
        args.task = forward[0]
    if defaults[1]:
        args.policy = DEFAULT_POLICY[family]
    if defaults[2]:
        args.episodes = DEFAULT_EPISODES[family]


def cmd_collect(args: argparse.Namespace) -> int:
    from rc_offline.data.lerobot_io import (
        check_free,
        sigterm_as_interrupt,
        write_dataset,
        writer_lock,
    )

    collect_defaults(args)
    if args.episodes < 1:
        raise RcOfflineError(f"--episodes must be >= 1, got {args.episodes}")
    from rc_offline.data.buffer import DATASETS_DIR

    out = Path(args.out or DATASETS_DIR / default_name(args.robot, args.task, args.policy))
    repo_id = args.repo_id
    if repo_id is not None:
        from rc_offline.data.buffer import check_repo_id

        check_repo_id(repo_id)
    start = time.perf_counter()
    renderer = None
    try:
        with writer_lock(out), sigterm_as_interrupt():
            check_free(out, args.overwrite)  # before the rollout, not after it
            renderer = _camera_renderer(args)
            with _progress_bar(args.episodes, "collect") as bar:
                rollout = dict(robot=args.robot, task=args.task, policy=args.policy,
                               episodes=args.episodes, seed=args.seed, batch=args.batch,
                               progress=bar.update, load_run=_load_run_policy)
                if renderer is None:
                    transitions, frames = _rollout_transitions(**rollout), None
                else:
                    from rc_offline.envs.render import DatasetFrames

                    transitions, qpos = _rollout_with_poses(**rollout)
                    frames = DatasetFrames(renderer, qpos)
            with _progress_bar(transitions.num_episodes, "write") as bar:
                path = write_dataset(transitions, out, repo_id=repo_id,
                                     overwrite=args.overwrite, progress=bar.update,
                                     frames=frames)
    except KeyboardInterrupt:
        print(f"rc-offline collect: interrupted; no dataset written to {out}", file=sys.stderr)
        return 130
    finally:
        if renderer is not None:
            renderer.close()
    elapsed = time.perf_counter() - start
    returns = transitions.episode_returns()
    print(f"collected {transitions.num_episodes} episodes, {len(transitions)} frames "
          f"({transitions.num_episodes / elapsed:.1f} episodes/s, {elapsed:.1f} s); "
          f"mean return {returns.mean():.3f} +- {returns.std():.3f}")
    print(f"dataset: {path}")
    return 0


def _cards(robot: str | None, task: str | None, flags: tuple[str, str] = ("--robot", "--task")):
    """Cards named on the command line (None where not given); errors name the flag."""
    from rc_offline.cards import load_robot, load_task

    out = []
    for flag, value, load in ((flags[0], robot, load_robot), (flags[1], task, load_task)):
        try:
            out.append(None if value is None else load(value))
        except RcOfflineError as err:
            raise RcOfflineError(f"{flag}: {err}") from None
    return out[0], out[1]


def cmd_annotate(args: argparse.Namespace) -> int:
    from rc_offline.data.buffer import resolve_root
    from rc_offline.data.foreign import annotate

    robot, task = _cards(args.robot, args.task)
    try:
        path = annotate(resolve_root(args.dataset), robot, task, overwrite=args.overwrite)
    except KeyboardInterrupt:
        print(f"rc-offline annotate: interrupted; {args.dataset} unchanged", file=sys.stderr)
        return 130
    print(f"wrote robot {robot.name!r} and task {task.name!r} into {path}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    if args.format == "minari":
        from rc_offline.data.minari_io import export_minari

        out = export_minari(args.dataset, args.out, overwrite=args.overwrite)
        print(f"exported {args.dataset} to Minari dataset {args.out} in {out} "
              f"({time.perf_counter() - start:.1f} s)")
        return 0
    from rc_offline.data.mcap_io import export_mcap

    out = export_mcap(args.dataset, args.out, overwrite=args.overwrite)
    print(f"exported {args.dataset} to {out} ({out.stat().st_size / 1e6:.1f} MB, "
          f"{time.perf_counter() - start:.1f} s)")
    return 0


def import_format(path: str) -> str:
    """``mcap`` for a ``.mcap`` file, else ``minari`` (a Minari dataset id or folder)."""
    return "mcap" if Path(path).suffix == ".mcap" or Path(path).is_file() else "minari"


def cmd_import(args: argparse.Namespace) -> int:
    from rc_offline.data.buffer import DATASETS_DIR

    fmt = args.format or import_format(args.input)
    if fmt == "mcap" or Path(args.input).is_dir():
        stem = Path(args.input).stem
    else:  # a Minari id: mujoco/reacher/expert-v0 -> mujoco-reacher-expert-v0
        stem = args.input.strip("/").replace("/", "-")
    out = Path(args.out or DATASETS_DIR / Path(stem).name)
    if fmt == "mcap" and (args.robot or args.task):
        raise RcOfflineError("--robot/--task: an MCAP log from rc-offline export carries its "
                             "cards; drop the flags")
    try:
        if fmt == "minari":
            from rc_offline.data.minari_io import import_minari

            robot, task = _cards(args.robot, args.task)
            path = import_minari(args.input, out, robot=robot, task=task,
                                 repo_id=args.repo_id, overwrite=args.overwrite)
        else:
            from rc_offline.data.mcap_io import import_mcap

            path = import_mcap(args.input, out, repo_id=args.repo_id, overwrite=args.overwrite)
    except KeyboardInterrupt:
        print(f"rc-offline import: interrupted; no dataset written to {out}", file=sys.stderr)
        return 130
    print(f"imported {args.input} into {path}")
    return 0


def cmd_push(args: argparse.Namespace) -> int:
    from rc_offline.learners.folder import is_learner

    if is_learner(args.dataset):  # a pretrained learner goes as a model repo
        from rc_offline.learners.hub import push_learner

        push_learner(args.dataset, args.repo_id, private=args.private, dry_run=args.dry_run)
        url = f"https://huggingface.co/{args.repo_id}"
    else:
        from rc_offline.data.hub import push

        push(args.dataset, args.repo_id, private=args.private, dry_run=args.dry_run)
        url = f"https://huggingface.co/datasets/{args.repo_id}"
    if not args.dry_run:
        print(f"pushed {args.dataset} to {url}")
    return 0


def cmd_pull(args: argparse.Namespace) -> int:
    if args.learner:
        from rc_offline.learners.hub import pull_learner as pull
    else:
        from rc_offline.data.hub import pull

    path = pull(args.repo_id, revision=args.revision, out=args.out, overwrite=args.overwrite)
    print(f"pulled {args.repo_id} into {path}")
    return 0


def dataset_rows(root: Path) -> list[dict]:
    """One row per dataset directory under ``root`` (those with meta/info.json)."""
    rows = []
    for info_path in sorted(Path(root).glob("*/meta/info.json")):
        d = info_path.parent.parent
        row = {"name": d.name, "robot": "?", "task": "?", "policy": "?", "episodes": "?",
               "frames": "?", "mean_return": "?"}
        try:
            info = json.loads(info_path.read_text())
            row.update(episodes=info.get("total_episodes", "?"),
                       frames=info.get("total_frames", "?"),
                       robot=info.get("robot_type") or "?")
            meta = json.loads((d / "meta" / "rc_offline.json").read_text())
            row.update(robot=meta["robot"]["name"], task=meta["task"]["name"],
                       policy=str(meta.get("policy")),
                       mean_return=f"{meta['return_mean']:.3f}")
        except (OSError, ValueError, KeyError, TypeError):
            pass  # listed with what could be read
        rows.append(row)
    return rows


def cmd_datasets(args: argparse.Namespace) -> int:
    from rc_offline.data.buffer import DATASETS_DIR

    root = Path(args.root) if args.root else DATASETS_DIR
    rows = dataset_rows(root)
    if not rows:
        print(f"no datasets in {root}/ (collect one with: rc-offline collect)")
        return 0
    cols = ["name", "robot", "task", "policy", "episodes", "frames", "mean_return"]
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols}
    print("  ".join(c.ljust(widths[c]) for c in cols))
    for r in rows:
        print("  ".join(str(r[c]).ljust(widths[c]) for c in cols))
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="roll out a behaviour policy into a LeRobot dataset",
                       description="Roll out a behaviour policy in a (robot, task) world and "
                                   "write the transitions as a LeRobot v3.0 dataset.")
    p.add_argument("--robot", default="arm1", help="robot card name or YAML path (arm1; "
                   "locomotion: halfcheetah-v5, hopper-v5, ...)")
    p.add_argument("--task", default=_DefaultStr("euclid"),
                   help="task card name or YAML path (euclid; for a "
                   "locomotion robot its base's forward task, e.g. halfcheetah-forward)")
    p.add_argument("--policy", default=_DefaultStr(DEFAULT_POLICY["reacher"]),
                   help="reacher: expert, noisy-expert, mixed (default), random, zero, "
                   "human-like, expert-any-branch, noisy-expert-any-branch, mixed-any-branch "
                   "(experts that reach with either elbow branch), the same with "
                   "-minus-branch (either branch, the minus one in 65%% of episodes; "
                   "-minus-branch-80: 80%%); locomotion: random (default), zero; any robot: "
                   "run:PATH (the SAC policy of a trained rc-offline run, deterministic) or "
                   "run-stochastic:PATH (sampled)")
    p.add_argument("--episodes", type=int, default=_DefaultInt(DEFAULT_EPISODES["reacher"]),
                   help="episodes to collect (reacher 1000, locomotion 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of resets and policy noise (0)")
    p.add_argument("--batch", type=int, default=64, help="worlds stepped together (64)")
    p.add_argument("--out", default=None,
                   help="output directory (datasets/ROBOT-TASK-POLICY)")
    p.add_argument("--repo-id", default=None, help="repo id stored in the dataset (local/NAME)")
    p.add_argument("--camera", nargs="+", default=None, metavar="NAME",
                   help="render these cameras of the MJCF (top, side) headless and store them "
                   "as LeRobot video features observation.images.NAME (state only)")
    p.add_argument("--camera-size", type=int, default=None, metavar="PIXELS",
                   help="square image size of --camera, even, 16-512 (128)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.set_defaults(handler=cmd_collect)

    p = sub.add_parser("annotate", help="write robot and task cards into a dataset recorded "
                       "elsewhere", description="Write the robot and task cards into a LeRobot "
                       "v3.0 dataset that rc-offline did not write (meta/rc_offline.json), "
                       "after checking its features fit them, so it serves as a source "
                       "without --source-robot/--source-task.")
    p.add_argument("dataset", help="dataset directory or local USER/NAME")
    p.add_argument("--robot", required=True, help="robot card name or YAML path")
    p.add_argument("--task", required=True, help="task card name or YAML path")
    p.add_argument("--overwrite", action="store_true",
                   help="replace cards written by an earlier annotate")
    p.set_defaults(handler=cmd_annotate)

    p = sub.add_parser("export", help="export a dataset to MCAP or Minari")
    p.add_argument("dataset", help="dataset directory or local USER/NAME")
    p.add_argument("--format", choices=["mcap", "minari"], default="mcap",
                   help="mcap (a file) or minari (a dataset under $MINARI_DATASETS_PATH, "
                   "else ~/.minari/datasets) (mcap)")
    p.add_argument("out", help="output file, e.g. run.mcap; for minari the dataset id, "
                   "e.g. rc-offline/arm1-euclid-mixed-v0")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.set_defaults(handler=cmd_export)

    p = sub.add_parser("import", help="import an MCAP log or a local Minari dataset",
                       description="Write an MCAP log from rc-offline export, or a local "
                       "Minari dataset (an id under $MINARI_DATASETS_PATH or a folder; never "
                       "downloaded), as a LeRobot v3.0 dataset.")
    p.add_argument("input", help="input .mcap file, Minari dataset id or Minari dataset folder")
    p.add_argument("--format", choices=["mcap", "minari"], default=None,
                   help="input format (mcap for a file, else minari)")
    p.add_argument("--robot", default=None, help="minari: robot card of a dataset rc-offline "
                   "did not export (Gymnasium Reacher-v5 ones are known)")
    p.add_argument("--task", default=None, help="minari: task card of such a dataset")
    p.add_argument("--out", default=None, help="output dataset directory (datasets/STEM)")
    p.add_argument("--repo-id", default=None, help="repo id stored in the dataset (local/NAME)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.set_defaults(handler=cmd_import)

    p = sub.add_parser("push", help="upload a dataset or a pretrained learner to the Hugging "
                       "Face Hub")
    p.add_argument("dataset", help="dataset directory, or learner folder (rc-offline "
                   "pretrain's; pushed as a model repo)")
    p.add_argument("--repo-id", required=True, help="USER/NAME on the Hub")
    p.add_argument("--private", action="store_true", help="create a private repo")
    p.add_argument("--dry-run", action="store_true",
                   help="print the files and the dataset (or model) card; upload nothing")
    p.set_defaults(handler=cmd_push)

    p = sub.add_parser("pull", help="download a dataset or a pretrained learner from the "
                       "Hugging Face Hub")
    p.add_argument("repo_id", help="USER/NAME on the Hub")
    p.add_argument("--learner", action="store_true",
                   help="a pretrained learner (a model repo) into learners/NAME")
    p.add_argument("--revision", default=None, help="branch, tag or commit (v3.0)")
    p.add_argument("--out", default=None,
                   help="output directory (datasets/NAME, or learners/NAME with --learner)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.set_defaults(handler=cmd_pull)

    p = sub.add_parser("datasets", help="list local datasets")
    p.add_argument("--root", default=None,
                   help="directory holding datasets (datasets, or $RC_OFFLINE_DATASETS)")
    p.set_defaults(handler=cmd_datasets)
