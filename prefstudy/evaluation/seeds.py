"""Training variance: the paper's models trained with several training seeds on the same data.

The intervals of Table I cover the sampling of test sequences, not training. Here each of the
paper's cells is given per training seed, with its range, and each claim of Section V is
evaluated per seed: a claim whose verdict differs between seeds is ``inconclusive``.
"""

from __future__ import annotations

import pandas as pd

from ..core.config import StudyConfig, load_config
from .claims import Claim, evaluate_claims
from .paper import PAPER_MODELS
from .table import beta_md, beta_order, model_rows


def seed_cells(rows_by_seed: dict[int, pd.DataFrame], metric: str = "TPR") -> pd.DataFrame:
    """The paper's model cells per training seed, with their mean and range.

    Args:
        rows_by_seed: {training seed: evaluation rows (:func:`prefstudy.evaluation.results.gather_rows`)}.

    Returns:
        Index (model, beta_eval); a column per seed, then ``mean``, ``min``, ``max`` and
        ``range`` (max − min); only the cells every seed has.
    """
    frames = {}
    for seed, rows in rows_by_seed.items():
        part = rows[(rows.metric == metric) & rows.model.isin(PAPER_MODELS)]
        frames[f"seed {seed}"] = part.set_index(["model", "beta_eval"]).estimate
    table = pd.DataFrame(frames).dropna()
    order = [(m, b) for m in PAPER_MODELS for b in beta_order(b for _, b in table.index) if (m, b) in table.index]
    table = table.loc[order]
    seeds = list(table.columns)
    table["mean"], table["min"], table["max"] = table[seeds].mean(axis=1), table[seeds].min(axis=1), table[seeds].max(axis=1)
    table["range"] = table["max"] - table["min"]
    return table


def seed_view(cells: pd.DataFrame) -> pd.DataFrame:
    """:func:`seed_cells` for reading: a row per model, a column per beta_eval, each cell
    "mean (min–max)" over the seeds."""
    out = {}
    for beta in beta_order(cells.index.get_level_values(1)):
        part = cells.xs(beta, level="beta_eval")
        out[f"β_eval = {beta_md(beta)}"] = [f"{r['mean']:.3f} ({r['min']:.3f}–{r['max']:.3f})" for _, r in part.iterrows()]
        index = part.index
    frame = pd.DataFrame(out, index=index).rename_axis(index="model")
    frame.columns.name = f"TPR over {sum(c.startswith('seed ') for c in cells.columns)} training seeds: mean (min–max)"
    return model_rows(frame)


def claims_across_seeds(rows_by_seed: dict[int, pd.DataFrame], claims: list[Claim]) -> pd.DataFrame:
    """Each claim's verdict per training seed, and across them: the common verdict, or
    ``inconclusive`` where the seeds disagree."""
    verdicts = {f"seed {seed}": evaluate_claims(rows, claims).verdict for seed, rows in rows_by_seed.items()}
    first = evaluate_claims(next(iter(rows_by_seed.values())), claims)
    table = pd.DataFrame({"RQ": first.RQ, "comparison": first.comparison, **verdicts})
    columns = list(verdicts)
    same = table[columns].nunique(axis=1) == 1
    table["across seeds"] = table[columns[0]].where(same, "inconclusive")
    return table


def seed_verdicts(claims: pd.DataFrame) -> pd.DataFrame:
    """How many claims get each verdict, per training seed and across the seeds (from
    :func:`claims_across_seeds`): one row per verdict."""
    columns = [c for c in claims.columns if c.startswith("seed ") or c == "across seeds"]
    order = ["holds", "does not hold", "inconclusive", "not evaluated"]
    table = pd.DataFrame({c: claims[c].value_counts() for c in columns}).reindex(order).fillna(0).astype(int)
    return table[table.sum(axis=1) > 0].rename_axis(index="verdict")


def seeds_disagree(claims: pd.DataFrame) -> int:
    """How many claims get different verdicts from different training seeds."""
    return int((claims[[c for c in claims.columns if c.startswith("seed ")]].nunique(axis=1) > 1).sum())


def gather_seeds(study: StudyConfig, rows: pd.DataFrame, paths: list[str]) -> tuple[dict[int, pd.DataFrame], list[str]]:
    """The evaluation rows of ``study`` and of each seed study that can be shown beside it,
    by training seed; and a line per seed study that cannot (not run, another scale).

    Args:
        rows: ``study``'s own rows (already gathered).
        paths: the seed studies' config files.
    """
    from .results import companion_problem, gather_rows

    by_seed = {study.training_seed: rows}
    problems = []
    for path in paths:
        other = load_config(path)
        seed = other.training_seed
        problem = companion_problem(study, other, path, f"the seed study with training seed {seed}")
        if problem is not None:
            problems.append(problem)
        elif seed not in by_seed:
            by_seed[seed] = gather_rows(other)[0]
    return by_seed, problems
