"""The reproduction beside the paper: its Table I as reference data, ours against it per cell,
and how well the two agree (Spearman's ρ, mean |Δ|).

The paper's numbers are for comparison only: no training choice is tuned to them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .figures import panel_grid, styled
from .table import PAPER_LEVELS, TABLE1_COLUMNS, beta_md, estimate_html, learned_models, model_label, number

PAPER_TABLE1 = Path(__file__).resolve().parents[1] / "data" / "reference" / "paper_table1.csv"
PAPER_MODELS = tuple(learned_models(TABLE1_COLUMNS))  # the paper's 11, at its levels


def paper_table1(path: Path = PAPER_TABLE1) -> pd.DataFrame:
    """The paper's Table I, one row per cell: metric, beta_eval, model, paper (96 rows)."""
    wide = pd.read_csv(path, comment="#", dtype={"beta_eval": str})
    return wide.melt(id_vars=["metric", "beta_eval"], var_name="model", value_name="paper")


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (ties share their mean rank).

    Args:
        x, y: shape (n,).
    """
    rx, ry = pd.Series(x).rank().to_numpy(), pd.Series(y).rank().to_numpy()
    return float(np.corrcoef(rx, ry)[0, 1])


def versus_paper(cells: pd.DataFrame, paper: pd.DataFrame) -> pd.DataFrame:
    """Our Table I cells beside the paper's: metric, beta_eval, model, ours, low, high, paper,
    delta (ours − paper); cells of models not trained here are left out."""
    ours = cells[["metric", "beta_eval", "model", "estimate", "low", "high"]].rename(columns={"estimate": "ours"})
    table = paper.merge(ours, on=["metric", "beta_eval", "model"], how="inner").dropna(subset=["ours"])
    table["delta"] = table.ours - table.paper
    return table


def agreement(versus: pd.DataFrame) -> dict[str, float | int]:
    """Over the paper's model cells (11 models × 4 β_eval × TPR/AOR, the ones trained here):
    Spearman's ρ and the mean |Δ|; over the PR cells: the mean |Δ|."""
    models = versus[versus.model.isin(PAPER_MODELS)]
    pr = versus[versus.model == "PR"]
    return {"model_cells": len(models),
            "spearman_rho": round(spearman(models.ours.to_numpy(), models.paper.to_numpy()), 3) if len(models) > 2 else float("nan"),
            "mean_abs_delta": round(float(models.delta.abs().mean()), 3) if len(models) else float("nan"),
            "PR_mean_abs_delta": round(float(pr.delta.abs().mean()), 3) if len(pr) else float("nan")}


def versus_html(versus: pd.DataFrame, reading: str, metrics: tuple[str, ...] = ("TPR", "AOR")) -> str:
    """One reading against the paper as an HTML table: a row per model, a column per (metric,
    beta_eval) of ``metrics``; each cell ours with its interval, and below it the paper's value and Δ."""
    keys = [(m, b) for m in metrics for b in PAPER_LEVELS]
    head = ("<tr><th rowspan='2'>model</th>" + "".join(f"<th colspan='{len(PAPER_LEVELS)}' style='text-align:center'>{m}</th>" for m in metrics)
            + "</tr><tr>" + "".join(f"<th style='text-align:center'>β_eval = {beta_md(b)}</th>" for _, b in keys) + "</tr>")
    index = versus.set_index(["model", "metric", "beta_eval"])
    rows = []
    for model in [m for m in (*PAPER_MODELS, "PR") if m in set(versus.model)]:
        cells = []
        for metric, beta in keys:
            if (model, metric, beta) not in index.index:
                cells.append("<td>--</td>")
                continue
            c = index.loc[(model, metric, beta)]
            cells.append(f"<td style='text-align:center'>{estimate_html(c.ours, c.low, c.high)}<br>"
                         f"<small style='white-space:nowrap'>paper {c.paper:.2f}</small><br>"
                         f"<small style='white-space:nowrap'>Δ {c.delta:+.2f}</small></td>")
        rows.append(f"<tr><th style='text-align:left'>{model_label(model)}</th>{''.join(cells)}</tr>")
    caption = reading if metrics == ("TPR", "AOR") else f"{reading}, {' and '.join(metrics)}"
    return (f"<table><caption>Ours against the paper: {caption}</caption><thead>{head}</thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def agreement_table(readings: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """ρ and mean |Δ| per reading (rows)."""
    table = pd.DataFrame({name: agreement(v) for name, v in readings.items()}).T.rename_axis("reading")
    return table.astype({"model_cells": int})


def versus_markdown(readings: dict[str, pd.DataFrame]) -> str:
    """Every reading's cells against the paper, as markdown (``table1_vs_paper.md``)."""
    lines = ["| reading | metric | β_eval | model | ours [95% CI] | paper | Δ |", "|---|---|---|---|---|---|---|"]
    for name, v in readings.items():
        for r in v.itertuples():
            lines.append(f"| {name} | {r.metric} | {beta_md(r.beta_eval)} | {r.model} | {number(r.ours)} "
                         f"[{number(r.low)}, {number(r.high)}] | {r.paper:.2f} | {r.delta:+.3f} |")
    return "\n".join(lines) + "\n"


@styled
def paper_scatter_figure(readings: dict[str, pd.DataFrame]) -> Figure:
    """Ours against the paper's value for every cell, one panel per reading: the paper's 88
    model cells (TPR and AOR) and its 8 PR cells, with the diagonal."""
    fig, axes, _ = panel_grid(len(readings), (4.2, 4.3), columns=2)
    for k, (ax, (name, v)) in enumerate(zip(axes, readings.items())):
        for metric, marker in (("TPR", "o"), ("AOR", "s")):
            part = v[(v.metric == metric) & v.model.isin(PAPER_MODELS)]
            ax.scatter(part.paper, part.ours, marker=marker, s=22, alpha=0.75, label=f"models, {metric}")
            pr = v[(v.metric == metric) & (v.model == "PR")]
            ax.scatter(pr.paper, pr.ours, marker="*", s=90, color="black" if metric == "TPR" else "grey", label=f"PR, {metric}")
        ax.plot([0, 1], [0, 1], "k--", lw=0.8)
        stats = agreement(v)
        ax.set_title(f"{name}\nρ = {stats['spearman_rho']:.2f}, mean |Δ| = {stats['mean_abs_delta']:.2f} (models)")
        ax.set_xlabel("the paper's value")
        if k % 2 == 0:
            ax.set_ylabel("ours (this run)")
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left")
    fig.tight_layout()
    return fig


def compare_with_paper(cells_by_reading: dict[str, pd.DataFrame], folders: list[Path],
                       paper: pd.DataFrame | None = None) -> tuple[dict[str, pd.DataFrame], pd.DataFrame]:
    """Every reading's Table I cells against the paper's; writes ``table1_vs_paper.csv`` and
    ``.md`` into each folder.

    Args:
        cells_by_reading: reading (split) name -> :func:`~prefstudy.evaluation.table.table1_cells`.

    Returns:
        ({reading: :func:`versus_paper`}, :func:`agreement_table`).
    """
    from ..core.artifacts import atomic_write_text

    paper = paper_table1() if paper is None else paper
    readings = {name: versus_paper(cells, paper) for name, cells in cells_by_reading.items()}
    frame = pd.concat([v.assign(reading=name) for name, v in readings.items()], ignore_index=True)
    for folder in folders:
        atomic_write_text(Path(folder) / "table1_vs_paper.csv", frame.to_csv(index=False, float_format="%.6f"))
        atomic_write_text(Path(folder) / "table1_vs_paper.md", versus_markdown(readings))
    return readings, agreement_table(readings)
