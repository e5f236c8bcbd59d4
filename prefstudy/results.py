"""Notebook 06's steps: gather every evaluation, render Table I, check the claims."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.figure import Figure

from .artifacts import atomic_write_text, read_manifest, stage_dir
from .config import StudyConfig
from .table import BETA_ORDER, TABLE1_COLUMNS, table1_latex, table1_markdown


def gather_rows(config: StudyConfig) -> tuple[pd.DataFrame, list[str]]:
    """Baseline rows and the evaluation rows of every trained model; also the models of
    ``training.models`` that have not been trained (their cells stay empty)."""
    frames = [pd.read_csv(stage_dir(config.name, "04_targets_and_baselines") / "baselines.csv", dtype={"beta_eval": str})]
    missing = []
    for model in config.training.models:
        path = stage_dir(config.name, "05_train_model") / model / "evaluation.csv"
        if read_manifest(config.name, f"05_train_model/{model}") is None or not path.is_file():
            missing.append(model)
            continue
        frames.append(pd.read_csv(path, dtype={"beta_eval": str}))
    return pd.concat(frames, ignore_index=True), missing


def bayes_ratio(rows: pd.DataFrame) -> pd.DataFrame:
    """Each model's TPR divided by the Bayes-optimal TPR at the same beta_eval."""
    tpr = rows[rows.metric == "TPR"].pivot_table(index="beta_eval", columns="model", values="estimate")
    ratio = tpr.div(tpr["Bayes-optimal"], axis=0)
    order = [m for _, _, m in TABLE1_COLUMNS if m in ratio.columns]
    return ratio.loc[[b for b in BETA_ORDER if b in ratio.index], order].round(3)


def write_table1(cells: pd.DataFrame, folders: list[Path]) -> str:
    """Write table1.{md,tex,csv} into each folder; returns the markdown."""
    markdown = table1_markdown(cells)
    for folder in folders:
        atomic_write_text(folder / "table1.md", markdown)
        atomic_write_text(folder / "table1.tex", table1_latex(cells))
        atomic_write_text(folder / "table1.csv", cells.to_csv(index=False, float_format="%.6f"))
    return markdown


def heatmap_figure(cells: pd.DataFrame) -> Figure:
    """TPR and AOR, beta_eval x model, as two seaborn heatmaps."""
    import seaborn as sns

    labels = {m: (g.replace("†", "").replace("‡", "") + ("" if b == "N/A" else f" {b}")) for g, b, m in TABLE1_COLUMNS}
    fig, axes = plt.subplots(1, 2, figsize=(13, 3.6))
    for ax, metric in zip(axes, ("TPR", "AOR")):
        part = cells[cells.metric == metric].pivot_table(index="beta_eval", columns="model", values="estimate", dropna=False)
        part = part.reindex(index=list(BETA_ORDER), columns=[m for _, _, m in TABLE1_COLUMNS])
        sns.heatmap(part.rename(columns=labels), annot=True, fmt=".2f", vmin=0, vmax=1, cmap="viridis", ax=ax,
                    annot_kws={"fontsize": 6}, cbar=metric == "AOR")
        ax.set_title(metric)
        ax.set_xlabel("")
        ax.set_ylabel("β_eval")
        ax.tick_params(axis="x", labelsize=7)
    fig.tight_layout()
    return fig


def tpr_by_split(default: pd.DataFrame, ablation: pd.DataFrame, split_names: tuple[str, str]) -> pd.DataFrame:
    """TPR of each model at each beta_eval under two dataset splits, side by side."""
    frames = []
    for rows, name in ((default, split_names[0]), (ablation, split_names[1])):
        tpr = rows[rows.metric == "TPR"].pivot_table(index="model", columns="beta_eval", values="estimate")
        tpr.columns = pd.MultiIndex.from_product([[name], tpr.columns])
        frames.append(tpr)
    return pd.concat(frames, axis=1).round(3)


def seen_unseen(rows: pd.DataFrame) -> pd.DataFrame:
    """TPR on test preferences seen and unseen in training, per model and beta_eval."""
    part = rows[rows.metric.isin(["TPR", "TPR seen", "TPR unseen"])]
    return part.pivot_table(index=["model", "beta_eval"], columns="metric", values="estimate").round(3)



def ceiling_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Each trained model's TPR beside two ceilings at the same beta_eval: the Bayes-optimal
    predictor with the true beta_eval, and with the model's own beta_train (misspecified
    wherever beta_train != beta_eval)."""
    tpr = rows[rows.metric == "TPR"].set_index(["model", "beta_eval"]).estimate
    out = []
    for model in [m for _, _, m in TABLE1_COLUMNS[:11] if m in tpr.index.get_level_values(0)]:
        beta_train = model.rpartition("_")[2]
        for beta_eval in BETA_ORDER:
            assumed = "Bayes-optimal" if beta_train == beta_eval else f"Bayes-optimal (assumes β={beta_train})"
            out.append({"model": model, "beta_eval": beta_eval, "TPR": tpr.get((model, beta_eval)),
                        "Bayes-optimal (true β)": tpr.get(("Bayes-optimal", beta_eval)),
                        "Bayes-optimal (β_train)": tpr.get((assumed, beta_eval))})
    return pd.DataFrame(out).set_index(["model", "beta_eval"]).round(3)
