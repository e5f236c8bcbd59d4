"""Result tables: pivots of evaluation rows, with 95% intervals."""

from __future__ import annotations

import pandas as pd

BETA_ORDER = ("none", "10", "1", "0.5")


def format_cell(estimate: float, low: float, high: float) -> str:
    if pd.isna(low):
        return f"{estimate:.3f}"
    return f"{estimate:.3f} [{low:.3f}, {high:.3f}]"


def estimate_table(rows: pd.DataFrame, metrics: tuple[str, ...] = ("TPR", "AOR"), models: list[str] | None = None) -> pd.DataFrame:
    """Rows (metric, beta_eval), columns models, cells "estimate [low, high]"."""
    frame = rows[rows.metric.isin(metrics)].copy()
    frame["cell"] = [format_cell(e, lo, hi) for e, lo, hi in zip(frame.estimate, frame.low, frame.high)]
    table = frame.pivot_table(index=["metric", "beta_eval"], columns="model", values="cell", aggfunc="first")
    order = [(m, b) for m in metrics for b in BETA_ORDER if (m, b) in table.index]
    table = table.loc[order]
    if models is not None:
        table = table[[m for m in models if m in table.columns]]
    return table
