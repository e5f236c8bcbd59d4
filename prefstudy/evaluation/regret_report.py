"""Notebook 08's tables: regret per predictor in Table I's layout, and the summary nbval checks."""

from __future__ import annotations

import pandas as pd

from .table import estimate_table

REFERENCES = ("true preference", "hard goal only", "random trajectory")


def predictor_order(rows: pd.DataFrame) -> list[str]:
    """Predictors in reading order: references, then the baselines and models, MAP before expected cost."""
    names = list(dict.fromkeys(rows.model))
    return [n for n in REFERENCES if n in names] + [n for n in names if n not in REFERENCES]


def regret_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Table I's layout for behaviour: rows (metric, beta_eval), one column per predictor,
    cells "estimate [low, high]"."""
    return estimate_table(rows, ("regret", "normalised regret", "zero regret"), predictor_order(rows))


def table_markdown(table: pd.DataFrame) -> str:
    """A (metric, beta_eval) x predictor table as GitHub markdown, predictors as rows."""
    frame = table.T
    header = ["predictor", *(f"{m} β={'∅' if b == 'none' else b}" for m, b in frame.columns)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join([str(name), *map(str, row)]) + " |" for name, row in frame.iterrows()]
    return "\n".join(lines) + "\n"


def expected_versus_map(rows: pd.DataFrame, posterior: str = "Bayes-optimal") -> pd.DataFrame:
    """Mean regret of the MAP and expected-cost plans of one posterior at each beta_eval, and
    whether the expected-cost plan's is at most the MAP plan's."""
    regret_rows = rows[rows.metric == "regret"].set_index(["model", "beta_eval"]).estimate
    out = []
    for beta in dict.fromkeys(rows.beta_eval):
        mapped, expected = (float(regret_rows[(f"{posterior} ({kind} plan)", beta)]) for kind in ("MAP", "expected-cost"))
        out.append({"β_eval": beta, "MAP plan": round(mapped, 4), "expected-cost plan": round(expected, 4),
                    "expected ≤ MAP": expected <= mapped})
    return pd.DataFrame(out)


def checked_summary(rows: pd.DataFrame, agreement: pd.DataFrame, versus: pd.DataFrame) -> tuple[str, dict]:
    """What nbval checks in notebook 08: the mean regret of the references, PR and the exact
    posterior at every beta_eval (rounded, as text), and whether the expected-cost plan's
    regret is at most the MAP plan's, with SymK's agreement on the exact posterior's sample."""
    means = rows[rows.metric == "regret"].pivot_table(index="model", columns="beta_eval", values="estimate")
    checked = [p for p in predictor_order(rows) if p in REFERENCES or p.startswith(("PR", "Bayes-optimal"))]
    exact = agreement[agreement.posterior == "Bayes-optimal"]
    summary = {"expected_le_map": dict(zip(versus["β_eval"], versus["expected ≤ MAP"].astype(bool))),
               "symk_agreement_exact_posterior": round(float(exact.agree.mean()), 3)}
    return means.loc[checked, list(dict.fromkeys(rows.beta_eval))].round(2).to_string(), summary
