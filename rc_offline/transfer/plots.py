"""Learning-curve figures (x = target environment steps), written next to the metrics."""

from __future__ import annotations

from pathlib import Path

import pandas as pd


def plot_learning_curve(metrics_csv: Path, out_png: Path, summary: dict | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = pd.read_csv(metrics_csv)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    ax = axes[0]
    x = df["target_steps"]
    # a target-free run (zero-shot source baseline) has all x = 0: plot against updates
    if x.max() == 0:
        x, xlabel = df["updates"], "SAC updates (no target steps)"
    else:
        xlabel = "target environment steps"
    ax.plot(x, df["eval_score"], marker="o", ms=3)
    ax.axhline(100, color="k", ls="--", lw=0.8, label="expert (100)")
    ax.axhline(0, color="grey", ls=":", lw=0.8, label="best trivial policy (0)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("normalised score")
    ax.legend(loc="lower right", fontsize=7)
    ax2 = axes[1]
    ax2.plot(df["updates"], df["eval_success"], color="C2")
    ax2.set_xlabel("SAC updates")
    ax2.set_ylabel("success rate")
    ax2.set_ylim(-0.02, 1.02)
    if summary:
        fig.suptitle(f"{summary.get('source_world') or '(no source)'} -> "
                     f"{summary.get('target_world')}  seed {summary.get('seed')}", fontsize=9)
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def plot_dynamics_diagnostics(diag: dict, out_png: Path, title: str = "") -> Path:
    """Reliability curve of q_sas on held-out transitions, and delta_r_dynamics on source
    transitions split by ground-truth feasibility in the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cal = diag["calibration"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    ax = axes[0]
    ax.plot([0, 1], [0, 1], color="grey", ls=":", lw=0.8, label="calibrated")
    bins = cal["bins"]
    ax.plot([b["predicted"] for b in bins], [b["observed"] for b in bins], marker="o", ms=3,
            label=f"q_sas (acc {cal['accuracy_sas']:.2f}, ECE {cal['ece_sas']:.2f})")
    ax.set_xlabel("predicted p(target | s, a, s')")
    ax.set_ylabel("fraction target (held-out)")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = axes[1]
    feasible, infeasible = diag["delta_r_feasible"], diag["delta_r_infeasible"]
    values = feasible + infeasible
    if values:
        lo, hi = min(values), max(values)
        edges = [lo + (hi - lo) * i / 40 for i in range(41)] if hi > lo else 10
        for part, label in ((feasible, "feasible in target"), (infeasible, "infeasible")):
            if part:  # a density of no values is 0/0 (every source step may be infeasible)
                ax2.hist(part, bins=edges, alpha=0.6, density=True,
                         label=f"{label} ({len(part)})")
    rank = diag.get("rank_correlation")
    ax2.set_xlabel("delta_r_dynamics on source transitions")
    ax2.set_title(f"rank correlation with -gap: {rank:.2f}" if rank is not None else
                  "rank correlation: n/a", fontsize=8)
    ax2.legend(loc="upper left", fontsize=7)
    if title:
        fig.suptitle(title + ("  [SATURATED]" if diag.get("saturated") else ""), fontsize=9)
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png
