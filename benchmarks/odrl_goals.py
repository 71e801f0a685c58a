"""The field's shifts: every ODRL recipe's finished runs in one table, against the goals.

Reads ``runs/odrl-*/<variant>/seed*/summary.json`` (and the dyn-* reacher recipes for the
model mode), prints per recipe the final normalised score, mean ± std over seeds (raw
return beside it), of each variant that ran, the zero-shot score of the source policy (the
medium policy, deterministic, on the recipe's own evaluation set), the diagnostics, and each
goal of "the field's shifts" as met, missed or not measured, with the numbers.

    .venv/bin/python benchmarks/odrl_goals.py [--runs-dir runs] [--figure PNG]
    .venv/bin/python benchmarks/odrl_goals.py --compare runs/archive-actor-rows-all
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from pathlib import Path

import numpy as np
import torch

from rc_offline.experiments.recipes import load_recipe, recipe_path

SHIFTS = [f"odrl-{r}-{k}" for r in ("halfcheetah", "hopper")
          for k in ("gravity", "friction", "kinematic", "morph")]
OTHER = [f"odrl-{r}-{k}" for r in ("halfcheetah", "hopper") for k in ("gravity-replay", "task",
                                                                        "both")]
REACHER = ["dyn-obstacle", "dyn-friction", "dyn-stop", "dyn-broken"]
LOW = ["low_r_algo", "low_r_model", "low_r_both", "low_r_no_dyn", "low_r_online", "target",
       "source"]
HIGH = ["high_r_algo", "high_r_model", "high_r_model_low_bc", "high_r_both", "high_r_no_dyn",
        "high_r_online", "target_high_r", "target_100k"]
COLUMNS = LOW + HIGH


def finished(runs: Path, recipe: str, variant: str) -> list[dict]:
    summaries = [json.loads(p.read_text()) for p in sorted((runs / recipe / variant).glob(
        "seed*/summary.json"))]
    return [rescored(recipe, s) for s in summaries]


def rescored(recipe: str, summary: dict) -> dict:
    """A run that ended without a 100-point return (a new task before its long-SAC
    reference was stored) is scored against the reference stored since."""
    score, ret = summary.get("final_score"), summary.get("final_return")
    if isinstance(score, float) and not math.isnan(score) or not isinstance(ret, float):
        return summary
    robot, task = summary["target_world"].split("/")
    return {**summary, "final_score": world_references(recipe, robot, task).score(ret)}


@functools.cache
def world_references(recipe: str, robot: str, task: str):
    """A world's references on the recipe's evaluation set, measured once per process
    (they step the random and zero-action policies)."""
    from rc_offline.envs.evaluation import references

    return references(robot, task, load_recipe(recipe).configs["low_r_algo"].eval_episodes)


def stat(summaries: list[dict], key: str = "final_score") -> tuple[float, float, int]:
    values = np.array([s[key] for s in summaries if isinstance(s.get(key), float)])
    if not len(values):
        return math.nan, math.nan, 0
    return float(values.mean()), float(values.std()), len(values)


def cell(summaries: list[dict]) -> str:
    mean, std, n = stat(summaries)
    if not n:
        return "—"
    ret = stat(summaries, "final_return")[0]
    return f"{mean:.1f} ± {std:.1f} ({ret:.0f}, {n})"


@functools.cache
def zero_shot_return(recipe: str) -> float:
    """The source policy's mean return, deterministic, on the recipe's evaluation set."""
    from rc_offline.envs.evaluation import ActorPolicy, evaluate
    from rc_offline.transfer.rundir import load_policy

    loaded = load_recipe(recipe)
    config = loaded.configs["low_r_algo"]
    agent = load_policy(Path(loaded.recipe.sources[0].run_policy))
    return evaluate(ActorPolicy(agent.act), config.robot, config.task,
                    config.eval_episodes).mean_return


def zero_shot(recipe: str) -> float:
    """:func:`zero_shot_return` as a score."""
    config = load_recipe(recipe).configs["low_r_algo"]
    return world_references(recipe, config.robot, config.task).score(zero_shot_return(recipe))


def best(scores: dict[str, tuple[float, float, int]], budget: str) -> tuple[str, float]:
    """The best compensated variant (offline: not _online) at a budget."""
    names = [f"{budget}_{k}" for k in ("algo", "model", "model_low_bc", "both")]
    ran = [(n, scores[n][0]) for n in names if scores.get(n, (0, 0, 0))[2]]
    return max(ran, key=lambda x: x[1]) if ran else ("—", math.nan)


def swing(runs: Path, recipe: str, variant: str) -> float:
    """How far a seed's score moves between its last three evaluations (max - min, mean
    over seeds): the noise a final score carries."""
    last = evaluations(runs, recipe, variant)[:, -3:]
    return float((last.max(1) - last.min(1)).mean()) if last.size else math.nan


def evaluations(runs: Path, recipe: str, variant: str) -> np.ndarray:
    """(seeds, evaluations) scores of a variant's finished seeds after update 0."""
    import pandas as pd

    rows = [pd.read_csv(p)["eval_score"].dropna().to_numpy()[1:]
            for p in sorted((runs / recipe / variant).glob("seed*/metrics.csv"))
            if (p.parent / "summary.json").exists()]
    n = min((len(r) for r in rows), default=0)
    return np.array([r[:n] for r in rows]) if n else np.zeros((0, 0))


def compare(runs: Path, other: Path) -> None:
    """Variants finished in both run directories: final score, mean over every evaluation
    after update 0 (less noisy than the last one) and the evaluations below half the
    zero-shot score (a collapse), each as this | other."""
    print(f"| recipe/variant | final ({runs} \\| {other}) | all evaluations | collapses |")
    print("|---|---:|---:|---:|")
    collapses: dict[str, list[int]] = {}  # per robot: this's collapses, evaluations, other's
    for recipe in SHIFTS + OTHER:
        for variant in COLUMNS:
            a, b = evaluations(runs, recipe, variant), evaluations(other, recipe, variant)
            if not a.size or not b.size:
                continue
            half = zero_shot(recipe) / 2
            print(f"| {recipe}/{variant} | {a[:, -1].mean():.1f} \\| {b[:, -1].mean():.1f} | "
                  f"{a.mean():.1f} \\| {b.mean():.1f} | {(a < half).sum()}/{a.size} \\| "
                  f"{(b < half).sum()}/{b.size} |")
            robot = recipe.split("-")[1]
            totals = collapses.setdefault(robot, [0, 0, 0, 0])
            for i, n in enumerate(((a < half).sum(), a.size, (b < half).sum(), b.size)):
                totals[i] += int(n)
    for robot, (na, sa, nb, sb) in collapses.items():
        print(f"{robot}: collapses {na}/{sa} | {nb}/{sb}")


def diagnostics(summaries: list[dict]) -> str:
    dyn = [s["dynamics_diagnostics"] for s in summaries if s.get("dynamics_diagnostics")]
    mod = [s["model_diagnostics"] for s in summaries if s.get("model_diagnostics")]
    parts = []
    if dyn:
        def m(k):
            return np.nanmean([d[k] if d.get(k) is not None else np.nan for d in dyn])
        parts.append(f"rank {m('rank_correlation'):.2f}, feasible {m('feasible_fraction'):.2f}, "
                     f"called feasible {m('called_feasible_fraction'):.2f}")
    if mod:
        keys = [k for k in mod[0] if k.startswith("model_error_")]
        errors = ", ".join(f"{k[6:]} {np.mean([d[k] for d in mod]):.2f}" for k in keys)
        parts.append(f"model {errors}, cut {np.mean([d['model_cut_fraction'] for d in mod]):.3f}")
    return "; ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--figure", type=Path, default=None,
                        help="write the budget curves of the gravity recipes here (PNG)")
    parser.add_argument("--compare", type=Path, default=None,
                        help="another runs directory (e.g. runs made with other settings): "
                        "print the variants finished in both side by side, and stop")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.compare is not None:
        compare(args.runs_dir, args.compare)
        return
    goals: dict[str, list[str]] = {k: [] for k in ("g1", "g2", "g3", "g5", "g6")}
    diag_lines = []
    rows: dict[str, list[str]] = {"low": [], "high": []}
    for recipe in SHIFTS + OTHER:
        if not recipe_path(recipe).exists() or not (args.runs_dir / recipe).exists():
            continue
        runs = {v: finished(args.runs_dir, recipe, v) for v in COLUMNS}
        scores = {v: stat(s) for v, s in runs.items()}
        shot = zero_shot(recipe)
        for key, cols in (("low", LOW), ("high", HIGH)):
            if any(runs[v] for v in cols):
                rows[key].append(f"| {recipe} | {shot:.1f} ({zero_shot_return(recipe):.0f}) | "
                                 + " | ".join(cell(runs[v]) for v in cols) + " |")
        for v, s in runs.items():
            d = diagnostics(s)
            spread = swing(args.runs_dir, recipe, v) if s else math.nan
            if not math.isnan(spread):
                d = "; ".join(filter(None, [d, f"swing {spread:.1f}"]))
            if d:
                diag_lines.append(f"- {recipe}/{v}: {d}")
        name_hi, hi = best(scores, "high_r")
        name_lo, lo = best(scores, "low_r")
        if recipe in SHIFTS:
            t10, t100 = scores["target_high_r"][0], scores["target_100k"][0]
            goals["g1"].append(f"{recipe}: best@10k {name_hi} {hi:.1f} vs target@10k+20 "
                               f"{t10 + 20:.1f}, zero-shot+10 {shot + 10:.1f} -> "
                               f"{verdict(hi >= t10 + 20 and hi >= shot + 10, hi, t10)}")
            goals["g2"].append(f"{recipe}: best@10k {hi:.1f} vs target_100k {t100:.1f} -> "
                               f"{verdict(hi >= t100, hi, t100)}")
            for b in ("low_r", "high_r"):
                nd = scores[f"{b}_no_dyn"][0]
                dyn = max(scores[f"{b}_{k}"][0] if scores.get(f"{b}_{k}", (0, 0, 0))[2]
                          else -math.inf for k in ("algo", "model", "model_low_bc", "both"))
                goals["g3"].append(f"{recipe} {b}: best dynamics mode {dyn:.1f} vs no_dyn+5 "
                                   f"{nd + 5:.1f} -> {verdict(dyn >= nd + 5, dyn, nd)}")
        ours = [v for v in COLUMNS if v.startswith("low_r") and scores[v][2]]
        worst = min((scores[v][0] for v in ours), default=math.nan)
        goals["g5"].append(f"{recipe}: worst of ours @1k {worst:.1f} vs zero-shot {shot:.1f} "
                           f"-> {verdict(worst >= shot, worst, shot)}")
        if recipe.endswith("-task"):
            goals["g6"].append(f"{recipe}: best@1k {lo:.1f} vs zero-shot+20 {shot + 20:.1f} -> "
                               f"{verdict(lo >= shot + 20, lo, shot)}")
    for key, cols in (("low", LOW), ("high", HIGH)):
        print(f"\nBudget {'1k' if key == 'low' else '10k (and 100k)'}: score ± std (return, seeds)")
        print("| recipe | zero-shot | " + " | ".join(cols) + " |")
        print("|---|---:|" + "---:|" * len(cols))
        print("\n".join(rows[key]))
    print()
    print("Reacher gaps (model mode against the classifier's and none):")
    for recipe in REACHER:
        vid = recipe.replace("-", "_")
        cols = [f"{vid}_low_r_{k}" for k in ("algo", "no_dyn", "model", "both")]
        runs = {v: finished(args.runs_dir, recipe, v) for v in cols}
        if any(runs.values()):
            print(f"- {recipe}: " + ", ".join(f"{v.rsplit('_', 1)[1] if 'no_dyn' not in v else 'no_dyn'}"
                                              f" {cell(s)}" for v, s in runs.items()))
            for v, s in runs.items():
                d = diagnostics(s)
                if d:
                    diag_lines.append(f"- {recipe}/{v}: {d}")
    print()
    hours = compute_hours(args.runs_dir, SHIFTS + OTHER + REACHER)
    print(f"Compute: {hours:.2f} core-hours of finished runs (a variant's seeds share one "
          "single-threaded process: its wall time counts once)")
    print()
    print("Diagnostics (means over seeds):")
    print("\n".join(diag_lines))
    print()
    titles = {"g1": "best compensated @10k >= target@10k + 20 and >= zero-shot + 10",
              "g2": "best compensated @10k >= target-only SAC @100k",
              "g3": "a dynamics mode >= no_dyn + 5",
              "g5": "no variant of ours @1k below zero-shot",
              "g6": "task gap: best @1k >= zero-shot + 20"}
    for key, lines in goals.items():
        print(f"Goal: {titles[key]}")
        print("\n".join(f"  {line}" for line in lines) or "  (no runs)")
    if args.figure is not None:
        print(f"figure: {budget_figure(args.runs_dir, SHIFTS[:1] + SHIFTS[4:5], args.figure)}")


def budget_figure(runs: Path, recipes: list[str], out: Path) -> Path:
    """One panel per recipe: final score against target budget for each variant family
    (1k, 10k, and 100k where target-only SAC ran), the zero-shot policy as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = {"Δr_dyn (classifier)": ("low_r_algo", "high_r_algo"),
             "model": ("low_r_model", "high_r_model"), "both": ("low_r_both", "high_r_both"),
             "no Δr_dyn": ("low_r_no_dyn", "high_r_no_dyn"),
             "target only": ("target", "target_high_r", "target_100k")}
    budgets = (1_000, 10_000, 100_000)
    fig, axes = plt.subplots(1, len(recipes), figsize=(5.2 * len(recipes), 3.8),
                             constrained_layout=True, squeeze=False)
    for ax, recipe in zip(axes[0], recipes, strict=True):
        for i, (label, variants) in enumerate(lines.items()):
            points = []
            for b, v in zip(budgets, variants, strict=False):  # no 100k but for target only
                mean, std, n = stat(finished(runs, recipe, v))
                if n:
                    points.append((b, mean, std))
            if points:
                x, y, e = zip(*points, strict=True)
                ax.errorbar(x, y, yerr=e, marker="o", ms=4, capsize=3, color=f"C{i}",
                            label=label)
        ax.axhline(zero_shot(recipe), color="C7", ls="--", lw=1.2, label="zero-shot (medium)")
        ax.set_xscale("log")
        ax.set_xticks(budgets, ["1k", "10k", "100k"])
        ax.set_xlabel("target steps")
        ax.set_ylabel("final score (ODRL scale)")
        ax.set_title(recipe, fontsize=9)
        ax.grid(alpha=0.25)
        ax.legend(fontsize=7)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def compute_hours(runs: Path, recipes: list[str]) -> float:
    """Core-hours of the finished runs: per variant the longest seed's wall time."""
    total = 0.0
    for recipe in recipes:
        for variant in (runs / recipe).glob("*"):
            walls = [json.loads(p.read_text()).get("wall_s") or 0.0
                     for p in variant.glob("seed*/summary.json")]
            total += max(walls, default=0.0)
    return total / 3600


def verdict(ok: bool, a: float, b: float) -> str:
    if math.isnan(a) or math.isnan(b):
        return "not measured"
    return "met" if ok else "missed"


if __name__ == "__main__":
    main()
