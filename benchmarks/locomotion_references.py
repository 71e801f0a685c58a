"""ODRL's reference returns next to what a random policy gets on our Gymnasium v5 worlds.

ODRL (OffDynamicsRL/off-dynamics-rl@34bba73, envs/infos.py) measured its REF_MIN_SCORE on
gym 0.18's MuJoCo models; this prints, for every card of ``cards/odrl-references.yaml``,
ODRL's floor and expert beside the mean return of uniform random and zero actions on the
fixed evaluation set of our v5 world, and how far the two floors lie apart in points of
ODRL's scale. With ``--policy RUN`` it adds the zero-shot return of a trained policy (a run
directory) on every world of its robot.

    .venv/bin/python benchmarks/locomotion_references.py --episodes 50
    .venv/bin/python benchmarks/locomotion_references.py --policy runs/sources/hopper-v5
    .venv/bin/python benchmarks/locomotion_references.py --bases Walker2d-v5 Ant-v5
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from rc_offline.cards import load_robot, load_task
from rc_offline.config import read_yaml
from rc_offline.envs.evaluation import ODRL_REFERENCES_FILE, ActorPolicy, evaluate
from rc_offline.envs.policies import make_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--policy", type=Path, default=None,
                        help="a run directory: its policy zero-shot on every world of its robot")
    parser.add_argument("--bases", nargs="+", default=None,
                        help="only the worlds of these base models (e.g. Walker2d-v5 Ant-v5)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    worlds = read_yaml(ODRL_REFERENCES_FILE)["worlds"]
    agent = robot_base = None
    if args.policy is not None:
        from rc_offline.transfer.rundir import load_policy

        agent = load_policy(args.policy)
        robot_base = load_robot(read_yaml(args.policy / "config.yaml")["robot"]).base
    print("| world | ODRL task | ODRL min | ODRL max | random (ours) | zero (ours) | "
          "random - ODRL min (points) |" + (" zero-shot return | score |" if agent else ""))
    print("|---|---|---:|---:|---:|---:|---:|" + ("---:|---:|" if agent else ""))
    for name, entry in worlds.items():
        robot, task = load_robot(name), load_task(entry["task"])
        if (agent is not None and robot.base != robot_base) or (
                args.bases is not None and robot.base not in args.bases):
            continue
        start = time.perf_counter()
        lo, hi = float(entry["min"]), float(entry["max"])
        random, zero = (evaluate(make_policy(p, robot, task), robot, task,
                                 args.episodes).mean_return for p in ("random", "zero"))
        row = (f"| {name} | {entry['odrl']} | {lo:.1f} | {hi:.1f} | {random:.1f} | {zero:.1f} "
               f"| {100 * (random - lo) / (hi - lo):+.2f} |")
        if agent is not None:
            shot = evaluate(ActorPolicy(agent.act), robot, task, args.episodes).mean_return
            row += f" {shot:.1f} | {100 * (shot - lo) / (hi - lo):.1f} |"
        print(row + f"  <!-- {time.perf_counter() - start:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
