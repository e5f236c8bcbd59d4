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


# Table I's columns: (group, beta_train, model name); two columns the paper lacks at the end.
TABLE1_COLUMNS = (
    *(("Single Target†", b, f"single_{b}") for b in BETA_ORDER),
    *(("Distribution†", b, f"distribution_{b}") for b in BETA_ORDER),
    *(("Noisy Distribution‡", b, f"noisy_distribution_{b}") for b in BETA_ORDER[1:]),
    ("PR", "N/A", "PR"),
    ("Bayes-optimal", "N/A", "Bayes-optimal"),
    ("Train-prior ceiling", "N/A", "train-prior ceiling"),
    ("Uniform", "N/A", "uniform"),
)
# Beyond the paper: our architectures (prefstudy.learning.model), with the ceiling beside them.
EXTENSION_COLUMNS = (
    *(("Compositional Single Target (ext.)", b, f"compositional_single_{b}") for b in BETA_ORDER),
    *(("Compositional Distribution (ext.)", b, f"compositional_distribution_{b}") for b in BETA_ORDER),
    ("Set Distribution (ext.)", "none", "set_distribution_none"),
    ("Bayes-optimal", "N/A", "Bayes-optimal"),
)
BETA_TEX = {"none": r"$\emptyset$", "10": "$10$", "1": "$1$", "0.5": "$0.5$", "N/A": "N/A"}
BETA_MD = {"none": "∅", "10": "10", "1": "1", "0.5": "0.5", "N/A": "N/A"}


def table1_cells(rows: pd.DataFrame, columns: tuple = TABLE1_COLUMNS) -> pd.DataFrame:
    """One row per cell of Table I (or of another column layout such as
    :data:`EXTENSION_COLUMNS`): row number, metric, beta_eval, group, beta_train, model,
    estimate, low, high, n (NaN where a model was not trained)."""
    index = rows.set_index(["model", "beta_eval", "metric"])
    cells = []
    number = 0
    for metric in ("TPR", "AOR"):
        for beta_eval in BETA_ORDER:
            number += 1
            for group, beta_train, model in columns:
                key = (model, beta_eval, metric)
                found = index.loc[key] if key in index.index else None
                cells.append({"row": number, "metric": metric, "beta_eval": beta_eval, "group": group, "beta_train": beta_train,
                              "model": model,
                              **{k: (float(found[k]) if found is not None else float("nan")) for k in ("estimate", "low", "high")},
                              "n": int(found["n"]) if found is not None else 0})
    return pd.DataFrame(cells)


def _grid(cells: pd.DataFrame, with_ci: bool) -> list[tuple[int, str, str, list[str]]]:
    out = []
    for (row, metric, beta_eval), part in cells.groupby(["row", "metric", "beta_eval"], sort=True):
        values = []
        for c in part.itertuples():
            if pd.isna(c.estimate):
                values.append("--")
            elif with_ci:
                values.append(f"{c.estimate:.3f} [{c.low:.3f}, {c.high:.3f}]")
            else:
                values.append(f"{c.estimate:.3f}")
        out.append((row, metric, beta_eval, values))
    return out


def table1_markdown(cells: pd.DataFrame, columns: tuple = TABLE1_COLUMNS) -> str:
    """Table I (or another column layout) as markdown, each cell "estimate [95% CI]"."""
    header = "| | β_eval | " + " | ".join(f"{g} β_train={BETA_MD[b]}" if b != "N/A" else g for g, b, _ in columns) + " | row |"
    lines = [header, "|" + "---|" * (len(columns) + 3)]
    for row, metric, beta_eval, values in _grid(cells, with_ci=True):
        lines.append(f"| {metric} | {BETA_MD[beta_eval]} | " + " | ".join(values) + f" | ({row}) |")
    return "\n".join(lines) + "\n"


def table1_latex(cells: pd.DataFrame) -> str:
    """Table I in the paper's layout (booktabs); cells carry their 95% CI below the estimate."""
    n = len(TABLE1_COLUMNS)
    groups = [("Single Target\\dag", 4), ("Distribution\\dag", 4), ("Noisy Distribution\\ddag", 3), ("PR", 1), ("Bayes-opt.", 1), ("Train-prior", 1), ("Uniform", 1)]
    lines = [r"\begin{tabular}{ll" + "c" * n + "c}", r"\toprule"]
    lines.append(r"\multicolumn{2}{r}{\textit{Supervision:}} & " + " & ".join(f"\\multicolumn{{{w}}}{{c}}{{{g}}}" for g, w in groups) + r" & \\")
    start = 3
    rules = []
    for _, w in groups:
        rules.append(f"\\cmidrule(lr){{{start}-{start + w - 1}}}")
        start += w
    lines.append(" ".join(rules))
    lines.append(r"\multicolumn{2}{r}{$\beta_{train}$:} & " + " & ".join(BETA_TEX[b] for _, b, _ in TABLE1_COLUMNS) + r" & \textit{row} \\ \midrule")
    for row, metric, beta_eval, values in _grid(cells, with_ci=False):
        ci = cells[(cells.row == row)]
        low_high = ["" if pd.isna(c.low) else f"\\tiny[{c.low:.2f}, {c.high:.2f}]" for c in ci.itertuples()]
        label = metric if beta_eval == "none" else ""
        lines.append(f"{label} & $\\beta_{{eval}}={BETA_TEX[beta_eval].strip('$')}$ & " + " & ".join(values) + f" & ({row}) \\\\")
        lines.append(" & & " + " & ".join(low_high) + r" & \\")
        if row == 4:
            lines.append(r"\midrule")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"
