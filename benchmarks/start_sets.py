"""A set of two starts on the field's shifts: each ODRL recipe variant below, with the
data-cloning learner (``learners/<robot>-medium-bc2.5``: ``rc-offline pretrain --source
datasets/<robot>-medium --out learners/<robot>-medium-bc2.5 --updates 20000 --bc-weight 2.5``)
as a second starting candidate beside the recipe's learner, 3 seeds in one process each,
into ``runs/starts/<recipe>/<variant>/seed<k>``. Score them on 50 episodes with
``benchmarks/pretrain_goals.py --robots ROBOT --recipes RECIPE --groups runs/starts/RECIPE/VARIANT``.

    .venv/bin/python benchmarks/start_sets.py [--groups odrl-hopper-gravity:low_r_algo ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys

from rc_offline.experiments.jobs import config_argv
from rc_offline.experiments.recipes import load_recipe

GROUPS = ["odrl-hopper-gravity:low_r_algo", "odrl-hopper-gravity:low_r_no_dyn",
          "odrl-halfcheetah-gravity:low_r_algo", "odrl-halfcheetah-morph:low_r_no_dyn",
          "odrl-hopper-morph:low_r_no_dyn"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--groups", nargs="+", default=GROUPS, metavar="RECIPE:VARIANT")
    args = parser.parse_args()
    for group in args.groups:
        recipe, variant = group.split(":")
        robot = recipe.split("-")[1]
        config = dataclasses.replace(load_recipe(recipe).configs[variant], threads=1,
                                     start_candidates=[f"learners/{robot}-medium-bc2.5"])
        out = f"runs/starts/{recipe}/{variant}"
        argv = ["transfer", *config_argv(config), "--seeds", "0,1,2", "--out", out, "--quiet"]
        print(f"=== {group}: rc-offline {' '.join(argv)}", flush=True)
        subprocess.run([sys.executable, "-m", "rc_offline.cli", *argv], check=False)


if __name__ == "__main__":
    main()
