"""Whether a trained locomotion policy runs upright: its evaluation return and the share of
steps its torso is pitched past 90 degrees (a HalfCheetah on its back, SAC's known local
optimum), on the fixed evaluation episodes of its own world.

    .venv/bin/python benchmarks/posture.py runs/sources-2x/halfcheetah-v5-seed0-flipped.partial
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from rc_offline.cards import load_robot, load_task
from rc_offline.config import read_yaml
from rc_offline.envs.evaluation import EVAL_SEED
from rc_offline.envs.family import make_world
from rc_offline.transfer.rundir import load_policy

PITCH = 1  # observation index of the torso's pitch (rooty) in HalfCheetah, Hopper, Walker2d


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run directory (finished or .partial)")
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = read_yaml(args.run / "config.yaml")
    agent = load_policy(args.run)
    world = make_world(load_robot(config["robot"]), load_task(config["task"]))
    returns, flipped, steps = [], 0, 0
    for episode in range(args.episodes):
        obs, _ = world.reset(seed=EVAL_SEED + episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = world.step(agent.act(obs, deterministic=True))
            total, done = total + reward, terminated or truncated
            flipped += abs(obs[PITCH]) > np.pi / 2
            steps += 1
        returns.append(total)
    print(f"{args.run}: return {np.mean(returns):.1f} over {args.episodes} episodes, torso "
          f"pitched past 90 degrees on {flipped / steps:.1%} of {steps} steps")


if __name__ == "__main__":
    main()
