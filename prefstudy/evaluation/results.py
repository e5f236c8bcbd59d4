"""Notebook 06's steps: gather every evaluation, render Table I, check the claims."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ..core.artifacts import atomic_write_text, read_manifest, stage_dir
from ..core.config import StudyConfig, split_model_name
from ..data.users import beta_levels
from .figures import panel_grid, styled
from .table import (
    beta_columns,
    beta_md,
    beta_order,
    extension_columns,
    learned_models,
    levels_of,
    model_label,
    model_rows,
    table1_columns,
    table1_latex,
    table1_markdown,
)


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


def _model_order(levels: list[str]) -> list[str]:
    """Table I's columns at ``levels``, then its extension's models."""
    return [*(m for _, _, m in table1_columns(levels)), *learned_models(extension_columns(levels))]


def bayes_ratio(rows: pd.DataFrame) -> pd.DataFrame:
    """Each model's TPR divided by the Bayes-optimal TPR at the same beta_eval: one row per
    model, one column per beta_eval."""
    tpr = rows[rows.metric == "TPR"].pivot_table(index="model", columns="beta_eval", values="estimate")
    ratio = tpr.div(tpr.loc["Bayes-optimal"], axis=1)
    order = [m for m in _model_order(levels_of(rows)) if m in ratio.index and m != "Bayes-optimal"]
    return model_rows(beta_columns(ratio.loc[order]).rename_axis(index="model"))


def write_table1(cells: pd.DataFrame, folders: list[Path], stem: str = "table1", columns: tuple | None = None) -> str:
    """Write <stem>.{md,csv} into each folder, and <stem>.tex for Table I's layout (``columns``
    None: :func:`~prefstudy.evaluation.table.table1_columns` at the cells' levels); returns the
    markdown."""
    markdown = table1_markdown(cells, columns)
    for folder in folders:
        atomic_write_text(folder / f"{stem}.md", markdown)
        if columns is None:
            atomic_write_text(folder / f"{stem}.tex", table1_latex(cells))
        atomic_write_text(folder / f"{stem}.csv", cells.to_csv(index=False, float_format="%.6f"))
    return markdown


@styled
def heatmap_figure(cells: pd.DataFrame) -> Figure:
    """TPR and AOR, beta_eval x model, as two heatmaps. The colour scale spans the paper's
    learned models (0 to their largest value): the baselines, far above them, saturate, and
    their annotations say their value."""
    import seaborn as sns

    levels = levels_of(cells)
    columns = table1_columns(levels)
    labels = {m: (g.replace("†", "").replace("‡", "") + ("" if b == "N/A" else f" {beta_md(b)}")) for g, b, m in columns}
    learned = cells[cells.model.isin(learned_models(columns))].estimate
    top = float(np.ceil((learned.max() if learned.notna().any() else 1.0) * 20) / 20)
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.4))
    for ax, metric in zip(axes, ("TPR", "AOR")):
        part = cells[cells.metric == metric].pivot_table(index="beta_eval", columns="model", values="estimate", dropna=False)
        part = part.reindex(index=levels, columns=[m for _, _, m in columns]).rename(index=beta_md)
        sns.heatmap(part.rename(columns=labels), annot=True, fmt=".2f", vmin=0, vmax=top, cmap="viridis", ax=ax,
                    annot_kws={"fontsize": 8}, cbar_kws={"extend": "max", "label": f"{metric} (scale 0–{top:.2f})"})
        ax.set_title(f"{metric}: colours span the learned models; the baselines saturate")
        ax.set_xlabel("")
        ax.set_ylabel("β_eval")
        ax.tick_params(axis="x", rotation=40)
        for tick in ax.get_xticklabels():
            tick.set_horizontalalignment("right")
    fig.tight_layout()
    return fig


def seen_unseen(rows: pd.DataFrame) -> pd.DataFrame | str:
    """TPR on test preferences seen and unseen in training, per model (rows) and beta_eval;
    a sentence instead when no test preference was seen in training (then TPR unseen is TPR)."""
    part = rows[rows.metric.isin(["TPR seen", "TPR unseen"])]
    seen = part[part.metric == "TPR seen"].dropna(subset=["estimate"])
    if seen.empty:
        return ("No test preference occurs in training under this split, so *TPR unseen* equals TPR in every cell and "
                "*TPR seen* is undefined: the table of the two is not shown.")
    table = part.pivot_table(index="model", columns=["metric", "beta_eval"], values="estimate")
    return beta_columns(table)


def ceiling_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Each trained model's TPR beside the ceiling it could reach with its own beta_train:
    the Bayes-optimal predictor that assumes beta_train (misspecified wherever beta_train !=
    beta_eval); the first row is the Bayes-optimal predictor with the true beta_eval.
    Rows: models; columns: (quantity, beta_eval)."""
    tpr = rows[rows.metric == "TPR"].set_index(["model", "beta_eval"]).estimate
    levels = levels_of(rows)
    best = {b: tpr.get(("Bayes-optimal", b)) for b in levels}  # its own ceiling, in both columns
    out = [{"model": "Bayes-optimal (true β)", **{(q, b): v for q in ("TPR", "ceiling at β_train") for b, v in best.items()}}]
    learned = [*learned_models(table1_columns(levels)), *learned_models(extension_columns(levels))]
    for model in [m for m in learned if m in tpr.index.get_level_values(0)]:
        beta_train = model.rpartition("_")[2]
        row = {"model": model}
        for beta_eval in levels:
            assumed = "Bayes-optimal" if beta_train == beta_eval else f"Bayes-optimal (assumes β={beta_train})"
            row[("TPR", beta_eval)] = tpr.get((model, beta_eval))
            row[("ceiling at β_train", beta_eval)] = tpr.get((assumed, beta_eval))
        out.append(row)
    frame = pd.DataFrame(out).set_index("model")
    frame.columns = pd.MultiIndex.from_tuples(frame.columns, names=["", "beta_eval"])
    return model_rows(beta_columns(frame.astype(float)))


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
    levels = beta_order(b for _, b in table.index)
    table = table.loc[[(m, b) for m in _model_order(levels) for b in levels if (m, b) in table.index]]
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
        for _, _, model in table1_columns(beta_levels(study.users.betas)):
            path = stage_dir(study.name, "05_train_model") / model / "selection.csv"
            if read_manifest(study.name, f"05_train_model/{model}") is not None and path.is_file():
                frames.append(pd.read_csv(path).assign(split=split))
    if not frames:
        return None
    return pd.concat(frames).set_index(["model", "split", "rule"]).drop(columns="step").round(3)


@styled
def selection_view(selection: pd.DataFrame) -> pd.DataFrame:
    """:func:`selection_table` for reading: one row per model; per split, the epoch each rule
    kept and that state's test TPR at beta_eval = ∅."""
    frame = selection.reset_index()
    frame["rule"] = frame["rule"].map({"loss": "loss rule", "tpr": "TPR rule"}).fillna(frame["rule"])
    wide = frame.pivot_table(index="model", columns=["split", "rule"], values=["epoch", "TPR none"])
    wide = wide.reorder_levels([1, 0, 2], axis=1)
    splits = list(dict.fromkeys(frame.split))
    order = [(s, q, r) for s in splits for q in ("epoch", "TPR none") for r in ("loss rule", "TPR rule") if (s, q, r) in wide.columns]
    out = wide[order]
    out.columns = pd.MultiIndex.from_tuples([(s, "kept epoch" if q == "epoch" else "test TPR, β_eval = ∅", r) for s, q, r in order],
                                            names=["split", "", "rule"])
    models = [m for _, _, m in table1_columns(split_model_name(m)[2] for m in out.index) if m in out.index]
    return model_rows(out.loc[models])


@styled
def split_figure(table: pd.DataFrame) -> Figure:
    """TPR under the two splits per model, one panel per beta_eval, two panels a row (from
    split_comparison); the models by their Table I labels."""
    names = [c for c in table.columns if "−" not in c]
    levels = beta_order(table.index.get_level_values(1))
    rows = len(table) / max(len(levels), 1)
    fig, axes, _ = panel_grid(len(levels), (3.6, 0.2 * rows + 1.0), columns=2)
    for ax, beta in zip(axes, levels):
        part = table.xs(beta, level="beta_eval")
        y = np.arange(len(part))
        for k, name in enumerate(names):
            ax.barh(y + (k - 0.5) * 0.4, part[name], height=0.4, label=name)
        ax.set_yticks(y, [model_label(m) for m in part.index])
        ax.set_xlim(0, 1)
        ax.set_title(f"β_eval = {beta_md(beta)}")
        ax.set_xlabel("TPR")
        ax.grid(axis="x", alpha=0.3)
    axes[0].invert_yaxis()
    handles, labels = axes[0].get_legend_handles_labels()
    legend_inches = 0.55
    fig.set_figheight(fig.get_figheight() + legend_inches)
    fig.legend(handles, labels, title="split", loc="lower center", ncol=len(names), bbox_to_anchor=(0.5, 0.0))
    fig.tight_layout(rect=(0, legend_inches / fig.get_figheight(), 1, 1))
    return fig


def split_view(table: pd.DataFrame) -> pd.DataFrame:
    """:func:`split_comparison` for reading: one row per model, one column per beta_eval, each
    cell "first split's TPR → second's (difference)"."""
    names = [c for c in table.columns if "−" not in c]
    out = {}
    for beta in beta_order(table.index.get_level_values(1)):
        part = table.xs(beta, level="beta_eval")
        out[f"β_eval = {beta_md(beta)}"] = [f"{a:.3f} → {b:.3f} ({b - a:+.3f})" for a, b in zip(part[names[0]], part[names[1]])]
        index = part.index
    frame = pd.DataFrame(out, index=index).rename_axis(index="model")
    frame.columns.name = f"TPR: {names[0]} → {names[1]}"
    return model_rows(frame)


def robustness_table(matched: pd.DataFrame, other: pd.DataFrame, models: list[str], names: tuple[str, str]) -> pd.DataFrame:
    """TPR of the same models trained and evaluated on data of two choice models (matched
    noise, beta_train = beta_eval), beside each one's Bayes-optimal TPR."""
    out = []
    for model in models:
        beta = model.rpartition("_")[2]
        row = {"model": model, "β": beta_md(beta)}
        for rows, name in ((matched, names[0]), (other, names[1])):
            tpr = rows[rows.metric == "TPR"].set_index(["model", "beta_eval"]).estimate
            row[f"TPR ({name})"] = tpr.get((model, beta))
            row[f"Bayes-optimal ({name})"] = tpr.get(("Bayes-optimal", beta))
            row[f"ratio ({name})"] = row[f"TPR ({name})"] / row[f"Bayes-optimal ({name})"] if row[f"TPR ({name})"] is not None else None
        out.append(row)
    frame = pd.DataFrame(out).set_index(["model", "β"]).astype(float)
    frame.columns = pd.MultiIndex.from_tuples([tuple(c[:-1].split(" (")[::-1]) for c in frame.columns], names=["choice model", ""])
    return model_rows(frame)


def best_paper_model(config: StudyConfig) -> str | None:
    """The paper's model (``concat``, Table I's 11) with the highest TPR averaged over
    beta_eval; None when none is trained."""
    rows, _ = gather_rows(config)
    paper = set(learned_models(table1_columns(beta_levels(config.users.betas))))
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


def readings_table(studies: dict[str, StudyConfig]) -> pd.DataFrame:
    """What differs between the readings of the split, from their stage-03 data: kappa (the
    same for every reading: fitted on the headline split's examples), each split's share of
    the examples, and the share of test examples whose queries and answers (noise-free, and
    at beta = 10 where the study has it) also occur in train: the leak a split allows.

    Args:
        studies: {reading (split) name: its study}, each with stage 03 run.

    Returns:
        One row per reading.
    """
    from ..data.dataset import SPLITS, load_choice_model, load_split, seen_in_train

    rows = []
    for name, config in studies.items():
        folder = stage_dir(config.name, "03_simulated_users")
        parts = {split: load_split(folder, split) for split in SPLITS}
        total = sum(len(p) for p in parts.values())
        row = {"reading": name, "config": config.name, "κ": round(load_choice_model(folder).kappa, 3),
               "examples": total, "train / val / test": " / ".join(f"{len(parts[s]) / total:.0%}" for s in SPLITS)}
        for beta in (None, *(b for b in config.users.betas if b == 10)):
            label = "∅" if beta is None else f"{beta:g}"
            row[f"test examples seen in train, β = {label}"] = round(float(seen_in_train(parts["train"], parts["test"], beta).mean()), 3)
        rows.append(row)
    return pd.DataFrame(rows).set_index("reading")
