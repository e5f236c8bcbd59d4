"""The scaling study of the paper's architecture (issue 23): model size, patience and data.

Each ``configs/scaling_*.yaml`` is one point of the study (a dataset size M, the default or
the paper's layer sizes, a patience), trained through the sweep up to notebook 05.
:func:`collect_scaling` reads what those runs left (test TPR and AOR, the kept and the last
epoch, the distinct training sequences) and measures the train TPR of each kept model on a
seeded sample of its training examples; :func:`write_scaling` keeps the rows of points whose
data are absent from the committed CSV, and says which. Outside ``make reproduce``'s training.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ..core.artifacts import PROJECT_ROOT, atomic_write_text, read_manifest, stage_dir
from ..core.config import StudyConfig, load_config
from ..core.errors import ArtifactError
from .figures import panel_grid
from .table import model_label

SCALING_CONFIGS = "configs/scaling_*.yaml"
SCALING_CSV = PROJECT_ROOT / "figures" / "scaling" / "scaling.csv"
TRAIN_SAMPLE = 20_000  # training examples scored per model for its train TPR
COLUMNS = ["config", "model", "split", "M", "sizes", "patience", "max_epochs", "learning_rate", "train sequences",
           "kept epoch", "last epoch", "test TPR none", "test TPR 10", "test AOR none", "test AOR 10", "train TPR none",
           "train TPR 10", "code"]


def setting(config: StudyConfig) -> dict:
    """What a scaling config varies, from its content (not its name)."""
    t = config.training
    size = "paper" if (t.embedding, t.hidden, t.choice_embedding, t.mlp) == (64, 128, 16, 512) else "default"
    return {"split": config.dataset.split, "M": config.dataset.examples, "sizes": size, "patience": t.patience,
            "max_epochs": t.max_epochs, "learning_rate": t.learning_rates[0]}


def train_tprs(config: StudyConfig, model_name: str, betas: tuple[float | None, ...], seed: int = 0) -> list[float]:
    """TPR of the kept model ``model_name`` on a seeded sample of at most :data:`TRAIN_SAMPLE`
    training examples, users at each of ``betas`` (the model and data loaded once)."""
    import torch

    from ..data.dataset import load_split
    from ..learning.model import pool_tensors
    from ..learning.train import predict
    from ..learning.training_stage import load_trained
    from ..planning.pool import load_pool
    from ..planning.preferences import preference_space

    torch.set_num_threads(1)
    space = preference_space(config)
    pool = load_pool(stage_dir(config.name, "02_trajectory_pool") / "trajectory_pool.json")
    tensors = pool_tensors(pool.trajectories, config.training.with_state)
    model = load_trained(config, space, tensors, stage_dir(config.name, "05_train_model"), model_name)
    train = load_split(stage_dir(config.name, "03_simulated_users"), "train")
    rows = np.sort(np.random.default_rng(seed).permutation(len(train))[:TRAIN_SAMPLE])
    queries, true = np.asarray(train.example_queries()[rows]), np.asarray(train.example_preference)[rows]
    return [float((space.index_of(predict(model, tensors, queries, np.asarray(train.choices(beta))[rows], "cpu")) == true).mean())
            for beta in betas]


def collect_scaling(paths: list[Path]) -> tuple[pd.DataFrame, list[str]]:
    """One row per (scaling config, model) whose training finished, and the configs (or
    models) without data.

    Returns:
        (rows: config, model, split, M, sizes, patience, max_epochs, train sequences, kept
        epoch, last epoch, TPR/AOR test at beta_eval none and 10, train TPR none and 10,
        code; the names without data).
    """
    from ..data.dataset import load_split

    rows, absent = [], []
    for path in paths:
        config = load_config(path)
        data = read_manifest(config.name, "03_simulated_users")
        if data is None:
            absent.append(config.name)
            continue
        sequences = len(load_split(stage_dir(config.name, "03_simulated_users"), "train").queries)
        for model in config.training.models:
            manifest = read_manifest(config.name, f"05_train_model/{model}")
            folder = stage_dir(config.name, "05_train_model") / model
            if manifest is None:
                absent.append(f"{config.name}/{model}")
                continue
            evaluation = pd.read_csv(folder / "evaluation.csv", dtype={"beta_eval": str}).set_index(["metric", "beta_eval"]).estimate
            selection = pd.read_csv(folder / "selection.csv")
            grid = pd.read_csv(folder / "grid.csv")
            row = {"config": config.name, "model": model, **setting(config), "train sequences": sequences,
                   "kept epoch": float(selection[selection.selected].epoch.iloc[0]), "last epoch": float(grid.epochs.max())}
            for metric in ("TPR", "AOR"):
                for beta in ("none", "10"):
                    row[f"test {metric} {beta}"] = float(evaluation.get((metric, beta), np.nan))
            row["train TPR none"], row["train TPR 10"] = train_tprs(config, model, (None, 10.0))
            row["code"] = manifest["inputs"]["code"][:12]
            rows.append(row)
    return pd.DataFrame(rows, columns=COLUMNS), absent


def write_scaling(paths: list[Path], out: Path = SCALING_CSV) -> tuple[pd.DataFrame, list[str]]:
    """Collect, keep the committed rows of the points without data, write the CSV and the
    figure; returns the table and a line per point taken from the committed CSV.

    Kept rows are written as they were read (``6.0000`` stays ``6.0000``), so that a run with no
    new data leaves the committed CSV byte-identical; a table equal to the committed one
    leaves its figure alone (a figure is redrawn when its table changes or it is missing).
    """
    fresh, absent = collect_scaling(paths)
    kept: list[str] = []
    if out.is_file() and absent:
        old = pd.read_csv(out).reindex(columns=COLUMNS)  # a column the committed CSV predates stays empty
        pattern = "|".join(re.escape(a) for a in absent)
        reuse = old[(old.config + "/" + old.model).str.fullmatch(f"({pattern})(/.*)?")]
        if len(reuse):
            kept = sorted(set(reuse.config + "/" + reuse.model))
            # concat with an empty frame gives object columns, which float_format skips (6.0, not 6.0000)
            fresh = reuse if fresh.empty else pd.concat([fresh, reuse], ignore_index=True)
    if fresh.empty:
        return fresh, kept
    table = fresh.infer_objects().sort_values(["split", "sizes", "patience", "learning_rate", "model", "M"]).reset_index(drop=True)
    text = table.to_csv(index=False, float_format="%.4f")
    figures = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    if out.is_file() and out.read_text() == text and all(f.is_file() for f in figures):
        return table, kept
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    from .figures import save_figure

    save_figure(scaling_figure(table), out.with_suffix(".png"))
    plt.close("all")
    return table, kept


def scaling_figure(table: pd.DataFrame) -> Figure:
    """Test TPR (filled markers, solid) and train TPR (hollow, dotted) at beta = none against the
    distinct training sequences, one panel per model, one colour per (sizes, patience, learning
    rate, split), the paper's test TPR dashed (at its own scale, M = 2,627,664); a point trained
    to fewer epochs than the rest of its line is labelled with its cap."""
    from .paper import paper_table1

    reference = paper_table1()
    paper = reference[(reference.metric == "TPR") & (reference.beta_eval == "none")].set_index("model").paper
    models = list(dict.fromkeys(table.model))
    fig, axes, legend_cell = panel_grid(len(models), (4.2, 3.6), columns=2, spare=True)
    columns = ["sizes", "patience", "learning_rate", "split"]
    settings = list(dict.fromkeys(table[columns].itertuples(index=False, name=None)))
    colours = dict(zip(settings, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 3))
    for k, (ax, model) in enumerate(zip(axes, models)):
        part = table[table.model == model]
        for key, group in part.groupby(columns, sort=False):
            group = group.sort_values("train sequences")
            label = f"{key[0]} sizes, patience {key[1]}, lr {key[2]:g}" + ("" if key[3] == "pairs" else " (headline split)")
            marker = "o" if key[3] == "pairs" else "D"
            ax.plot(group["train sequences"], group["test TPR none"], marker=marker, color=colours[key], label=label)
            ax.plot(group["train sequences"], group["train TPR none"], marker=marker, ls=":", color=colours[key], mfc="white")
            capped = group[group.max_epochs < group.max_epochs.max()]  # a compute budget, said beside the point
            for x, y, cap in zip(capped["train sequences"], capped["test TPR none"], capped.max_epochs):
                ax.annotate(f"≤ {cap:g} epochs", (x, y), xytext=(-6, -6), textcoords="offset points", ha="right",
                            va="top", fontsize=8.5, color=colours[key])  # below left: the last point sits at the edge, lines above
        if model in paper.index:
            ax.axhline(paper[model], color="black", ls="--", lw=1, label="the paper's test TPR (its scale)")
        ax.set_xscale("log", base=2)
        sequences = sorted(set(table["train sequences"]))
        ax.set_xticks(sequences, [f"{n:,}" for n in sequences], rotation=30 if len(sequences) > 3 else 0)
        ax.minorticks_off()
        ax.set_title(model_label(model))
        if k % 2 == 0:
            ax.set_ylabel("TPR at β = ∅ (filled, solid: test;\nhollow, dotted: train)")
        ax.set_xlabel("distinct training sequences")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    handles, labels = [], []
    for ax in axes:  # every setting once, and the paper's line
        for handle, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    legend_cell.legend(handles, labels, loc="center", title="setting", borderaxespad=0)
    fig.tight_layout()
    return fig


def read_scaling_csv(path: Path = SCALING_CSV) -> pd.DataFrame:
    """The committed scaling study (``figures/scaling/scaling.csv``).

    Raises:
        ArtifactError: one line naming the file, when it is missing or lacks a column.
    """
    if not path.is_file():
        raise ArtifactError(f"{path}: missing; restore it with git checkout, or collect it with python -m prefstudy scaling")
    table = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in table.columns and c != "code"]
    if missing:
        raise ArtifactError(f"{path}: column {missing[0]!r} is missing; recollect it with python -m prefstudy scaling")
    return table


def scaling_summary(table: pd.DataFrame, metric: str = "test TPR none") -> pd.DataFrame:
    """Test TPR at β_eval = ∅ per setting (rows) and number of training sequences (columns), with
    the paper's value at its own scale beside it.

    Args:
        table: :func:`read_scaling_csv`.

    Returns:
        Index (model, split: ``pairs`` or ``headline``, sizes, lr, patience); a column per
        training-sequence count, then ``paper`` (its Table I, M = 2,627,664).
    """
    from .paper import paper_table1

    reference = paper_table1()
    paper = reference[(reference.metric == "TPR") & (reference.beta_eval == "none")].set_index("model").paper
    keys = ["model", "split", "sizes", "learning_rate", "patience"]
    short = table.assign(split=table.split.replace({"pairs_and_preferences": "headline"}))
    wide = short.pivot_table(index=keys, columns="train sequences", values=metric, aggfunc="first")
    wide.columns = [f"{n:,}" for n in wide.columns]
    wide["paper"] = [paper.get(model, np.nan) for model in wide.index.get_level_values("model")]
    wide.columns.name = "training sequences"
    return wide.rename(index=model_label, level="model").rename_axis(index={"learning_rate": "lr"})
