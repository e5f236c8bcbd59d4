"""Notebook 08's tables: regret per predictor in Table I's layout, and the summary nbval checks."""

from __future__ import annotations

import pandas as pd

from .table import beta_columns, beta_md, beta_order, estimate_table, estimates_html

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
    header = ["predictor", *(f"{m} β = {b}" for m, b in frame.columns)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join([str(name), *map(str, row)]) + " |" for name, row in frame.iterrows()]
    return "\n".join(lines) + "\n"


def regret_html(rows: pd.DataFrame) -> str:
    """The regret table for a notebook: one table per metric, a row per predictor."""
    return "".join(estimates_html(rows, metric, predictor_order(rows), "predictor")
                   for metric in ("regret", "normalised regret", "zero regret"))


def expected_versus_map(rows: pd.DataFrame, posterior: str = "Bayes-optimal") -> pd.DataFrame:
    """Mean regret of the MAP and expected-cost plans of one posterior at each beta_eval, and
    whether the expected-cost plan's is at most the MAP plan's."""
    regret_rows = rows[rows.metric == "regret"].set_index(["model", "beta_eval"]).estimate
    out = []
    for beta in dict.fromkeys(rows.beta_eval):
        mapped, expected = (float(regret_rows[(f"{posterior} ({kind} plan)", beta)]) for kind in ("MAP", "expected-cost"))
        out.append({"β_eval": beta_md(beta), "MAP plan": round(mapped, 4), "expected-cost plan": round(expected, 4),
                    "expected ≤ MAP": expected <= mapped})
    return pd.DataFrame(out).set_index("β_eval")


def checked_summary(rows: pd.DataFrame, agreement: pd.DataFrame, versus: pd.DataFrame) -> tuple[str, dict]:
    """What nbval checks in notebook 08: the mean regret of the references, PR and the exact
    posterior at every beta_eval (rounded, as text), and whether the expected-cost plan's
    regret is at most the MAP plan's, with SymK's agreement on the exact posterior's sample."""
    means = rows[rows.metric == "regret"].pivot_table(index="model", columns="beta_eval", values="estimate")
    checked = [p for p in predictor_order(rows) if p in REFERENCES or p.startswith(("PR", "Bayes-optimal"))]
    exact = agreement[agreement.posterior == "Bayes-optimal"]
    # the manifest keeps the machine labels ("none"); the tables show ∅
    summary = {"expected_le_map": dict(zip(dict.fromkeys(rows.beta_eval), versus["expected ≤ MAP"].astype(bool))),
               "symk_agreement_exact_posterior": round(float(exact.agree.mean()), 3)}
    return beta_columns(means.loc[checked]).round(2).to_string(), summary


def _against_ignoring(rows: pd.DataFrame, predictors: list[str]) -> str:
    """Each predictor against planning for the hard goal alone (ignoring the preference): the
    share of that regret it removes, and where its 95% interval says it does no better or worse."""
    part = rows[rows.metric == "normalised regret"].set_index(["model", "beta_eval"])
    betas = beta_order(b for m, b in part.index if m == "hard goal only")
    ignoring = {b: float(part.loc[("hard goal only", b), "estimate"]) for b in betas}
    betas = [b for b in betas if ignoring[b] > 0]  # a kitchen where the hard goal alone is optimal: nothing to remove
    if not betas:
        return "- **Against ignoring the preference:** planning for the hard goal alone has no regret here."
    sentences, little = [], []
    for p in predictors:
        cells = {b: part.loc[(p, b)] for b in betas if (p, b) in part.index}
        if not cells:
            continue
        removed = [1 - c.estimate / ignoring[b] for b, c in cells.items()]
        if max(removed) <= 0:
            sentence = f"{p} removes none of it"
        else:
            sentence = f"{p} removes " + (f"{min(removed):.0%}–{max(removed):.0%}" if min(removed) >= 0 else f"up to {max(removed):.0%}") + " of it"
        level = [beta_md(b) for b, c in cells.items() if c.low <= ignoring[b] <= c.high]
        worse = [beta_md(b) for b, c in cells.items() if c.low > ignoring[b]]
        if level:
            sentence += f", and is no better than ignoring the preference at β = {', '.join(level)}"
        if worse:
            sentence += f", {'and ' if not level else ''}worse than ignoring it at β = {', '.join(worse)}"
        sentences.append(sentence)
        if max(removed) < 0.5:
            little.append(p)
    text = (f"- **Against ignoring the preference** (planning for the hard goal alone, normalised regret "
            f"{ignoring[betas[0]]:.3f}): " + "; ".join(sentences) + ".")
    if little:
        text += (f" {' and '.join(little)} {'removes' if len(little) == 1 else 'remove'} less than half of it at every β: "
                 "predicting the preference that well changes too few of the robot's plans to matter to the user.")
    return text


def closed_loop_findings(rows: pd.DataFrame, agreement: pd.DataFrame, versus: pd.DataFrame) -> str:
    """What notebook 08 found, in words with its numbers (markdown): the best and worst
    predictors, MAP against expected-cost plans, and where SymK beat the pool."""
    normalised = rows[rows.metric == "normalised regret"].pivot_table(index="model", columns="beta_eval", values="estimate")
    zero = rows[rows.metric == "zero regret"].pivot_table(index="model", columns="beta_eval", values="estimate")
    predictors = [p for p in predictor_order(rows) if p not in REFERENCES]
    lines = []
    for beta in beta_order(normalised.columns):
        column = normalised.loc[predictors, beta]
        best, worst = column.idxmin(), column.idxmax()
        lines.append(f"- **Users at β = {beta_md(beta)}:** the lowest mean normalised regret is {best}'s ({column[best]:.3f}; "
                     f"{zero.loc[best, beta]:.0%} of users at zero regret), the highest {worst}'s ({column[worst]:.3f}). "
                     f"A random trajectory gives {normalised.loc['random trajectory', beta]:.3f}, the hard goal alone "
                     f"{normalised.loc['hard goal only', beta]:.3f}.")
    lines.append(_against_ignoring(rows, predictors))
    pays = versus[versus["expected ≤ MAP"]]
    lines.append(f"- **Planning with the whole posterior** (the exact one): the expected-cost plan's mean regret is at most "
                 f"the MAP plan's at {len(pays)} of {len(versus)} noise levels ("
                 + ", ".join(f"β = {b}: {r['expected-cost plan']:.3f} against {r['MAP plan']:.3f}" for b, r in versus.iterrows()) + ").")
    timed_out = int(agreement.get("timed out", pd.Series(dtype=bool)).fillna(False).astype(bool).sum())
    better = agreement[agreement["SymK objective"] < agreement["pool argmin objective"]]
    text = (f"- **SymK against the pool:** on {len(agreement) - timed_out} sampled expected-cost problems SymK's plan and "
            f"the pool's best agree on {agreement.agree.mean():.0%}; SymK's is never worse")
    if timed_out:
        text = (f"- **{timed_out} of {len(agreement)} sampled problems hit `planner.timeout_s`** on this machine: the "
                "pool's argmin stands in for them (the `timed out` column).\n") + text
    if len(better):
        cases = "; ".join(f"{r['problem']} ({r['posterior']}, β = {beta_md(r['beta_eval'])}): "
                          f"{r['SymK objective']} against {r['pool argmin objective']}" for _, r in better.iterrows())
        text += (f", and strictly better on {len(better)} ({cases}): there the pool holds no optimal plan, and planning "
                 "beyond the pool pays.")
    else:
        text += "; the pool held an optimal plan for every sampled problem."
    lines.append(text)
    return "\n".join(lines)
