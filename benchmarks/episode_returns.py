"""Per-episode returns of one policy on the fixed evaluation set, sorted: how uneven a
policy's episodes are (why a few selection episodes cannot rank two policies).

    .venv/bin/python benchmarks/episode_returns.py learners/halfcheetah-medium \\
        halfcheetah-gravity-0.5 halfcheetah-forward --episodes 20
    .venv/bin/python benchmarks/episode_returns.py RUN ROBOT TASK --discarded
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path, help="a learner folder or a run directory")
    parser.add_argument("robot")
    parser.add_argument("task")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--discarded", action="store_true",
                        help="the actor the do-no-harm rule turned down (a run directory)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from rc_offline.envs.evaluation import EVAL_SEED, ActorPolicy
    from rc_offline.envs.rollout import episode_returns_of
    from rc_offline.learners.folder import is_learner, load_agent, read_learner
    from rc_offline.transfer.rundir import load_policy

    agent = (load_agent(read_learner(args.policy)) if is_learner(args.policy)
             else load_policy(args.policy, discarded=args.discarded))
    returns = episode_returns_of(args.robot, args.task, ActorPolicy(agent.act),
                                 EVAL_SEED + np.arange(args.episodes))
    print(f"{args.policy}{' (discarded)' * args.discarded} on {args.robot}/{args.task}, "
          f"{args.episodes} episodes: mean {returns.mean():.0f}, sorted "
          + " ".join(f"{r:.0f}" for r in np.sort(returns)))


if __name__ == "__main__":
    main()
