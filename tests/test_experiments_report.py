"""Reports from a synthetic runs folder: table values equal the CSV numbers; figures drawn."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from rc_offline.errors import RcOfflineError
from rc_offline.experiments.report import curves, load_runs, write_report

RNG = np.random.default_rng(0)


def make_run(root: Path, variant: str, seed: int, baseline: str, budget: int,
             world=("arm2", "manhattan")) -> pd.DataFrame:
    run = root / variant / f"seed{seed}"
    run.mkdir(parents=True)
    updates = np.arange(0, 1001, 250)
    steps = np.zeros_like(updates) if baseline == "source" else \
        np.minimum(updates * budget // 800, budget)
    df = pd.DataFrame({"updates": updates, "target_steps": steps,
                       "eval_return": RNG.uniform(-20, -5, len(updates)),
                       "eval_score": RNG.uniform(-10, 90, len(updates)),
                       "eval_success": RNG.integers(0, 5, len(updates)) / 4,
                       "classifier_loss": ""})
    df.to_csv(run / "metrics.csv", index=False)
    config = {"seed": seed, "algorithm": "single", "baseline": baseline, "robot": world[0],
              "task": world[1], "budget": budget}
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    last = df.iloc[-1]
    (run / "summary.json").write_text(json.dumps({
        "seed": seed, "target_world": f"{world[0]}/{world[1]}", "final_score": last.eval_score,
        "final_success": last.eval_success, "target_steps_used": int(last.target_steps)}))
    return df


@pytest.fixture
def runs(tmp_path):
    root = tmp_path / "runs" / "syn"
    frames = {}
    for variant, baseline, budget, seeds in [("syn_low_r_algo", "none", 100, 3),
                                             ("target", "target", 100, 3),
                                             ("source", "source", 100, 2)]:
        frames[variant] = [make_run(root, variant, s, baseline, budget) for s in range(seeds)]
    # a second target world with its own zero-shot baseline (like v6's vica variants)
    vica = ("arm1", "euclid")
    frames["syn_vica_low_r_algo"] = [make_run(root, "syn_vica_low_r_algo", 0, "none", 100, vica)]
    frames["source_vica"] = [make_run(root, "source_vica", 0, "source", 100, vica)]
    (root / "target" / "seed7.partial").mkdir()  # unfinished: left out, counted
    return tmp_path / "runs", frames


def test_table_equals_csv_numbers(runs, tmp_path):
    runs_dir, frames = runs
    written, tables = write_report(runs_dir, tmp_path / "reports", recipes_dir=tmp_path)
    assert [p.name for p in written] == ["syn.png", "results.md"]
    assert (tmp_path / "reports" / "syn.png").stat().st_size > 10_000
    table = tables["syn"].set_index("variant")
    assert list(table.index[:3]) == ["syn_low_r_algo", "syn_vica_low_r_algo", "target"]

    def finals(variant, col):
        return np.array([df[col].iloc[-1] for df in frames[variant]])

    s0 = finals("source", "eval_score").mean()
    for variant in ("syn_low_r_algo", "target", "source"):
        row = table.loc[variant]
        scores = finals(variant, "eval_score")
        assert row.score_mean == pytest.approx(scores.mean())
        assert row.score_std == pytest.approx(scores.std(ddof=1))
        assert row.success_mean == pytest.approx(finals(variant, "eval_success").mean())
        assert row.n_seeds == len(frames[variant])
        assert row.target_steps == (0 if variant == "source" else 100)
        assert row.gap_closed == pytest.approx((scores.mean() - s0) / (100 - s0))
    assert table.loc["source"].gap_closed == pytest.approx(0.0)
    v0 = finals("source_vica", "eval_score").mean()
    vica = finals("syn_vica_low_r_algo", "eval_score").mean()
    assert table.loc["syn_vica_low_r_algo"].gap_closed == pytest.approx((vica - v0) / (100 - v0))
    assert table.loc["syn_vica_low_r_algo"].score_std == 0.0  # one seed

    md = (tmp_path / "reports" / "results.md").read_text()
    row = table.loc["syn_low_r_algo"]
    tails = np.array([f.eval_score.iloc[-3:].mean() for f in frames["syn_low_r_algo"]])
    assert row.tail_mean == pytest.approx(tails.mean())
    assert (f"| syn_low_r_algo | arm2/manhattan | {row.score_mean:.1f} ± {row.score_std:.1f} | "
            f"{row.success_mean:.2f} ± {row.success_std:.2f} | "
            f"{tails.mean():.1f} ± {tails.std(ddof=1):.1f} | 3 | 100 | {row.gap_closed:.2f} |"
            ) in md
    assert "![syn](syn.png)" in md and "1 unfinished run(s) left out" in md


def test_curves_mean_and_std_over_seeds(runs):
    runs_dir, frames = runs
    records, _ = load_runs(runs_dir)
    algo = [r for r in records["syn"] if r.variant == "syn_low_r_algo"]
    c = curves(algo)
    stacked = np.stack([df["eval_score"].to_numpy() for df in frames["syn_low_r_algo"]])
    np.testing.assert_allclose(c["score_mean"], stacked.mean(0))
    np.testing.assert_allclose(c["score_std"], stacked.std(0, ddof=1))
    np.testing.assert_array_equal(c["target_steps"], frames["syn_low_r_algo"][0]["target_steps"])


def test_single_recipe_folder_and_cli(runs, tmp_path, capsys):
    from rc_offline.cli import main

    runs_dir, _ = runs
    records, unfinished = load_runs(runs_dir / "syn")
    assert list(records) == ["syn"] and unfinished == {"syn": 1}
    assert main(["report", str(runs_dir), "--out", str(tmp_path / "r2")]) == 0
    assert "syn: 5 variants, 10 runs" in capsys.readouterr().out
    assert (tmp_path / "r2" / "results.md").exists()
    assert main(["report", str(runs_dir), "--out", str(tmp_path / "r3"), "--recipe", "sin"]) == 2
    assert "did you mean 'syn'" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(RcOfflineError, match="no finished runs"):
        load_runs(tmp_path / "empty")


def _budget_sweep(tmp_path: Path) -> tuple[Path, dict]:
    root = tmp_path / "runs" / "sweep"
    finals: dict[tuple[str, int], list[float]] = {}
    plan = [("b0_no_dyn", "none", 0, False)] + [
        (f"b{b}_{kind}", "none", b, kind == "algo") for b in (100, 1000, 10000)
        for kind in ("algo", "no_dyn")] + [("target_b1000", "target", 1000, False),
                                           ("source", "source", 0, False)]
    for variant, baseline, budget, dynamics in plan:
        for seed in range(2):
            df = make_run(root, variant, seed, baseline, budget)
            path = root / variant / f"seed{seed}" / "summary.json"
            summary = json.loads(path.read_text())
            summary |= {"target_budget": budget, "compensation": {"dynamics": dynamics}}
            if dynamics:
                summary["dynamics_diagnostics"] = {
                    "heldout_accuracy_sas": 0.9 + 0.01 * seed, "heldout_ece_sas": 0.05,
                    "rank_correlation": 0.5, "feasible_fraction": 0.4,
                    "delta_r_feasible_mean": 0.0, "delta_r_infeasible_mean": -1.0,
                    "saturated": seed == 1}
                summary["model_diagnostics"] = {"model_error_1": 0.1 * (seed + 1),
                                                "model_error_5": 0.5, "model_cut_fraction": 0.0,
                                                "model_error_1_as_source": 0.4}
            path.write_text(json.dumps(summary))
            line = ("target only" if baseline == "target" else
                    "compensated (Δr_dyn on)" if dynamics else "compensated, no Δr_dyn")
            if baseline != "source":
                finals.setdefault((line, budget), []).append(float(df.eval_score.iloc[-1]))
    return tmp_path / "runs", finals


def test_budget_curve_and_diagnostics_tables(tmp_path):
    from rc_offline.experiments.report import budget_table, is_budget_sweep

    runs_dir, finals = _budget_sweep(tmp_path)
    written, _ = write_report(runs_dir, tmp_path / "reports", recipes_dir=tmp_path)
    assert (tmp_path / "reports" / "sweep-budget.png").exists()
    runs, _ = load_runs(runs_dir)
    assert is_budget_sweep(runs["sweep"])
    table = budget_table(runs["sweep"])
    for (line, budget), scores in finals.items():
        row = table[(table.line == line) & (table.budget == budget)].iloc[0]
        assert row.score_mean == pytest.approx(np.mean(scores))
    md = (tmp_path / "reports" / "results.md").read_text()
    assert "Final score against target budget" in md
    assert "| b100_algo | 2 | 0.905 |" in md and "1/2 |" in md  # means, saturated count
    assert "Model-mode diagnostics" in md
    assert "| b100_algo | 2 | 0.150 | 0.500 | 0.400 | 0.000 |" in md  # means over seeds


def test_a_plain_recipe_is_no_budget_sweep(runs, tmp_path):
    runs_dir, _ = runs
    write_report(runs_dir, tmp_path / "reports", recipes_dir=tmp_path)
    assert not (tmp_path / "reports" / "syn-budget.png").exists()
    assert "Dynamics-compensation diagnostics" not in (tmp_path / "reports" / "results.md").read_text()
