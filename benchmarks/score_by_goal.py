"""Where does a policy lose its score? Normalised score on the goals one elbow branch cannot
reach, and on the others.

A goal of the fixed evaluation set counts as blocked where arm1's expert with the minus elbow
branch forced loses more than ``--margin`` of return to the expert with the plus branch (on
``arm1-obstacle`` these are the goals whose minus-branch reach runs into the post; on
``arm1-stop``, every goal). Each variant's policies (``ROOT/VARIANT/seed*``) are evaluated on
the same goals and their per-goal returns averaged over seeds.

    .venv/bin/python benchmarks/score_by_goal.py runs/s9/dyn-obstacle [--robot arm1-obstacle]
        [--task euclid] [--variants dyn_obstacle_low_r_algo dyn_obstacle_low_r_no_dyn ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.cards import load_robot, load_task  # noqa: E402
from rc_offline.envs.evaluation import ActorPolicy, episode_returns, references  # noqa: E402
from rc_offline.envs.policies import forced_branch_experts, tuned_omega  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="a recipe's run directory, e.g. runs/s9/dyn-obstacle")
    parser.add_argument("--robot", default="arm1-obstacle")
    parser.add_argument("--task", default="euclid")
    parser.add_argument("--variants", nargs="*", default=None,
                        help="variant directories under ROOT (default: all)")
    parser.add_argument("--margin", type=float, default=1.0)
    args = parser.parse_args()
    from rc_offline.transfer.rundir import load_policy

    robot, task = load_robot(args.robot), load_task(args.task)
    refs = references(robot, task)
    omega = tuned_omega(robot, task)
    minus, plus = (episode_returns(expert, robot, task)[0]
                   for expert in forced_branch_experts(robot, omega))
    blocked = plus - minus > args.margin

    def row(name: str, returns: np.ndarray, note: str = "") -> str:
        parts = [refs.score(returns.mean()), refs.score(returns[blocked].mean()),
                 refs.score(returns[~blocked].mean())]
        return f"{name:36s}" + "".join(f" {p:8.1f}" for p in parts) + note

    print(f"{robot.name}/{task.name}: {blocked.sum()} of {len(blocked)} goals blocked for the "
          f"minus branch; score against {refs.reference}")
    print(f"{'policy':36s} {'all':>8s} {'blocked':>8s} {'free':>8s}")
    print(row("expert, minus branch forced", minus))
    print(row("expert, plus branch forced", plus))
    variants = args.variants or sorted(p.name for p in args.root.iterdir() if p.is_dir())
    for variant in variants:
        seeds = sorted((args.root / variant).glob("seed*[0-9]"))
        runs = [episode_returns(ActorPolicy(load_policy(s).act), robot, task)[0] for s in seeds
                if (s / "checkpoint.safetensors").exists()]
        if runs:
            print(row(variant, np.mean(runs, axis=0), f"  ({len(runs)} seeds)"))


if __name__ == "__main__":
    main()
