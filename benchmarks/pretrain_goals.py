"""Pretrained starts on the field's shifts: every goal of "pretrain once, transfer from it"
decided on the 50-episode evaluation set.

For each robot it reads the `medium` policy (the run that wrote the dataset) and the learner
pretrained on the dataset (``learners/<robot>-medium``), and for each ODRL recipe the final
policy of every finished seed of every variant. Each is evaluated deterministically on 50
fixed episodes of the world in question (``rc-offline evaluate``'s default), not on the runs'
own 10-episode evaluations; the evaluations are cached in ``--cache`` (keyed by the policy
file's size and modification time), so a second call costs nothing.

- G1: the learner on its own source world against the `medium` policy (>=, and +5 on two);
- G2: per shift and budget, the final mean >= max(pretrained zero-shot, medium zero-shot) - 1
  and no seed more than 5 below that maximum;
- G3: at 10k, >= that maximum + 10 on 4 of the 8 shifts; Hopper under half gravity >= 33;
- G4: at 10k, the best compensation (classifier, model, both) >= no compensation + 5 on 3 of
  the 6 real gaps.

    .venv/bin/python benchmarks/pretrain_goals.py [--robots halfcheetah hopper]
        [--recipes odrl-halfcheetah-gravity ...] [--figure docs/figures/odrl-pretrained.png]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from rc_offline.experiments.recipes import load_recipe

ROBOTS = ("halfcheetah", "hopper", "walker2d")
KINDS = ("gravity", "friction", "kinematic", "morph")
REAL_GAPS = {"odrl-halfcheetah-gravity", "odrl-halfcheetah-kinematic", "odrl-halfcheetah-morph",
             "odrl-hopper-gravity", "odrl-hopper-friction", "odrl-hopper-morph"}
COMPENSATED = ("algo", "model", "both", "inverse")  # variants that compensate the dynamics gap
# variant name endings: the pretrained learner, the data's own policy, each ending with the
# averaged actor (actor_average), and the learner with LayerNorm critics
STARTS = ("", "_policy", "_avg", "_policy_avg", "_ln")
MEDIUM_RUNS = {"halfcheetah": "runs/sources/halfcheetah-v5-utd0.25",
               "hopper": "runs/sources/hopper-v5-utd0.5",
               "walker2d": "runs/sources/walker2d-v5-utd0.5"}


class Evaluations:
    """50-episode evaluations of policies (run directories or learner folders), cached."""

    def __init__(self, cache: Path, episodes: int):
        self.cache, self.episodes = cache, episodes
        self.known = json.loads(cache.read_text()) if cache.exists() else {}

    def _key(self, path: Path, robot: str, task: str, discarded: bool) -> str | None:
        weights = path / ("model.safetensors" if (path / "config.json").exists()
                          else "checkpoint.safetensors")
        if not weights.exists():
            return None
        stat = weights.stat()
        key = f"{path}|{stat.st_size}|{stat.st_mtime_ns}|{robot}/{task}|{self.episodes}"
        return key + "|discarded" if discarded else key

    def score(self, path: str | Path, robot: str, task: str,
              discarded: bool = False) -> float | None:
        """Normalised score of ``path``'s deterministic policy on ``robot/task``;
        ``discarded``: of the learned actor the do-no-harm rule turned down (None where the
        run kept none)."""
        path = Path(path)
        key = self._key(path, robot, task, discarded)
        if key is None:
            return None
        if key not in self.known:
            self.known[key] = self._evaluate(path, robot, task, discarded)
            self.cache.parent.mkdir(parents=True, exist_ok=True)
            self.cache.write_text(json.dumps(self.known, indent=1))
        return self.known[key]

    def _evaluate(self, path: Path, robot: str, task: str, discarded: bool) -> float | None:
        from rc_offline.envs.evaluation import ActorPolicy, evaluate, normalised_score
        from rc_offline.errors import RcOfflineError
        from rc_offline.learners.folder import is_learner, load_agent, read_learner
        from rc_offline.transfer.rundir import load_policy

        try:
            agent = (load_agent(read_learner(path)) if is_learner(path)
                     else load_policy(path, discarded=discarded))
        except RcOfflineError:  # a run that kept no discarded actor
            return None
        result = evaluate(ActorPolicy(agent.act), robot, task, self.episodes)
        score = normalised_score(result.mean_return, robot, task, self.episodes)
        print(f"  evaluated {path}{' (discarded)' * discarded} on {robot}/{task}: "
              f"{score:.1f}", flush=True)
        return score


def seeds_of(runs: Path, recipe: str, variant: str) -> list[Path]:
    return sorted(p.parent for p in (runs / recipe / variant).glob("seed*/summary.json"))


def shown(values: list[float]) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.1f} (1)"
    return f"{np.mean(values):.1f} ± {np.std(values):.1f} ({len(values)})"


def robot_learners(learners: Path, robot: str, kind: str = "") -> list[Path]:
    """The learners of a robot's `medium` data: seed 0's ``<robot>-medium`` and the other
    pretraining seeds' ``<robot>-medium-s<k>`` (with a ``kind``, ``<robot>-medium-<kind>``
    and ``<robot>-medium-<kind>-s<k>``: learners pretrained with other settings)."""
    stem = f"{robot}-medium" + (f"-{kind}" if kind else "")
    return sorted(p for p in [learners / stem, *learners.glob(f"{stem}-s[0-9]*")]
                  if (p / "config.json").exists())


def g1(evals: Evaluations, robots: list[str], learners: Path, kind: str = "") -> list[str]:
    named = f" `{kind}`" if kind else ""
    lines = [f"| robot | medium policy | pretrained learners{named} (seeds) | difference | G1 |",
             "|---|---:|---:|---:|---|"]
    for robot in robots:
        world = (f"{robot}-v5", f"{robot}-forward")
        medium = evals.score(MEDIUM_RUNS[robot], *world)
        scores = [evals.score(p, *world) for p in robot_learners(learners, robot, kind)]
        if medium is None or not scores:
            lines.append(f"| {robot} | {_f(medium)} | — | — | not measured |")
            continue
        mean = float(np.mean(scores))
        verdict = ("a lead (fewer than 3 seeds)" if len(scores) < 3 else
                   "met (+5)" if mean >= medium + 5 else "met" if mean >= medium else "missed")
        lines.append(f"| {robot} | {medium:.1f} | {shown(scores)} | {mean - medium:+.1f} | "
                     f"{verdict} |")
    return lines


def zero_shot_lines(evals: Evaluations, paths: list[Path]) -> list[str]:
    """Each policy (run directory or learner folder) on its robot's source world and the
    four shifts of ODRL's middle level."""
    lines = ["| policy | " + " | ".join(("none", *KINDS)) + " |", "|---|" + "---:|" * 5]
    for path in paths:
        base = _robot_of(path).split("-")[0]
        worlds = [f"{base}-v5", f"{base}-gravity-0.5", f"{base}-friction-0.5",
                  f"{base}-kinematic-medium", f"{base}-morph-medium"]
        scores = [evals.score(path, w, f"{base}-forward") for w in worlds]
        lines.append(f"| {path} | " + " | ".join(_f(v) for v in scores) + " |")
    return lines


def _robot_of(path: Path) -> str:
    from rc_offline.config import read_yaml

    if (path / "config.json").exists():
        return json.loads((path / "config.json").read_text())["dataset"]["robot"]
    return read_yaml(path / "config.yaml")["robot"]


def group_lines(evals: Evaluations, groups: list[Path]) -> list[str]:
    """Transfers run outside a recipe (``transfer --seeds 0-2 --out DIR``): each group's
    start, its seeds' final policies and the start the do-no-harm rule kept."""
    from rc_offline.config import read_yaml

    lines = ["| runs | target | start zero-shot | final (50 ep.) | lowest seed | start kept |",
             "|---|---|---:|---:|---:|---:|"]
    for group in groups:
        runs = sorted(p.parent for p in group.glob("seed*/summary.json"))
        config = read_yaml(runs[0] / "config.yaml")
        world = (config["robot"], config["task"])
        start = evals.score(config["init"], *world) if config.get("init") else None
        scores = [evals.score(p, *world) for p in runs]
        kept = sum(_chosen(p) == "initial" for p in runs)
        lines.append(f"| {group} | {world[0]} | {_f(start)} | {shown(scores)} | "
                     f"{min(scores):.1f} | {kept} of {len(runs)} |")
    return lines


def _chosen(run: Path) -> str | None:
    return (json.loads((run / "summary.json").read_text()).get("selection") or {}).get("chosen")


def selection_and_compute(runs: Path, recipes: list[str], learners: Path,
                          robots: list[str]) -> list[str]:
    """How often the do-no-harm rule kept the start, and the core-hours: each variant's
    seeds share one single-threaded process, so its seed 0's wall counts once."""
    kept = total = 0
    transfer_s = 0.0
    for recipe in recipes:
        for variant in load_recipe(recipe).configs:
            seeds = seeds_of(runs, recipe, variant)
            chosen = [_chosen(p) for p in seeds]
            kept += chosen.count("initial")
            total += sum(c is not None for c in chosen)
            if seeds:
                transfer_s += json.loads((seeds[0] / "summary.json").read_text())["wall_s"]
    pretrain_s = sum(json.loads((p / "config.json").read_text())["wall_s"]
                     for r in robots for p in robot_learners(learners, r))
    return [f"the do-no-harm rule kept the starting policy in {kept} of {total} runs",
            f"transfer processes: {transfer_s / 3600:.2f} core-hours; pretraining of the "
            f"learners read above: {pretrain_s / 3600:.2f} core-hours"]


def selected_runs(runs: Path, recipes: list[str]):
    """Each finished run of the recipes that chose between its start and its final policy:
    (recipe, variant, config, run directory, its summary's ``selection``)."""
    for recipe in recipes:
        for variant, config in load_recipe(recipe).configs.items():
            for run in seeds_of(runs, recipe, variant):
                selection = json.loads((run / "summary.json").read_text()).get("selection")
                if selection:
                    yield recipe, variant, config, run, selection


def average_line(what: str, values: list[float]) -> list[str]:
    """One line: the mean of ``values`` and their range (none where there are none)."""
    if not values:
        return []
    return [f"{what}: {np.mean(values):+.1f} on average over {len(values)} runs (from "
            f"{min(values):+.1f} to {max(values):+.1f})"]


def rule_lines(evals: Evaluations, runs: Path, recipes: list[str]) -> list[str]:
    """What the do-no-harm rule bought: in each run where it kept the start, the learned
    actor it turned down against the start it kept, on the 50 episodes."""
    lines, costs = [], []
    for recipe, variant, config, run, selection in selected_runs(runs, recipes):
        if selection["chosen"] != "initial":
            continue
        learned = evals.score(run, config.robot, config.task, discarded=True)
        if learned is None:  # run before discarded actors were kept
            continue
        kept = evals.score(run, config.robot, config.task)
        costs.append(kept - learned)
        lines.append(f"- {recipe} {variant} {run.name}: kept the start {kept:.1f}, "
                     f"turned down {learned:.1f} ({kept - learned:+.1f})")
    return lines + average_line("the rule's gain over the actors it turned down", costs)


def margin_lines(evals: Evaluations, runs: Path, recipes: list[str]) -> list[str]:
    """What the margin bought: in each run where the start returned more on the selection
    episodes but not by the margin, the final actor kept against the start it would have
    kept without one, on the 50 episodes."""
    lines, gains = [], []
    for recipe, variant, config, run, selection in selected_runs(runs, recipes):
        lead = selection["initial_return"] - selection["final_return"]
        if not selection.get("margin") or selection["chosen"] != "final" or lead <= 0:
            continue
        start = selection.get("start_learner", config.init)
        kept = evals.score(run, config.robot, config.task)
        plain = evals.score(start, config.robot, config.task)
        se = selection["difference_se"]
        gains.append(kept - plain)
        lines.append(f"- {recipe} {variant} {run.name}: the start led by {lead:.0f} "
                     f"(standard error {'none' if se is None else f'{se:.0f}'}, "
                     f"{selection['compared_episodes']} episodes); kept the final "
                     f"{kept:.1f} for the start's {plain:.1f} ({kept - plain:+.1f})")
    return lines + average_line("the margin's gain over the plain comparison", gains)


def recipe_rows(evals: Evaluations, runs: Path, recipe: str, learners: Path) -> dict:
    """Zero-shots and each variant's 50-episode final scores on the recipe's target."""
    loaded = load_recipe(recipe)
    config = loaded.configs["low_r_algo"]
    robot, task = config.robot, config.task
    base = recipe.split("-")[1]
    learner = config.init or str(learners / f"{base}-medium")
    row = {"recipe": recipe, "medium": evals.score(MEDIUM_RUNS[base], robot, task),
           "pretrained": evals.score(learner, robot, task), "variants": {}, "starts": {}}
    for variant, variant_config in loaded.configs.items():
        scores = [evals.score(p, robot, task) for p in seeds_of(runs, recipe, variant)]
        if scores:
            row["variants"][variant] = [s for s in scores if s is not None]
            if own_start(variant_config.init, learner):
                row["starts"][variant] = evals.score(variant_config.init, robot, task)
    return row


def own_start(init: str, learner: str) -> bool:
    """Whether a variant starts from a learner of its own (other settings), whose zero-shot
    joins its bar; a learner made from the data's policy scores as the `medium` policy."""
    if not init or init == learner:
        return False
    config = json.loads((Path(init) / "config.json").read_text())
    return config.get("algorithm") != "sac"  # "sac": made --from-run, the policy itself


def bar(row: dict, variant: str | None = None) -> float | None:
    """The zero-shot a variant's final policy is held to: the best of the `medium` policy,
    the recipe's learner and the variant's own start."""
    known = [v for v in (row["medium"], row["pretrained"], row["starts"].get(variant))
             if v is not None]
    return max(known) if known else None


def g2_lines(rows: list[dict]) -> list[str]:
    lines = ["| recipe | medium zero-shot | pretrained zero-shot | variant | final (50 ep.) | "
             "lowest seed | G2 |", "|---|---:|---:|---|---:|---:|---|"]
    for row in rows:
        for variant, scores in sorted(row["variants"].items()):
            if not scores:
                continue
            best = bar(row, variant)
            if best is None or variant.startswith(("target", "source")):
                verdict = "—"
            else:
                ok = np.mean(scores) >= best - 1 and min(scores) >= best - 5
                verdict = "met" if ok else "missed"
            start = row["starts"].get(variant, row["pretrained"])
            lines.append(f"| {row['recipe']} | {_f(row['medium'])} | {_f(start)} | "
                         f"{variant} | {shown(scores)} | {min(scores):.1f} | {verdict} |")
    return lines


def g3_g4_lines(rows: list[dict]) -> list[str]:
    lines, above, gains = [], 0, 0
    for row in rows:
        high = {v: s for v, s in row["variants"].items()
                if v.startswith("high_r") and s and not v.endswith("scratch")}
        if not high or bar(row) is None:
            continue
        # the variant furthest above its own bar (a start of its own raises the bar)
        top_variant, top, best = max(((v, float(np.mean(s)), bar(row, v))
                                      for v, s in high.items()), key=lambda t: t[1] - t[2])
        above += top >= best + 10
        line = (f"- {row['recipe']}: best at 10k {top_variant} {top:.1f} against max zero-shot "
                f"{best:.1f} ({top - best:+.1f})")
        if row["recipe"] in REAL_GAPS:
            best_gain = None
            for start in STARTS:  # each compensation against no compensation from its start
                none = high.get(f"high_r_no_dyn{start}")
                comp = [float(np.mean(s)) for c in COMPENSATED
                        if (s := high.get(f"high_r_{c}{start}"))]
                if none and comp:
                    gain = max(comp) - float(np.mean(none))
                    best_gain = gain if best_gain is None else max(best_gain, gain)
                    line += (f"; from the {start.strip('_') or 'pretrained'} start best compensation "
                             f"{max(comp):.1f} against none {np.mean(none):.1f}")
            gains += best_gain is not None and best_gain >= 5
        lines.append(line)
    lines.append(f"G3: {above} of the measured shifts at >= max zero-shot + 10 at 10k "
                 "(goal: 4 of 8); G4: compensation >= none + 5 on "
                 f"{gains} real gaps (goal: 3 of 6)")
    return lines


BUDGETS = {"low_r": 1_000, "high_r": 10_000}
# Each line of the figure: a compensation (variant name middle) from a start (name ending).
LINES = {"no_dyn": ("none", "tab:gray"), "algo": ("Δr_dyn", "tab:blue"),
         "inverse": ("inverse", "tab:green"), "model": ("model", "tab:orange"),
         "both": ("both", "tab:red")}
START_LABELS = {"": "from the learner", "_policy": "from the data's policy",
                "_avg": "from the learner, averaged actor",
                "_policy_avg": "from the data's policy, averaged actor",
                "_ln": "from the LayerNorm learner"}
START_STYLES = {"": "-", "_policy": "--", "_avg": ":", "_policy_avg": "-.",
                "_ln": (0, (5, 1, 1, 1, 1, 1))}


def plot_rows(rows: list[dict], out_png: Path) -> Path:
    """Score against target steps: a row of panels per robot, one panel per shift; every
    compensation from each start as a line from the start's zero-shot (at 0 target steps)
    through its 1k and 10k finals, mean ± std over seeds; target-only SAC as points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robots = sorted({r["recipe"].split("-")[1] for r in rows}, key=ROBOTS.index)
    fig, axes = plt.subplots(len(robots), len(KINDS), figsize=(3.6 * len(KINDS),
                             3.0 * len(robots)), squeeze=False, sharex=True)
    for row in rows:
        robot, *kind = row["recipe"].split("-")[1:]
        kind = "-".join(kind)  # a -replay recipe has no panel of its own
        if kind in KINDS:
            _plot_row(axes[robots.index(robot)][KINDS.index(kind)], row)
    for robot_axes, robot in zip(axes, robots, strict=True):
        for ax, kind in zip(robot_axes, KINDS, strict=True):
            ax.set_title(f"{robot} {kind}", fontsize=9)
            if not ax.lines:
                ax.text(0.5, 0.5, "not measured", ha="center", transform=ax.transAxes)
    for ax in axes[-1]:
        ax.set_xlabel("target steps")
    for ax_row in axes:
        ax_row[0].set_ylabel("ODRL score (50 ep.)")
    legend = {}  # one legend for the figure, of every line drawn in any panel
    for ax in axes.flat:
        handles, labels = ax.get_legend_handles_labels()
        legend.update(zip(labels, handles, strict=True))
    fig.legend(list(legend.values()), list(legend), loc="lower center",
               ncol=max(1, min(len(legend), 4)), fontsize=8)
    fig.tight_layout(rect=(0, 0.04 + 0.03 * math.ceil(len(legend) / 4), 1, 1))
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def _plot_row(ax, row: dict) -> None:
    ax.set_xscale("symlog", linthresh=1000)
    ax.set_xticks([0, 1000, 10000], ["0", "1k", "10k"])
    for middle, (label, colour) in LINES.items():
        for start, style in START_STYLES.items():
            names = [f"{prefix}_{middle}{start}" for prefix in BUDGETS]
            own = [row["starts"][n] for n in names if n in row["starts"]]
            zero_shot = own[0] if own else row["medium" if "_policy" in start else "pretrained"]
            if zero_shot is None:
                continue
            xs, means, stds = [0], [zero_shot], [0.0]
            for prefix, steps in BUDGETS.items():
                scores = row["variants"].get(f"{prefix}_{middle}{start}")
                if scores:
                    xs.append(steps)
                    means.append(float(np.mean(scores)))
                    stds.append(float(np.std(scores)))
            if len(xs) == 1:
                continue
            ax.errorbar(xs, means, yerr=stds, color=colour, linestyle=style, marker="o",
                        markersize=3, capsize=2, label=f"{label}, {START_LABELS[start]}")
    for variant, steps in (("target", 1000), ("target_high_r", 10000)):
        if scores := row["variants"].get(variant):
            ax.errorbar([steps], [np.mean(scores)], yerr=[np.std(scores)], color="black",
                        marker="x", linestyle="", label="target-only SAC")


def _f(value: float | None) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else f"{value:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--learners-dir", type=Path, default=Path("learners"))
    parser.add_argument("--learner-kind", default="",
                        help="G1 from learners/<robot>-medium-KIND[-s<k>] (e.g. ln: "
                             "pretrained with --critic-layer-norm)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--cache", type=Path, default=Path("runs/eval50.json"))
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS[:2]), choices=ROBOTS)
    parser.add_argument("--recipes", nargs="+", default=None,
                        help="ODRL recipes (default: the eight shifts of --robots)")
    parser.add_argument("--zero-shot", nargs="+", type=Path, default=[], metavar="POLICY",
                        help="also: these run directories or learner folders on their robot's "
                        "source world and four shifts")
    parser.add_argument("--groups", nargs="+", type=Path, default=[], metavar="DIR",
                        help="also: transfers run outside a recipe (DIR/seed<k>)")
    parser.add_argument("--figure", type=Path, default=None, metavar="PNG",
                        help="also: score against target steps, a row of panels per robot")
    args = parser.parse_args()
    torch.set_num_threads(1)
    evals = Evaluations(args.cache, args.episodes)
    if args.zero_shot:
        print("Zero-shot, 50 episodes:")
        print("\n".join(zero_shot_lines(evals, args.zero_shot)) + "\n")
    if args.groups:
        print("Transfers outside the recipes:")
        print("\n".join(group_lines(evals, args.groups)) + "\n")
    print("G1, the learner on its own source world:")
    print("\n".join(g1(evals, args.robots, args.learners_dir, args.learner_kind)))
    recipes = args.recipes or [f"odrl-{r}-{k}" for r in args.robots if r != "walker2d"
                               for k in KINDS]
    rows = [recipe_rows(evals, args.runs_dir, r, args.learners_dir) for r in recipes]
    print("\nG2, every variant's final policy against the zero-shots:")
    print("\n".join(g2_lines(rows)))
    print("\nG3 and G4:")
    print("\n".join(g3_g4_lines(rows)))
    if rule := rule_lines(evals, args.runs_dir, recipes):
        print("\nThe do-no-harm rule, where it kept the start:")
        print("\n".join(rule))
    if margin := margin_lines(evals, args.runs_dir, recipes):
        print("\nThe margin, where the start led but not by more than the episodes' spread:")
        print("\n".join(margin))
    if args.figure:
        print(f"\nwrote {plot_rows(rows, args.figure)}")
    print("\n" + "\n".join(selection_and_compute(args.runs_dir, recipes, args.learners_dir,
                                                  args.robots)))


if __name__ == "__main__":
    main()
