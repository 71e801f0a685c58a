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
