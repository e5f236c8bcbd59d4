"""The paper's Section V findings, encoded as data and checked against our table.

Each claim compares two cells of Table I (model, beta_eval, metric) with a relation:

* ``>`` / ``<``: holds when the intervals are disjoint in that direction, does not hold when
  they are disjoint the other way, else inconclusive (the 95% intervals overlap);
* ``>=`` ("similar or better"): holds unless the left cell is clearly worse;
* ``~`` ("similar"): holds when the intervals overlap, else does not hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

NOISY = ("10", "1", "0.5")
ALL = ("none", *NOISY)


@dataclass(frozen=True)
class Cell:
    model: str
    beta_eval: str
    metric: str = "TPR"

    def __str__(self) -> str:
        return f"{self.model} @ β_eval={self.beta_eval} ({self.metric})"


@dataclass(frozen=True)
class Claim:
    rq: str
    statement: str
    left: Cell
    relation: str
    right: Cell


def paper_claims() -> list[Claim]:
    """Every comparison Section V states, one claim per pair of cells."""
    claims: list[Claim] = []
    for sup in ("single", "distribution"):
        claims.append(Claim("RQ1", "trained and evaluated without noise, the model under-performs PR",
                            Cell(f"{sup}_none", "none"), "<", Cell("PR", "none")))
    for sup in ("single", "distribution", "noisy_distribution"):
        for b in NOISY:
            claims.append(Claim("RQ1", "trained and evaluated at the same noise, the model is similar to or better than PR",
                                Cell(f"{sup}_{b}", b), ">=", Cell("PR", b)))
    for sup in ("single", "distribution"):
        for b in NOISY:
            claims.append(Claim("RQ2", "a model trained without noise does better without noise than with it",
                                Cell(f"{sup}_none", "none"), ">", Cell(f"{sup}_none", b)))
            claims.append(Claim("RQ2", "on noisy data, training with a little noise (β=10) beats training without",
                                Cell(f"{sup}_10", b), ">", Cell(f"{sup}_none", b)))
            for more in ("1", "0.5"):
                claims.append(Claim("RQ2", "more training noise (β=1, 0.5) does not improve on β=10",
                                    Cell(f"{sup}_10", b), ">=", Cell(f"{sup}_{more}", b)))
    for b in ALL:
        claims.append(Claim("RQ3", "without training noise, distribution supervision is similar to or better than single target",
                            Cell("distribution_none", b), ">=", Cell("single_none", b)))
        for train in ("10", "1"):
            claims.append(Claim("RQ3", "at intermediate training noise, the supervisions perform similarly",
                                Cell(f"distribution_{train}", b), "~", Cell(f"single_{train}", b)))
        claims.append(Claim("RQ3", "at high training noise (β=0.5), single target does slightly better",
                            Cell("single_0.5", b), ">", Cell("distribution_0.5", b)))
        claims.append(Claim("RQ3", "at β_train=10, the noisy distribution does worse than the noise-free one",
                            Cell("noisy_distribution_10", b), "<", Cell("distribution_10", b)))
        for train in ("1", "0.5"):
            claims.append(Claim("RQ3", "at β_train=1 and 0.5, the noisy distribution does better than the noise-free one",
                                Cell(f"noisy_distribution_{train}", b), ">", Cell(f"distribution_{train}", b)))
    return claims


def verdict(relation: str, left: tuple[float, float, float], right: tuple[float, float, float]) -> str:
    """``holds``, ``does not hold`` or ``inconclusive`` for (estimate, low, high) intervals."""
    _, left_low, left_high = left
    _, right_low, right_high = right
    above = left_low > right_high
    below = left_high < right_low
    if relation == "<":
        above, below = below, above
    if relation in (">", "<"):
        return "holds" if above else "does not hold" if below else "inconclusive"
    if relation == ">=":
        return "does not hold" if below else "holds"
    if relation == "~":
        return "does not hold" if above or below else "holds"
    raise ValueError(f"unknown relation {relation!r}")


def evaluate_claims(rows: pd.DataFrame, claims: list[Claim]) -> pd.DataFrame:
    """Our numbers for each claim, and whether it holds. Claims whose cells we lack are
    reported as ``not evaluated``."""
    index = rows.set_index(["model", "beta_eval", "metric"])
    out = []
    for claim in claims:
        cells = []
        for cell in (claim.left, claim.right):
            key = (cell.model, cell.beta_eval, cell.metric)
            cells.append(tuple(float(index.loc[key, k]) for k in ("estimate", "low", "high")) if key in index.index else None)
        result = verdict(claim.relation, cells[0], cells[1]) if all(cells) else "not evaluated"
        numbers = " vs ".join(f"{c[0]:.3f} [{c[1]:.3f}, {c[2]:.3f}]" for c in cells) if all(cells) else ""
        out.append({"RQ": claim.rq, "claim": claim.statement, "comparison": f"{claim.left} {claim.relation} {claim.right}",
                    "our numbers": numbers, "verdict": result})
    return pd.DataFrame(out)


def claims_markdown(claims: pd.DataFrame) -> str:
    """The claims grouped by research question, whole: first the count of each verdict per RQ,
    then per RQ one row per claim — its statement, the two cells compared with our estimates
    and 95% intervals, and the verdict."""
    verdicts = ["holds", "does not hold", "inconclusive", "not evaluated"]
    counts = claims.groupby("RQ").verdict.value_counts().unstack(fill_value=0).reindex(columns=verdicts, fill_value=0)
    lines = ["| RQ | " + " | ".join(verdicts) + " |", "|---|" + "---|" * len(verdicts)]
    lines += [f"| {rq} | " + " | ".join(str(int(row[v])) for v in verdicts) + " |" for rq, row in counts.iterrows()]
    for rq, part in claims.groupby("RQ", sort=True):
        lines += ["", f"**{rq}**", "", "| claim | cells compared | our numbers | verdict |", "|---|---|---|---|"]
        for c in part.to_dict("records"):
            lines.append(f"| {c['claim']} | {c['comparison']} | {c['our numbers'] or '—'} | **{c['verdict']}** |")
    return "\n".join(lines) + "\n"
