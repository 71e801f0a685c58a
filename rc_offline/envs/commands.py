"""CLI subcommand of the worlds domain: ``worlds`` (the Gymnasium ids and what each makes)."""

from __future__ import annotations

import argparse


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "worlds", help="list the Gymnasium ids of rc-offline's worlds",
        description="The Gymnasium ids that `import rc_offline` registers: "
                    "gymnasium.make(ID) for one world, gymnasium.make_vec(ID, num_envs=N, "
                    "vectorization_mode='vector_entry_point') for N batched worlds; "
                    "robot= and task= (card names or YAML paths) pick another world.")
    p.set_defaults(handler=cmd_worlds)


def cmd_worlds(args: argparse.Namespace) -> int:
    from rc_offline import ENV_IDS
    from rc_offline.envs.ids import world_ids  # card files only: no Gymnasium, no MuJoCo

    worlds = world_ids(ENV_IDS)
    width = max(len(w.id) for w in worlds)
    for world in worlds:
        steps = "" if world.max_episode_steps is None else f", {world.max_episode_steps} steps"
        print(f"{world.id:{width}s}  {world.description}{steps}")
    return 0
