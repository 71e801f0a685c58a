"""Which source transitions does a target world reproduce? The feasible share by joint speed.

Rolls out a behaviour policy in the source world, replays every (s, a) in each target world
(the ground-truth feasibility check of the run diagnostics) and prints the share of
transitions whose next state the target reproduces, binned by the fastest joint speed after
the step. A gap that leaves no moving transition feasible (dry friction) gives Δr_dyn nothing
to select among; one that blocks some ways of moving (a stop, a post) leaves the others.

    .venv/bin/python benchmarks/feasibility_by_speed.py [--policy mixed] [--episodes 100]
        [--targets arm1-friction arm1-obstacle arm1-stop]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.cards import load_robot  # noqa: E402
from rc_offline.compensation.diagnostics import FEASIBLE_GAP, feasibility_gap  # noqa: E402
from rc_offline.envs.rollout import rollout_transitions  # noqa: E402

SPEED_BINS = (0.0, 0.1, 0.5, 2.0, np.inf)  # rad/s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="arm1")
    parser.add_argument("--task", default="euclid")
    parser.add_argument("--policy", default="mixed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--targets", nargs="+",
                        default=["arm1-friction", "arm1-obstacle", "arm1-stop", "arm1-broken"])
    args = parser.parse_args()
    t = rollout_transitions(args.source, args.task, args.policy, args.episodes, seed=args.seed)
    speed = np.abs(t.next_observation[:, 6:8]).max(axis=1)
    bins = list(zip(SPEED_BINS[:-1], SPEED_BINS[1:], strict=True))
    print(f"{args.source}/{args.task} {args.policy}, {len(speed)} transitions; feasible = "
          f"replayed next state within {FEASIBLE_GAP} of the recorded one")
    print(f"{'target':16s} {'all':>5s}" + "".join(f"  |qd| {lo:g}-{hi:g}" for lo, hi in bins))
    print(f"{'share of data':16s} {1.0:5.2f}"
          + "".join(f"  {((speed >= lo) & (speed < hi)).mean():>{len(f'|qd| {lo:g}-{hi:g}') }.2f}"
                    for lo, hi in bins))
    for name in args.targets:
        ok = feasibility_gap(load_robot(name), t.observation, t.action,
                             t.next_observation) <= FEASIBLE_GAP
        row = f"{name:16s} {ok.mean():5.2f}"
        for lo, hi in bins:
            m = (speed >= lo) & (speed < hi)
            row += f"  {ok[m].mean() if m.any() else float('nan'):>{len(f'|qd| {lo:g}-{hi:g}')}.2f}"
        print(row)


if __name__ == "__main__":
    main()
