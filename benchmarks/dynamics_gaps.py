"""How big is a robot gap in score terms? The measurement the drastic-gap cards were picked by.

For arm1 variants (a card field swept over values), prints the target world's references
(its 100-point return: model-based expert or stored reference; random; zero torque) and the
normalised score there of arm1's own model-based expert (a proxy of the source behaviour
policy) and, with ``--source-run``, of a trained source policy evaluated zero-shot. The
dynamics-gap study wants gaps where the zero-shot source policy scores at most 70.

    .venv/bin/python benchmarks/dynamics_gaps.py [--task euclid] [--source-run RUN ...]
        [--sweep joint_range=0.0:2.9,-0.3:2.9 payload_mass=1,2,5 joint_friction=0.3,0.4
                 obstacle=0.08:0.1:0.02,0.12:0.06:0.02] [--branches] [--score-against arm1]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.cards import RobotCard, load_robot, load_task  # noqa: E402
from rc_offline.envs.evaluation import ActorPolicy, evaluate, references  # noqa: E402
from rc_offline.envs.policies import (  # noqa: E402
    forced_branch_experts,
    make_policy,
    tuned_omega,
)

DEFAULT_SWEEP = ["joint_range=0.0:2.9,-0.3:2.9,0.3:2.9", "payload_mass=1.0,2.0,3.0,5.0",
                 "joint_friction=0.2,0.3,0.4", "actuator_gains=1.0:0.1,1.0:0.03,0.0:1.0,1.0:0.0"]


def candidates(sweep: list[str]) -> dict[str, RobotCard]:
    arm1 = load_robot("arm1")
    out = {"arm1": arm1}
    out |= {name: load_robot(name) for name in ("arm1-broken", "arm1-stop", "arm1-friction",
                                                   "arm1-obstacle")}
    for item in sweep:
        field, values = item.split("=")
        for text in values.split(","):
            parts = [float(v) for v in text.split(":")]
            value = tuple(parts) if len(parts) > 1 else parts[0]
            name = f"arm1[{field}={text}]"
            out[name] = dataclasses.replace(arm1, name=name, **{field: value})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="euclid")
    parser.add_argument("--source-run", nargs="*", type=Path, default=[],
                        help="run directories of source policies (e.g. a recipe's source "
                             "baseline), scored zero-shot on every candidate")
    parser.add_argument("--sweep", nargs="*", default=DEFAULT_SWEEP)
    parser.add_argument("--branches", action="store_true",
                        help="also score arm1's expert with each elbow branch forced (minus, "
                             "plus): which way of reaching a gap blocks, e.g. for an obstacle")
    parser.add_argument("--score-against", default=None, metavar="ROBOT",
                        help="normalise by this world's references (e.g. arm1: the gap's cost "
                             "against the unobstructed arm) instead of each candidate's own")
    args = parser.parse_args()
    from rc_offline.transfer.rundir import load_policy

    task = load_task(args.task)
    proxy = make_policy("expert", "arm1", task)
    experts = {"arm1 expert": proxy}
    if args.branches:
        omega = tuned_omega(load_robot("arm1"), task)
        experts |= dict(zip(("expert -", "expert +"), forced_branch_experts("arm1", omega),
                            strict=True))
    policies = [ActorPolicy(load_policy(run).act) for run in args.source_run]
    against = f"{args.score_against}'s" if args.score_against else "each world's own"
    print(f"task {task.name}; score = 100 (R - floor) / (R_ref - floor), {against} references")
    print(f"{'world':34s} {'R_ref':>7s} {'random':>7s} {'zero':>7s}"
          + "".join(f"  {name:>11s}" for name in experts)
          + "".join(f"  {'source ' + str(i):>9s}" for i in range(len(policies))))
    fixed = references(args.score_against, task) if args.score_against else None
    for name, robot in candidates(args.sweep).items():
        refs = fixed or references(robot, task)
        row = f"{name:34s} {refs.expert:7.2f} {refs.random:7.2f} {refs.zero:7.2f}"
        for expert in experts.values():
            row += f"  {refs.score(evaluate(expert, robot, task).mean_return):11.1f}"
        for policy in policies:
            row += f"  {refs.score(evaluate(policy, robot, task).mean_return):9.1f}"
        print(row, flush=True)


if __name__ == "__main__":
    main()
