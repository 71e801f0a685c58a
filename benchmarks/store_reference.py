"""Store a world's reference return from a long SAC run (as D4RL stores its reference scores).

For worlds whose model-based expert does not apply (an under-actuated arm, or a post in the
workspace that its straight-line joint-space reaches run into), the 100-point
return of the normalised score is the best evaluation return of a long target-only SAC run on
that world (the fixed evaluation set is deterministic, so that policy really achieves it).
This reads the finished run directory and writes its entry into ``cards/references.yaml``
with the exact command, the card fingerprints (a changed card invalidates the entry) and the
date. Produce the run first, e.g.

    .venv/bin/rc-offline transfer --baseline target --robot arm1-broken --task euclid \\
        --budget 30k --updates 30000 --eval-every 5000 --seed 0 --out runs/ref/arm1-broken-euclid
    .venv/bin/python benchmarks/store_reference.py runs/ref/arm1-broken-euclid \\
        --command "rc-offline transfer --baseline target ..." --machine "2 vCPU Xeon"
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

import pandas as pd
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rc_offline.cards import load_robot, load_task  # noqa: E402
from rc_offline.envs.evaluation import REFERENCES_FILE, card_fingerprint  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="finished run directory of the long SAC run")
    parser.add_argument("--command", required=True, help="the command that produced the run")
    parser.add_argument("--machine", default="", help="where it ran")
    args = parser.parse_args()
    config = yaml.safe_load((args.run / "config.yaml").read_text())
    if config.get("baseline") != "target":
        sys.exit(f"{args.run}: not a target-only SAC run (baseline {config.get('baseline')!r})")
    metrics = pd.read_csv(args.run / "metrics.csv")
    best = metrics.loc[metrics["eval_return"].idxmax()]
    robot, task = load_robot(config["robot"]), load_task(config["task"])
    entries = yaml.safe_load(REFERENCES_FILE.read_text()) if REFERENCES_FILE.exists() else {}
    entries[f"{robot.name}/{task.name}"] = {
        "return": round(float(best["eval_return"]), 4),
        "episodes": int(config["eval_episodes"]),
        "at_updates": int(best["updates"]),
        "final_return": round(float(metrics["eval_return"].iloc[-1]), 4),
        "command": args.command,
        "machine": args.machine,
        "date": datetime.date.today().isoformat(),
        "robot_fingerprint": card_fingerprint(robot),
        "task_fingerprint": card_fingerprint(task),
    }
    header = ("# Reference returns of worlds where the model-based expert may fall short of\n"
              "# near-optimal (an under-actuated arm, a post in the workspace): the best evaluation\n"
              "# return of a long target-only SAC run on that world, with the command that\n"
              "# produced it. The 100 of the normalised score is the better of this and the\n"
              "# expert. Written by benchmarks/store_reference.py; an entry holds only for the\n"
              "# card fingerprints.\n")
    REFERENCES_FILE.write_text(header + yaml.safe_dump(entries, sort_keys=True, width=200))
    print(f"{robot.name}/{task.name}: reference return {best['eval_return']:.4f} "
          f"(updates {int(best['updates'])}) -> {REFERENCES_FILE}")


if __name__ == "__main__":
    main()
