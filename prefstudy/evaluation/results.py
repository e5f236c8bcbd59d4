"""Notebook 06's steps: gather every evaluation, render Table I, check the claims."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ..chain.artifacts import atomic_write_text, read_manifest, stage_dir
from ..chain.config import StudyConfig
from .table import BETA_ORDER, EXTENSION_COLUMNS, TABLE1_COLUMNS, table1_latex, table1_markdown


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
    order = [m for _, _, m in (*TABLE1_COLUMNS, *EXTENSION_COLUMNS[:-1]) if m in ratio.columns]
    return ratio.loc[[b for b in BETA_ORDER if b in ratio.index], order].round(3)


def write_table1(cells: pd.DataFrame, folders: list[Path], stem: str = "table1", columns: tuple = TABLE1_COLUMNS) -> str:
    """Write <stem>.{md,csv} into each folder, and <stem>.tex for the paper's layout; returns
    the markdown."""
    markdown = table1_markdown(cells, columns)
    for folder in folders:
        atomic_write_text(folder / f"{stem}.md", markdown)
        if columns is TABLE1_COLUMNS:
            atomic_write_text(folder / f"{stem}.tex", table1_latex(cells))
        atomic_write_text(folder / f"{stem}.csv", cells.to_csv(index=False, float_format="%.6f"))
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
    for model in [m for _, _, m in (*TABLE1_COLUMNS[:11], *EXTENSION_COLUMNS[:-1]) if m in tpr.index.get_level_values(0)]:
        beta_train = model.rpartition("_")[2]
        for beta_eval in BETA_ORDER:
            assumed = "Bayes-optimal" if beta_train == beta_eval else f"Bayes-optimal (assumes β={beta_train})"
            out.append({"model": model, "beta_eval": beta_eval, "TPR": tpr.get((model, beta_eval)),
                        "Bayes-optimal (true β)": tpr.get(("Bayes-optimal", beta_eval)),
                        "Bayes-optimal (β_train)": tpr.get((assumed, beta_eval))})
    return pd.DataFrame(out).set_index(["model", "beta_eval"]).round(3)


def split_comparison(rows: dict[str, pd.DataFrame], metric: str = "TPR") -> pd.DataFrame:
    """Both readings of the paper's split side by side: for each model trained under both,
    at each beta_eval, its estimate under each split, with the ceilings of each split.

    Args:
        rows: {split name: evaluation rows (gather_rows)}.

    Returns:
        Index (model, beta_eval); columns the split names (and their difference).
    """
    frames = {}
    for split, part in rows.items():
        frames[split] = part[part.metric == metric].set_index(["model", "beta_eval"]).estimate
    table = pd.DataFrame(frames).dropna()
    order = [m for _, _, m in (*TABLE1_COLUMNS, *EXTENSION_COLUMNS[:-1])]
    table = table.loc[[(m, b) for m in order for b in BETA_ORDER if (m, b) in table.index]]
    names = list(rows)
    if len(names) == 2:
        table[f"{names[1]} − {names[0]}"] = table[names[1]] - table[names[0]]
    return table.round(3)


def selection_table(studies: dict[str, StudyConfig]) -> pd.DataFrame | None:
    """What each selection rule keeps for the paper's models, under each split.

    Args:
        studies: {split name: the study trained under it}.

    Returns:
        Index (model, split, rule); the kept step's epoch, validation loss and TPR (at
        beta_train, on that evaluation's sample) and the test TPR at each beta_eval (notebook
        05's ``selection.csv``); None when no paper model has one.
    """
    frames = []
    for split, study in studies.items():
        for _, _, model in TABLE1_COLUMNS:
            path = stage_dir(study.name, "05_train_model") / model / "selection.csv"
            if read_manifest(study.name, f"05_train_model/{model}") is not None and path.is_file():
                frames.append(pd.read_csv(path).assign(split=split))
    if not frames:
        return None
    return pd.concat(frames).set_index(["model", "split", "rule"]).drop(columns="step").round(3)


def split_figure(table: pd.DataFrame) -> Figure:
    """TPR under the two splits per model, one panel per beta_eval (from split_comparison)."""
    names = [c for c in table.columns if "−" not in c]
    levels = [b for b in BETA_ORDER if b in table.index.get_level_values(1)]
    fig, axes = plt.subplots(1, len(levels), figsize=(3.4 * len(levels), 3.8), sharey=True)
    for ax, beta in zip(np.atleast_1d(axes), levels):
        part = table.xs(beta, level="beta_eval")
        y = np.arange(len(part))
        for k, name in enumerate(names):
            ax.barh(y + (k - 0.5) * 0.4, part[name], height=0.4, label=name)
        ax.set_yticks(y, part.index, fontsize=7)
        ax.set_xlim(0, 1)
        ax.set_title(f"β_eval = {beta}", fontsize=9)
        ax.set_xlabel("TPR")
        ax.invert_yaxis()
    np.atleast_1d(axes)[0].legend(fontsize=7, title="split", title_fontsize=7)
    fig.tight_layout()
    return fig

def robustness_table(matched: pd.DataFrame, other: pd.DataFrame, models: list[str], names: tuple[str, str]) -> pd.DataFrame:
    """TPR of the same models trained and evaluated on data of two choice models (matched
    noise, beta_train = beta_eval), beside each one's Bayes-optimal TPR."""
    out = []
    for model in models:
        beta = model.rpartition("_")[2]
        row = {"model": model, "β": beta}
        for rows, name in ((matched, names[0]), (other, names[1])):
            tpr = rows[rows.metric == "TPR"].set_index(["model", "beta_eval"]).estimate
            row[f"TPR ({name})"] = tpr.get((model, beta))
            row[f"Bayes-optimal ({name})"] = tpr.get(("Bayes-optimal", beta))
            row[f"ratio ({name})"] = row[f"TPR ({name})"] / row[f"Bayes-optimal ({name})"] if row[f"TPR ({name})"] is not None else None
        out.append(row)
    return pd.DataFrame(out).set_index(["model", "β"]).astype(float).round(3)


def best_paper_model(config: StudyConfig) -> str | None:
    """The paper's model (``concat``, Table I's 11) with the highest TPR averaged over
    beta_eval; None when none is trained."""
    rows, _ = gather_rows(config)
    paper = {m for _, _, m in TABLE1_COLUMNS[:11]}
    tpr = rows[(rows.metric == "TPR") & rows.model.isin(paper)].groupby("model").estimate.mean()
    return None if tpr.empty else str(tpr.idxmax())


def companion_problem(study: StudyConfig, other: StudyConfig, other_path: str, role: str) -> str | None:
    """Why a companion run (the other split, the robustness study) cannot be shown beside
    ``study``: it has not been run, or it is at another scale. None when it can."""
    if read_manifest(other.name, "04_targets_and_baselines") is None:
        return f"{role} has not been run: python -m prefstudy run --config {other_path} --to 05"
    if other.dataset.examples != study.dataset.examples:
        return (f"{role} ({other_path}) has M = {other.dataset.examples:,} examples and this study "
                f"M = {study.dataset.examples:,}: not compared")
    return None
