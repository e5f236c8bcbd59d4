"""Result tables: pivots of evaluation rows, with 95% intervals."""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import pandas as pd

# PAPER_LEVELS: the paper's noise levels (its Table I). A study's own come from its
# users.betas: every function below orders and spells the labels it is given, whatever they are.
from ..core.config import PAPER_LEVELS


def _is_beta(label: str) -> bool:
    try:
        return float(label) > 0
    except ValueError:
        return False


def beta_rank(label: object) -> tuple[int, float]:
    """The sort key of the one order of β labels: ∅ (noise-free) first, then from the largest β
    (the least noise) down; any other label (``"N/A"``) after them."""
    text = str(label)
    if text == "none":
        return (0, 0.0)
    return (1, -float(text)) if _is_beta(text) else (2, 0.0)


def beta_order(labels: Iterable[object]) -> list[str]:
    """The distinct labels of ``labels`` in the one order (:func:`beta_rank`; ties keep the
    order given)."""
    return sorted(dict.fromkeys(str(label) for label in labels), key=beta_rank)


def beta_md(label: object) -> str:
    """A β label as text: ``"none"`` is ∅; any other label is itself."""
    return "∅" if str(label) == "none" else str(label)


def beta_tex(label: object) -> str:
    """A β label in LaTeX: ``$\\emptyset$``, ``$10$``; a label that is no β (``"N/A"``) as it is."""
    text = str(label)
    if text == "none":
        return r"$\emptyset$"
    return f"${text}$" if _is_beta(text) else text


def number(value: float) -> str:
    """The one way every table writes a number (three decimals, correctly rounded; the
    notebooks' pandas tables use it too, through ``display.float_format``)."""
    return "--" if pd.isna(value) else f"{value:.3f}"


def format_cell(estimate: float, low: float, high: float) -> str:
    if pd.isna(low):
        return number(estimate)
    return f"{number(estimate)} [{number(low)}, {number(high)}]"


def beta_columns(table: pd.DataFrame, name: str = "β_eval") -> pd.DataFrame:
    """A table whose columns (or last column level) are beta labels, in the one order
    (:func:`beta_order`) and the one spelling (∅), the column axis named ``name``."""
    if isinstance(table.columns, pd.MultiIndex):
        keys = sorted(table.columns, key=lambda k: (list(dict.fromkeys(c[:-1] for c in table.columns)).index(k[:-1]), beta_rank(k[-1])))
        out = table[keys]
        out.columns = pd.MultiIndex.from_tuples([(*k[:-1], beta_md(k[-1])) for k in keys],
                                                names=[*table.columns.names[:-1], name])
        return out
    keys = sorted(table.columns, key=beta_rank)
    out = table[keys].rename(columns=beta_md)
    out.columns.name = name
    return out


def beta_labels(frame: pd.DataFrame) -> pd.DataFrame:
    """A table for reading with beta written the one way: "none" becomes ∅ in column names
    ("TPR none" -> "TPR ∅") and in the cells of columns that hold beta labels."""
    out = frame.rename(columns=lambda c: c.replace("none", "∅") if isinstance(c, str) else c)
    for column in out.columns:
        if isinstance(column, str) and "β" in column and not pd.api.types.is_numeric_dtype(out[column]):
            out[column] = out[column].map(beta_md)
    return out


def beta_rows(table: pd.DataFrame, level: str = "beta_eval") -> pd.DataFrame:
    """A table indexed (also) by beta labels, in the one order and spelling."""
    frame = table.reset_index()
    frame[level] = pd.Categorical(frame[level].astype(str), beta_order(frame[level].astype(str)), ordered=True)
    keys = list(table.index.names)
    frame = frame.sort_values(keys, kind="stable")
    frame[level] = frame[level].map(beta_md).astype(str)
    return frame.set_index(keys).rename_axis(index={level: level.replace("beta", "β")})


def estimate_table(rows: pd.DataFrame, metrics: tuple[str, ...] = ("TPR", "AOR"), models: list[str] | None = None) -> pd.DataFrame:
    """Rows (metric, beta_eval), columns models, cells "estimate [low, high]"."""
    frame = rows[rows.metric.isin(metrics)].copy()
    frame["cell"] = [format_cell(e, lo, hi) for e, lo, hi in zip(frame.estimate, frame.low, frame.high)]
    table = frame.pivot_table(index=["metric", "beta_eval"], columns="model", values="cell", aggfunc="first")
    levels = beta_order(b for _, b in table.index)
    table = table.loc[[(m, b) for m in metrics for b in levels if (m, b) in table.index]]
    if models is not None:
        table = table[[m for m in models if m in table.columns]]
    table.index = pd.MultiIndex.from_tuples([(m, beta_md(b)) for m, b in table.index], names=["metric", "β_eval"])
    return table


def table1_columns(levels: Iterable[str] = PAPER_LEVELS) -> tuple[tuple[str, str, str], ...]:
    """Table I's columns at the noise levels ``levels`` (β labels, ∅ among them): (group,
    beta_train, model name); the baselines, which are not trained, at the end (beta_train N/A).
    The noisy-distribution models exist only at a β (their targets come from noisy answers)."""
    order = beta_order(levels)
    return (
        *(("Single Target†", b, f"single_{b}") for b in order),
        *(("Distribution†", b, f"distribution_{b}") for b in order),
        *(("Noisy Distribution‡", b, f"noisy_distribution_{b}") for b in order if b != "none"),
        ("PR", "N/A", "PR"),
        ("Bayes-optimal", "N/A", "Bayes-optimal"),
        ("Train-prior ceiling", "N/A", "train-prior ceiling"),
        ("Uniform", "N/A", "uniform"),
    )


def extension_columns(levels: Iterable[str] = PAPER_LEVELS) -> tuple[tuple[str, str, str], ...]:
    """Beyond the paper: our architectures (prefstudy.learning.model) at ``levels``, with the
    ceiling beside them."""
    order = beta_order(levels)
    return (
        *(("Compositional Single Target (ext.)", b, f"compositional_single_{b}") for b in order),
        *(("Compositional Distribution (ext.)", b, f"compositional_distribution_{b}") for b in order),
        ("Set Distribution (ext.)", "none", "set_distribution_none"),
        ("Bayes-optimal", "N/A", "Bayes-optimal"),
    )


def model_label(model: str) -> str:
    """A trained model as Table I or its extension heads its column: ``single_none`` is
    "Single Target† β_train=∅"; any other name (a baseline, ``PR``) is itself."""
    beta = model.rpartition("_")[2]
    for group, beta_train, name in (*table1_columns([beta]), *extension_columns([beta])):
        if name == model and beta_train != "N/A":
            return f"{group} β_train={beta_md(beta_train)}"
    return model


def model_rows(table: pd.DataFrame) -> pd.DataFrame:
    """A table indexed by model names (or with a ``model`` level), its models written by
    :func:`model_label`; other levels (a β, a query count) are left as they are."""
    if isinstance(table.index, pd.MultiIndex):
        return table.rename(index=model_label, level="model")
    return table.rename(index=model_label)


def learned_models(columns: Iterable[tuple[str, str, str]]) -> list[str]:
    """The trained models of a column layout (those with a beta_train)."""
    return [m for _, b, m in columns if b != "N/A"]


def levels_of(rows: pd.DataFrame, column: str = "beta_eval") -> list[str]:
    """The β labels of ``rows[column]`` in the one order: a study's levels, from its own rows."""
    return beta_order(rows[column].astype(str))


TABLE1_COLUMNS = table1_columns()  # the paper's layout


def table1_cells(rows: pd.DataFrame, columns: tuple | None = None, levels: Iterable[str] | None = None) -> pd.DataFrame:
    """One row per cell of Table I (or of another column layout such as
    :func:`extension_columns`): row number, metric, beta_eval, group, beta_train, model,
    estimate, low, high, n (NaN where a model was not trained)."""
    levels = levels_of(rows) if levels is None else beta_order(levels)
    columns = table1_columns(levels) if columns is None else columns
    index = rows.set_index(["model", "beta_eval", "metric"])
    cells = []
    number = 0
    for metric in ("TPR", "AOR"):
        for beta_eval in levels:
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
                values.append(format_cell(c.estimate, c.low, c.high))
            else:
                values.append(number(c.estimate))
        out.append((row, metric, beta_eval, values))
    return out


def _runs(columns: Iterable[tuple[str, str, str]]) -> list[list[tuple[str, str, str]]]:
    """A column layout's groups (adjacent columns of one group name), in order."""
    return [list(run) for _, run in itertools.groupby(columns, key=lambda column: column[0])]


def column_groups(columns: Iterable[tuple[str, str, str]]) -> list[tuple[str, int]]:
    """The groups of a column layout, each with its width, in order."""
    return [(run[0][0], len(run)) for run in _runs(columns)]


def _columns_of(cells: pd.DataFrame) -> tuple:
    """The column layout of :func:`table1_cells`' cells, in their order."""
    first = cells[cells.row == cells.row.min()]
    return tuple(first[["group", "beta_train", "model"]].itertuples(index=False, name=None))


def table1_markdown(cells: pd.DataFrame, columns: tuple | None = None) -> str:
    """Table I (or another column layout) as markdown, each cell "estimate [95% CI]"."""
    columns = _columns_of(cells) if columns is None else columns
    header = "| | β_eval | " + " | ".join(f"{g} β_train={beta_md(b)}" if b != "N/A" else g for g, b, _ in columns) + " | row |"
    lines = [header, "|" + "---|" * (len(columns) + 3)]
    for row, metric, beta_eval, values in _grid(cells, with_ci=True):
        lines.append(f"| {metric} | {beta_md(beta_eval)} | " + " | ".join(values) + f" | ({row}) |")
    return "\n".join(lines) + "\n"


LATEX_GROUPS = {"Single Target†": "Single Target\\dag", "Distribution†": "Distribution\\dag", "Noisy Distribution‡": "Noisy Distribution\\ddag",
                "Bayes-optimal": "Bayes-opt.", "Train-prior ceiling": "Train-prior"}


def table1_latex(cells: pd.DataFrame) -> str:
    """Table I in the paper's layout (booktabs); cells carry their 95% CI below the estimate."""
    columns = _columns_of(cells)
    tpr_rows = len(levels_of(cells))  # rows 1 to this are TPR's, then AOR's
    n = len(columns)
    groups = [(LATEX_GROUPS.get(group, group), n) for group, n in column_groups(columns)]
    lines = [r"\begin{tabular}{ll" + "c" * n + "c}", r"\toprule"]
    lines.append(r"\multicolumn{2}{r}{\textit{Supervision:}} & " + " & ".join(f"\\multicolumn{{{w}}}{{c}}{{{g}}}" for g, w in groups) + r" & \\")
    start = 3
    rules = []
    for _, w in groups:
        rules.append(f"\\cmidrule(lr){{{start}-{start + w - 1}}}")
        start += w
    lines.append(" ".join(rules))
    lines.append(r"\multicolumn{2}{r}{$\beta_{train}$:} & " + " & ".join(beta_tex(b) for _, b, _ in columns) + r" & \textit{row} \\ \midrule")
    for row, metric, beta_eval, values in _grid(cells, with_ci=False):
        ci = cells[(cells.row == row)]
        low_high = ["" if pd.isna(c.low) else f"\\tiny[{c.low:.2f}, {c.high:.2f}]" for c in ci.itertuples()]
        label = metric if beta_eval == "none" else ""
        lines.append(f"{label} & $\\beta_{{eval}}={beta_tex(beta_eval).strip('$')}$ & " + " & ".join(values) + f" & ({row}) \\\\")
        lines.append(" & & " + " & ".join(low_high) + r" & \\")
        if row == tpr_rows:
            lines.append(r"\midrule")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


TABLE1_NOTES = (
    "**Reading the table.** Each cell is the estimate over the test examples with its 95% bootstrap interval "
    "(over query sequences) below it. "
    "† the training targets come from the noise-free choices (single target: the user's own preference; "
    "distribution: the PMF over the preferences consistent with the noise-free answers); "
    "‡ the target distribution is built from the noisy choices at β_train. "
    "β_train is the noise in the training inputs, β_eval in the test inputs (∅: noise-free). "
    "*row* numbers the paper's rows (1–4 TPR, 5–8 AOR), which the claims below cite. "
    "PR, Bayes-optimal, train-prior ceiling and uniform are not trained (N/A). "
    "-- : not trained in this run."
)


def estimate_html(estimate: float, low: float, high: float) -> str:
    """A cell for a notebook: the estimate, and its 95% interval on a second, smaller line
    that never wraps ("0.12–0.15")."""
    if pd.isna(low):
        return number(estimate)
    return f"{number(estimate)}<br><small style='white-space:nowrap'>{low:.2f}–{high:.2f}</small>"


def estimates_html(rows: pd.DataFrame, metric: str, models: list[str], label: str = "model") -> str:
    """One metric as an HTML table: a row per model, a column per beta_eval, intervals as in
    :func:`estimate_html`."""
    part = rows[rows.metric == metric].set_index(["model", "beta_eval"])
    betas = beta_order(part.index.get_level_values(1))
    head = f"<tr><th>{label}</th>" + "".join(f"<th style='text-align:center'>β_eval = {beta_md(b)}</th>" for b in betas) + "</tr>"
    body = []
    for model in models:
        cells = []
        for b in betas:
            found = part.loc[(model, b)] if (model, b) in part.index else None
            cells.append("<td>--</td>" if found is None else
                         f"<td style='text-align:center'>{estimate_html(found.estimate, found.low, found.high)}</td>")
        body.append(f"<tr><th style='text-align:left'>{model}</th>{''.join(cells)}</tr>")
    return f"<table><caption>{metric}</caption><thead>{head}</thead><tbody>{''.join(body)}</tbody></table>"


# At most this many columns per table: Table I splits into its Single/Distribution half and its
# Noisy-Distribution-and-baselines half, so that every column is in view in a 1366-px window.
TABLE_PART_COLUMNS = 8


def column_parts(columns: tuple) -> list[tuple]:
    """``columns`` cut into parts of whole column groups, each at most :data:`TABLE_PART_COLUMNS` wide."""
    parts: list[list] = [[]]
    for group in _runs(columns):
        if parts[-1] and len(parts[-1]) + len(group) > TABLE_PART_COLUMNS:
            parts.append([])
        parts[-1].extend(group)
    return [tuple(p) for p in parts]


def table1_html(cells: pd.DataFrame, metric: str, columns: tuple | None = None, paper: pd.DataFrame | None = None,
                caption: str | None = None) -> str:
    """One metric of Table I (or of a part of its ``columns``) as an HTML table that fits a
    notebook: a header row of the column groups, one of β_train, each cell's interval on a
    second, smaller line and, with ``paper`` (its Table I: metric, beta_eval, model, paper), the
    paper's value on a third; the paper's row number last."""
    columns = _columns_of(cells) if columns is None else columns
    groups = column_groups(columns)
    head = "<tr><th rowspan='2'>β_eval</th>" + "".join(
        f"<th colspan='{n}' style='text-align:center'>{g}</th>" for g, n in groups) + "<th rowspan='2'>row</th></tr>"
    head += "<tr>" + "".join(f"<th style='text-align:center'>{beta_md(b)}</th>" for _, b, _ in columns) + "</tr>"
    reference = paper.set_index(["metric", "beta_eval", "model"]).paper if paper is not None else None
    wanted = [m for _, _, m in columns]
    part = cells[(cells.metric == metric) & cells.model.isin(wanted)]
    body = []
    for (row, beta_eval), group in part.groupby(["row", "beta_eval"], sort=False):
        values = []
        for c in group.set_index("model").reindex(wanted).itertuples():
            text = estimate_html(c.estimate, c.low, c.high)
            if reference is not None and (metric, beta_eval, c.Index) in reference.index:
                text += f"<br><small style='white-space:nowrap'>paper {reference[(metric, beta_eval, c.Index)]:.2f}</small>"
            values.append(f"<td style='text-align:center'>{text}</td>")
        body.append(f"<tr><th>{beta_md(beta_eval)}</th>{''.join(values)}<td>({row})</td></tr>")
    return f"<table><caption>{caption or metric}</caption><thead>{head}</thead><tbody>{''.join(body)}</tbody></table>"


def table1_view(cells: pd.DataFrame, columns: tuple | None = None, paper: pd.DataFrame | None = None) -> str:
    """Table I for a notebook: TPR, then AOR, each as tables of at most :data:`TABLE_PART_COLUMNS`
    columns (:func:`column_parts`), with the paper's value in each cell where ``paper`` gives one
    (:data:`TABLE1_NOTES` says what the marks mean)."""
    parts = column_parts(_columns_of(cells) if columns is None else columns)
    return "".join(
        table1_html(cells, metric, part, paper, f"{metric} ({i + 1} of {len(parts)})" if len(parts) > 1 else metric)
        for metric in ("TPR", "AOR") for i, part in enumerate(parts))
