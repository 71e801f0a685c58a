"""Figures and tables of finished recipe runs, in the paper's style (Figures 8-14).

For every recipe folder ``runs/<recipe>/<variant>/seed<k>/`` this writes
``<out>/<recipe>.png``: learning curves (x = target environment steps, y = normalised score,
mean +- std over seeds, one panel per target world) with the paper's legend tags, the expert
line at 100 and the best-trivial-policy floor at 0; the zero-shot ``source`` baseline, which
takes no target steps, is a horizontal line at its final score. ``<out>/results.md`` holds one
table per recipe: final normalised score (mean +- std), success rate, seeds, target steps and
"gap closed" = (score - source zero-shot) / (100 - source zero-shot). A recipe that sweeps the
target budget (``recipes/budget-*.yaml``) also gets ``<recipe>-budget.png`` (final score
against budget, log x) and its table; variants with dynamics compensation get a table of
their diagnostics (held-out classifier accuracy and calibration, rank correlation of
delta_r_dynamics with the true gap) and each variant's ``diagnostics.png``. Beside each
recipe's learning curves: a still of each variant's final policy (lowest seed with a video,
``policy-ROBOT-TASK.png`` of its run directory) linking to its MP4, both copied next to the
report; the videos are decoded first, so a corrupt one stops the report before it writes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from rc_offline.errors import RcOfflineError, writing
from rc_offline.experiments.recipes import RECIPES_DIR
from rc_offline.transfer.rundir import PARTIAL

TAIL_EVALS = 3  # evaluations averaged in the "last 3 evaluations" column


@dataclasses.dataclass
class RunRecord:
    """One finished run directory."""

    recipe: str
    variant: str
    seed: int
    path: Path
    config: dict
    summary: dict
    metrics: pd.DataFrame

    @property
    def world(self) -> str:
        return self.summary.get("target_world") or f"{self.config['robot']}/{self.config['task']}"

    @property
    def zero_shot(self) -> bool:
        """The source baseline: trained on source data only, evaluated zero-shot."""
        return self.config.get("baseline") == "source" or (
            len(self.metrics) > 0 and float(self.metrics["target_steps"].max()) == 0)

    def tail(self, column: str, summary_key: str, k: int = TAIL_EVALS) -> float:
        """Mean of the last ``k`` evaluations: steadier than the last one alone where the
        policy swings between evaluations."""
        if column in self.metrics and len(self.metrics):
            return float(self.metrics[column].iloc[-k:].mean())
        return self.final(column, summary_key)

    def final(self, column: str, summary_key: str) -> float:
        """The last evaluation's value (metrics.csv), else the summary's."""
        if column in self.metrics and len(self.metrics):
            return float(self.metrics[column].iloc[-1])
        value = self.summary.get(summary_key)
        return float("nan") if value is None else float(value)


def _seed_of(path: Path) -> int:
    try:
        return int(path.name.removeprefix("seed"))
    except ValueError:
        return -1


def _read_run(recipe: str, path: Path) -> RunRecord:
    summary = json.loads((path / "summary.json").read_text())
    config = yaml.safe_load((path / "config.yaml").read_text()) if (path / "config.yaml").exists() \
        else {}
    metrics_path = path / "metrics.csv"
    metrics = pd.read_csv(metrics_path) if metrics_path.exists() else pd.DataFrame()
    seed = int(summary.get("seed", config.get("seed", _seed_of(path))))
    return RunRecord(recipe, path.parent.name, seed, path, config or {}, summary, metrics)


def load_runs(runs_dir: str | Path) -> tuple[dict[str, list[RunRecord]], dict[str, int]]:
    """Finished runs per recipe, and the number of unfinished (``.partial``) ones per recipe.

    ``runs_dir`` is either the runs root (``runs/<recipe>/<variant>/seed<k>``) or one recipe
    folder (``runs/<recipe>``)."""
    root = Path(runs_dir)
    if not root.is_dir():
        raise RcOfflineError(f"{root}: no such runs folder")
    layouts = [(root, "*/*/seed*"), (root.parent, f"{root.name}/*/seed*")]
    for base, pattern in layouts:
        dirs = sorted(p for p in base.glob(pattern) if p.is_dir())
        if any((d / "summary.json").exists() for d in dirs):
            break
    else:
        raise RcOfflineError(f"{root}: no finished runs (runs/<recipe>/<variant>/seed<k>/"
                             "summary.json); run a recipe first with `rc-offline run`")
    runs: dict[str, list[RunRecord]] = {}
    unfinished: dict[str, int] = {}
    for d in dirs:
        recipe = d.parent.parent.name
        if d.name.endswith(PARTIAL) or not (d / "summary.json").exists():
            unfinished[recipe] = unfinished.get(recipe, 0) + 1
            continue
        runs.setdefault(recipe, []).append(_read_run(recipe, d))
    return runs, unfinished


def _recipe_meta(recipe: str, recipes_dir: Path) -> dict:
    path = Path(recipes_dir) / f"{recipe}.yaml"
    try:
        data = yaml.safe_load(path.read_text()) if path.exists() else {}
    except yaml.YAMLError:
        data = {}
    return data if isinstance(data, dict) else {}


def variant_order(records: list[RunRecord], declared: list[str] | None = None) -> list[str]:
    """The recipe's order when known, else algorithm variants first, baselines after."""
    names = sorted({r.variant for r in records})
    declared = [v for v in (declared or []) if v in names]
    rest = [v for v in names if v not in declared]
    rest.sort(key=lambda v: (not v.endswith("_algo"), v.startswith("source"), v))
    return declared + rest


def _std(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def summarise(records: list[RunRecord], declared: list[str] | None = None) -> pd.DataFrame:
    """One row per variant: final normalised score, success and gap closed over seeds."""
    rows = []
    for variant in variant_order(records, declared):
        runs = sorted((r for r in records if r.variant == variant), key=lambda r: r.seed)
        scores = np.array([r.final("eval_score", "final_score") for r in runs])
        tails = np.array([r.tail("eval_score", "final_score") for r in runs])
        success = np.array([r.final("eval_success", "final_success") for r in runs])
        steps = np.array([r.final("target_steps", "target_steps_used") for r in runs])
        rows.append({"variant": variant, "target_world": runs[0].world,
                     "baseline": runs[0].config.get("baseline", ""),
                     "zero_shot": all(r.zero_shot for r in runs), "n_seeds": len(runs),
                     "seeds": [r.seed for r in runs],
                     "score_mean": float(scores.mean()), "score_std": _std(scores),
                     "tail_mean": float(tails.mean()), "tail_std": _std(tails),
                     "success_mean": float(success.mean()), "success_std": _std(success),
                     "target_steps": float(steps.mean())})
    table = pd.DataFrame(rows)
    table["source_zero_shot"] = [_zero_shot_score(table, w) for w in table["target_world"]]
    denom = 100.0 - table["source_zero_shot"]
    gap = (table["score_mean"] - table["source_zero_shot"]) / denom
    table["gap_closed"] = gap.where(denom.abs() > 1e-9)
    return table


def _zero_shot_score(table: pd.DataFrame, world: str) -> float:
    """Mean final score of the source zero-shot baseline on ``world`` (``source`` first)."""
    same = table[(table["target_world"] == world) & table["zero_shot"]]
    if same.empty:
        return float("nan")
    exact = same[same["variant"] == "source"]
    return float((exact if len(exact) else same).iloc[0]["score_mean"])


def curves(records: list[RunRecord]) -> pd.DataFrame:
    """Mean/std over seeds of the score at each evaluation (rows every seed has)."""
    frames = [r.metrics[["updates", "target_steps", "eval_score"]].assign(seed=r.seed)
              for r in records if len(r.metrics)]
    if not frames:
        return pd.DataFrame(columns=["updates", "target_steps", "score_mean", "score_std", "n"])
    df = pd.concat(frames)
    g = df.groupby("updates")
    out = pd.DataFrame({"target_steps": g["target_steps"].mean(),
                        "score_mean": g["eval_score"].mean(),
                        "score_std": g["eval_score"].std(ddof=1).fillna(0.0),
                        "n": g["seed"].nunique()})
    return out[out["n"] == len(frames)].reset_index()


def plot_recipe(recipe: str, records: list[RunRecord], out_png: Path, title: str = "",
                declared: list[str] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = variant_order(records, declared)
    worlds = list(dict.fromkeys(r.world for v in order for r in records if r.variant == v))
    fig, axes = plt.subplots(1, len(worlds), figsize=(6.0 * len(worlds), 4.2), squeeze=False,
                             constrained_layout=True)
    colours = {v: f"C{i % 10}" for i, v in enumerate(order)}
    for ax, world in zip(axes[0], worlds, strict=True):
        for variant in order:
            runs = [r for r in records if r.variant == variant and r.world == world]
            if not runs:
                continue
            n = len(runs)
            if all(r.zero_shot for r in runs):  # no target steps: a horizontal line
                finals = np.array([r.final("eval_score", "final_score") for r in runs])
                mean, std = float(finals.mean()), _std(finals)
                ax.axhline(mean, color=colours[variant], ls="--", lw=1.4,
                           label=f"{variant} (zero-shot, n={n})")
                if std > 0:
                    ax.axhspan(mean - std, mean + std, color=colours[variant], alpha=0.12)
                continue
            c = curves(runs)
            ax.plot(c["target_steps"], c["score_mean"], color=colours[variant], lw=1.6,
                    marker="o", ms=2.5, label=f"{variant} (n={n})")
            ax.fill_between(c["target_steps"], c["score_mean"] - c["score_std"],
                            c["score_mean"] + c["score_std"], color=colours[variant], alpha=0.18,
                            lw=0)
        ax.axhline(100, color="k", ls=":", lw=1.0, label="expert (100)")
        ax.axhline(0, color="grey", ls=":", lw=1.0, label="best trivial policy (0)")
        ax.set_xlabel("target environment steps")
        ax.set_ylabel("normalised score")
        ax.set_title(f"target {world}", fontsize=10)
        ax.grid(alpha=0.25)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{recipe}: {title}" if title else recipe, fontsize=11)
    return _save_figure(fig, out_png)


def _save_figure(fig, out_png: Path) -> Path:
    import matplotlib.pyplot as plt

    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return out_png


def budget_groups(records: list[RunRecord]) -> dict[str, dict[int, list[RunRecord]]]:
    """Runs by line of a budget curve (compensated with / without Δr_dyn, target-only) and
    target budget; the zero-shot source baseline is left out (it has no budget)."""
    groups: dict[str, dict[int, list[RunRecord]]] = {}
    for r in records:
        if r.zero_shot and r.config.get("baseline") == "source":
            continue
        if r.config.get("baseline") == "target":
            line = "target only"
        elif r.summary.get("compensation", {}).get("dynamics"):
            mode = r.summary["compensation"].get("dynamics_mode") or "classifier"
            line = {"classifier": "compensated (Δr_dyn on)", "model": "compensated (model)",
                    "both": "compensated (Δr_dyn and model)"}[mode]
        else:
            line = "compensated, no Δr_dyn"
        budget = int(r.summary.get("target_budget", r.config.get("budget", 0)))
        groups.setdefault(line, {}).setdefault(budget, []).append(r)
    return groups


def is_budget_sweep(records: list[RunRecord]) -> bool:
    """A recipe whose compensated variants span at least three target budgets."""
    budgets = {b for line, by in budget_groups(records).items() if line != "target only"
               for b in by}
    return len(budgets) >= 3


def budget_table(records: list[RunRecord]) -> pd.DataFrame:
    """Final score (mean, std, seeds) per budget-curve line and budget."""
    rows = []
    for line, by in budget_groups(records).items():
        for budget in sorted(by):
            scores = np.array([r.final("eval_score", "final_score") for r in by[budget]])
            success = np.array([r.final("eval_success", "final_success") for r in by[budget]])
            rows.append({"line": line, "budget": budget, "score_mean": float(scores.mean()),
                         "score_std": _std(scores), "success_mean": float(success.mean()),
                         "n_seeds": len(scores)})
    return pd.DataFrame(rows)


def plot_budget_curve(recipe: str, records: list[RunRecord], out_png: Path,
                      title: str = "") -> Path:
    """Final score against target budget (symmetric-log x, so budget 0 has a place), one
    line each for compensation with and without Δr_dyn and for target-only SAC, and the
    zero-shot source policy as a horizontal line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = budget_table(records)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    for i, (line, part) in enumerate(table.groupby("line", sort=False)):
        ax.errorbar(part["budget"], part["score_mean"], yerr=part["score_std"], marker="o",
                    ms=4, capsize=3, color=f"C{i}", label=f"{line} (n={part['n_seeds'].min()})")
    zero = [r.final("eval_score", "final_score") for r in records
            if r.zero_shot and r.config.get("baseline") == "source"]
    if zero:
        ax.axhline(float(np.mean(zero)), color="C7", ls="--", lw=1.2,
                   label=f"source zero-shot (n={len(zero)})")
    ax.axhline(100, color="k", ls=":", lw=1.0, label="reference (100)")
    ax.set_xscale("symlog", linthresh=50)
    budgets = sorted(int(b) for b in table["budget"].unique())
    ax.set_xlim(-10, max(budgets) * 1.6)
    ax.set_xticks(budgets, [f"{b:,}" for b in budgets])
    ax.set_xlabel("target budget (environment steps, log scale)")
    ax.set_ylabel("final normalised score")
    ax.grid(alpha=0.25)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{recipe}: {title}" if title else recipe, fontsize=7.5)
    return _save_figure(fig, out_png)


def budget_markdown(table: pd.DataFrame) -> str:
    budgets = sorted(table["budget"].unique())
    head = "| line | " + " | ".join(str(b) for b in budgets) + " |"
    rule = "|---|" + "|".join("---:" for _ in budgets) + "|"
    body = []
    for line, part in table.groupby("line", sort=False):
        cells = {int(r.budget): f"{_fmt(r.score_mean)} ± {_fmt(r.score_std)}"
                 for r in part.itertuples()}
        body.append(f"| {line} | " + " | ".join(cells.get(int(b), "—") for b in budgets) + " |")
    return "\n".join([head, rule, *body])


DIAGNOSTIC_KEYS = ("heldout_accuracy_sas", "heldout_ece_sas", "rank_correlation",
                   "feasible_fraction", "called_feasible_fraction", "delta_r_feasible_mean",
                   "delta_r_infeasible_mean")
MODEL_KEYS = ("model_error_1", "model_error_5", "model_error_1_as_source", "model_cut_fraction")


def diagnostics_table(records: list[RunRecord]) -> pd.DataFrame:
    """Per variant with dynamics compensation: the classifiers' held-out accuracy and
    calibration and how well Δr_dyn ranks true gaps (means over seeds), and how many seeds
    saturated."""
    rows = []
    for variant in variant_order(records):
        diags = [r.summary["dynamics_diagnostics"] for r in records
                 if r.variant == variant and r.summary.get("dynamics_diagnostics")]
        if not diags:
            continue
        row = {"variant": variant, "n_seeds": len(diags)}
        for key in DIAGNOSTIC_KEYS:
            values = [d[key] for d in diags if d.get(key) is not None]
            row[key] = float(np.mean(values)) if values else float("nan")
        row["saturated"] = sum(bool(d.get("saturated") or d.get("saturated_during_run"))
                               for d in diags)
        rows.append(row)
    return pd.DataFrame(rows)


def model_table(records: list[RunRecord]) -> pd.DataFrame:
    """Per variant of the model mode: the dynamics model's held-out errors (means over
    seeds) and the share of its predicted steps cut at the observation bounds."""
    rows = []
    for variant in variant_order(records):
        diags = [r.summary["model_diagnostics"] for r in records
                 if r.variant == variant and r.summary.get("model_diagnostics")]
        if diags:
            rows.append({"variant": variant, "n_seeds": len(diags),
                         **{k: float(np.nanmean([d.get(k, np.nan) for d in diags]))
                            for k in MODEL_KEYS}})
    return pd.DataFrame(rows)


def model_markdown(table: pd.DataFrame) -> str:
    head = ("| variant | seeds | 1-step error | 5-step error | 1-step error, asked as source | "
            "steps cut at the bounds |")
    rule = "|---|" + "|".join("---:" for _ in range(5)) + "|"
    body = [f"| {r.variant} | {r.n_seeds} | {_fmt(r.model_error_1, 3)} | "
            f"{_fmt(r.model_error_5, 3)} | {_fmt(r.model_error_1_as_source, 3)} | "
            f"{_fmt(r.model_cut_fraction, 3)} |" for r in table.itertuples()]
    return "\n".join([head, rule, *body])


def diagnostics_markdown(table: pd.DataFrame) -> str:
    head = ("| variant | seeds | held-out acc q_sas | ECE | rank corr (Δr_dyn, −gap) | "
            "feasible share | called feasible | mean Δr_dyn feasible | mean Δr_dyn infeasible "
            "| saturated |")
    rule = "|---|" + "|".join("---:" for _ in range(9)) + "|"
    body = [f"| {r.variant} | {r.n_seeds} | {_fmt(r.heldout_accuracy_sas, 3)} | "
            f"{_fmt(r.heldout_ece_sas, 3)} | {_fmt(r.rank_correlation, 2)} | "
            f"{_fmt(r.feasible_fraction, 2)} | {_fmt(r.called_feasible_fraction, 2)} | "
            f"{_fmt(r.delta_r_feasible_mean, 2)} | "
            f"{_fmt(r.delta_r_infeasible_mean, 2)} | {r.saturated}/{r.n_seeds} |"
            for r in table.itertuples()]
    return "\n".join([head, rule, *body])


def _diagnostic_figures(recipe: str, records: list[RunRecord], out: Path) -> list[Path]:
    """The lowest seed's diagnostics.png of each variant, copied next to the report."""
    import shutil

    copied = []
    for variant in variant_order(records):
        runs = sorted((r for r in records if r.variant == variant
                       and (r.path / "diagnostics.png").exists()), key=lambda r: r.seed)
        if runs:
            dest = out / f"{recipe}-{variant}-diagnostics.png"
            shutil.copyfile(runs[0].path / "diagnostics.png", dest)
            copied.append(dest)
    return copied


def _policy_video(record: RunRecord) -> tuple[Path, Path] | None:
    """(mp4, png) of a run's final policy on its target world, None where there is none."""
    entry = record.summary.get("policy_video") or {}
    if entry.get("video"):
        mp4 = record.path / entry["video"]
        png = record.path / entry.get("still", Path(entry["video"]).with_suffix(".png").name)
    else:  # runs from before summary.json recorded it, or evaluate --video
        from rc_offline.transfer.rundir import video_stem

        robot, _, task = record.world.partition("/")
        mp4 = record.path / f"{video_stem(robot, task)}.mp4"
        png = mp4.with_suffix(".png")
    return (mp4, png) if mp4.exists() else None


def policy_videos(records: list[RunRecord]) -> dict[str, tuple[RunRecord, Path, Path]]:
    """Per variant, the lowest seed's policy video and still."""
    chosen = {}
    for variant in variant_order(records):
        for r in sorted((r for r in records if r.variant == variant), key=lambda r: r.seed):
            found = _policy_video(r)
            if found is not None:
                chosen[variant] = (r, *found)
                break
    return chosen


def _check_videos(videos: dict[str, tuple[RunRecord, Path, Path]]) -> None:
    """Decode every chosen video (one line for a corrupt one) before anything is written."""
    from rc_offline.data.video import read_mp4

    for _, mp4, _ in videos.values():
        read_mp4(mp4)


def _copy_videos(recipe: str, videos: dict[str, tuple[RunRecord, Path, Path]],
                 out: Path) -> list[tuple[str, int, Path, Path]]:
    """Copy each still and video next to the report; a missing still is cut from the video
    (the last frame of its first episode)."""
    import shutil

    from rc_offline.data.video import read_mp4, write_png
    from rc_offline.transfer.rundir import VIDEO_EPISODES

    rows = []
    for variant, (record, mp4, png) in videos.items():
        dest_mp4 = out / f"{recipe}-{variant}-policy.mp4"
        dest_png = dest_mp4.with_suffix(".png")
        shutil.copyfile(mp4, dest_mp4)
        if png.exists():
            shutil.copyfile(png, dest_png)
        else:
            frames = read_mp4(mp4)
            write_png(frames[max(len(frames) // VIDEO_EPISODES - 1, 0)], dest_png)
        rows.append((variant, record.seed, dest_png, dest_mp4))
    return rows


def videos_markdown(rows: list[tuple[str, int, Path, Path]]) -> str:
    """One row of stills, each a link to its video."""
    head = "| " + " | ".join(f"{v} (seed {s})" for v, s, _, _ in rows) + " |"
    rule = "|" + "|".join(":---:" for _ in rows) + "|"
    cells = "| " + " | ".join(f"[![{v}]({png.name})]({mp4.name})" for v, _, png, mp4 in rows) \
        + " |"
    return "\n".join([head, rule, cells])


def _fmt(value: float, digits: int = 1) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def markdown_table(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown (no tabulate dependency)."""
    shown = pd.DataFrame({
        "variant": table["variant"],
        "target world": table["target_world"],
        "normalised score": [f"{_fmt(m)} ± {_fmt(s)}" for m, s in
                             zip(table["score_mean"], table["score_std"], strict=True)],
        "success rate": [f"{_fmt(m, 2)} ± {_fmt(s, 2)}" for m, s in
                         zip(table["success_mean"], table["success_std"], strict=True)],
        f"score, last {TAIL_EVALS} evaluations": [
            f"{_fmt(m)} ± {_fmt(s)}" for m, s in
            zip(table["tail_mean"], table["tail_std"], strict=True)],
        "seeds": table["n_seeds"].astype(str),
        "target steps": [_fmt(v, 0) for v in table["target_steps"]],
        "gap closed": [_fmt(v, 2) for v in table["gap_closed"]],
    })
    head = "| " + " | ".join(shown.columns) + " |"
    rule = "|" + "|".join("---" if i < 2 else "---:" for i in range(len(shown.columns))) + "|"
    body = ["| " + " | ".join(map(str, row)) + " |" for row in shown.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def write_report(runs_dir: str | Path, out_dir: str | Path, recipes: list[str] | None = None,
                 recipes_dir: Path = RECIPES_DIR) -> tuple[list[Path], dict[str, pd.DataFrame]]:
    """Write ``<out>/<recipe>.png`` per recipe and ``<out>/results.md``; returns the paths and
    the per-recipe tables."""
    runs, unfinished = load_runs(runs_dir)
    if recipes:
        missing = [r for r in recipes if r not in runs]
        if missing:
            from rc_offline.errors import suggest

            raise RcOfflineError(f"no finished runs of recipe {missing[0]!r} in {runs_dir} "
                                 f"({suggest(missing[0], list(runs))})")
        runs = {k: v for k, v in runs.items() if k in recipes}
    videos = {recipe: policy_videos(records) for recipe, records in runs.items()}
    for chosen in videos.values():
        _check_videos(chosen)
    out = Path(out_dir)
    # every file is made in a hidden folder inside out/ and renamed into place at the end, so
    # a refused write (full disk, read-only, ...) leaves the earlier report as it was
    with writing(out, "run rc-offline report again (the report there is unchanged)"):
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".report-partial-", dir=out))
        try:
            staged, tables = _write_files(stage, runs, unfinished, videos, runs_dir, out_dir,
                                          recipes_dir)
            written = [out / path.name for path in staged]
            for path, dest in zip(staged, written, strict=True):
                os.replace(path, dest)
        finally:
            shutil.rmtree(stage, ignore_errors=True)
    return written, tables


def _write_files(out: Path, runs: dict, unfinished: dict, videos: dict, runs_dir, out_dir,
                 recipes_dir: Path) -> tuple[list[Path], dict[str, pd.DataFrame]]:
    """The report's files, all directly in ``out``; ``runs_dir``/``out_dir`` as the user
    named them (for the header line)."""
    written, tables = [], {}
    md = ["# Results", "",
          f"Generated by `rc-offline report {runs_dir} --out {out_dir}`. Scores are normalised "
          "(100 = the target world's model-based expert, or its stored reference where the "
          "expert does not apply; 0 = its best trivial policy) at the "
          "final evaluation, mean ± std over seeds; success = final fingertip-goal distance "
          "≤ 0.02. Gap closed = (score − source zero-shot) / (100 − source zero-shot).", ""]
    for recipe in sorted(runs):
        meta = _recipe_meta(recipe, recipes_dir)
        declared = list((meta.get("variants") or {}).keys())
        title = str(meta.get("title", ""))
        table = summarise(runs[recipe], declared)
        tables[recipe] = table
        png = plot_recipe(recipe, runs[recipe], out / f"{recipe}.png", title, declared)
        written.append(png)
        md += [f"## {recipe}" + (f": {title}" if title else ""), ""]
        if meta.get("description"):
            md += [" ".join(str(meta["description"]).split()), ""]
        md += [f"![{recipe}]({png.name})", ""]
        if videos[recipe]:
            rows = _copy_videos(recipe, videos[recipe], out)
            written += [path for row in rows for path in row[2:]]
            md += ["Final policies on the first evaluation episodes (click a still for its "
                   "video; the disc marks the goal's success radius):", "",
                   videos_markdown(rows), ""]
        md += [markdown_table(table), ""]
        if is_budget_sweep(runs[recipe]):
            curve = plot_budget_curve(recipe, runs[recipe], out / f"{recipe}-budget.png", title)
            written.append(curve)
            md += ["Final score against target budget:", "", f"![{recipe} budget]({curve.name})",
                   "", budget_markdown(budget_table(runs[recipe])), ""]
        diag = diagnostics_table(runs[recipe])
        if len(diag):
            figures = _diagnostic_figures(recipe, runs[recipe], out)
            written += figures
            md += ["Dynamics-compensation diagnostics (held-out classifier accuracy and "
                   "calibration; rank correlation of Δr_dyn with minus the true gap of source "
                   "transitions replayed in the target):", "", diagnostics_markdown(diag), ""]
            md += [f"![{f.stem}]({f.name})" for f in figures] + [""]
        model = model_table(runs[recipe])
        if len(model):
            md += ["Model-mode diagnostics (root mean squared error of the dynamics model's "
                   "ensemble mean on held-out target episodes, in units of each observation "
                   "dimension's spread; 5 steps open loop):", "", model_markdown(model), ""]
        if unfinished.get(recipe):
            md += [f"{unfinished[recipe]} unfinished run(s) left out; `rc-offline run "
                   f"{recipe}` resumes them.", ""]
    results = out / "results.md"
    results.write_text("\n".join(md))
    written.append(results)
    return written, tables
