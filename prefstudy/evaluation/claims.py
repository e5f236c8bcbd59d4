"""The paper's Section V findings, encoded as data and checked against our table.

Each claim compares two cells of Table I (model, beta_eval, metric) with a relation:

* ``>`` / ``<``: holds when the intervals are disjoint in that direction, does not hold when
  they are disjoint the other way, else inconclusive (the 95% intervals overlap);
* ``>=`` ("similar or better"): holds unless the left cell is clearly worse;
* ``~`` ("similar"): holds when the intervals overlap, else does not hold.

Each claim is also checked against the paper's own Table I (:func:`paper_support`): does the
paper's table, read to its printed two decimals, support its text? Where it does not, our
verdict is about a claim the paper's numbers do not make either.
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


PAPER_TOLERANCE = 0.02  # two units of the paper's last printed digit: "similar" within it, "better" beyond it


def paper_verdict(relation: str, left: float, right: float, tolerance: float = PAPER_TOLERANCE) -> str:
    """``supports`` or ``does not support``: a claim read on the paper's point values (no
    intervals): ``>``/``<`` need the stated order, ``>=`` the left no more than ``tolerance``
    worse, ``~`` the two within ``tolerance``."""
    if relation == ">":
        ok = left > right
    elif relation == "<":
        ok = left < right
    elif relation == ">=":
        ok = left >= right - tolerance
    elif relation == "~":
        ok = abs(left - right) <= tolerance
    else:
        raise ValueError(f"unknown relation {relation!r}")
    return "supports" if ok else "does not support"


def paper_support(claims: list[Claim], paper: pd.DataFrame) -> list[tuple[str, str]]:
    """For each claim, the paper's two numbers and whether its own table supports the claim.

    Args:
        paper: :func:`prefstudy.evaluation.paper.paper_table1` (metric, beta_eval, model, paper).
    """
    values = paper.set_index(["model", "beta_eval", "metric"]).paper
    out = []
    for claim in claims:
        left, right = (values.get((c.model, c.beta_eval, c.metric)) for c in (claim.left, claim.right))
        if left is None or right is None:
            out.append(("", "—"))
        else:
            out.append((f"{left:.2f} vs {right:.2f}", paper_verdict(claim.relation, float(left), float(right))))
    return out


def evaluate_claims(rows: pd.DataFrame, claims: list[Claim], paper: pd.DataFrame | None = None) -> pd.DataFrame:
    """Our numbers for each claim, and whether it holds. Claims whose cells we lack are
    reported as ``not evaluated``. With ``paper`` (its Table I), also the paper's numbers and
    whether its own table supports the claim (:func:`paper_support`)."""
    index = rows.dropna(subset=["estimate"]).set_index(["model", "beta_eval", "metric"])  # an empty cell: not trained
    support = paper_support(claims, paper) if paper is not None else [None] * len(claims)
    out = []
    for claim, backed in zip(claims, support):
        cells = []
        for cell in (claim.left, claim.right):
            key = (cell.model, cell.beta_eval, cell.metric)
            cells.append(tuple(float(index.loc[key, k]) for k in ("estimate", "low", "high")) if key in index.index else None)
        result = verdict(claim.relation, cells[0], cells[1]) if all(cells) else "not evaluated"
        numbers = " vs ".join(f"{c[0]:.3f} [{c[1]:.3f}, {c[2]:.3f}]" for c in cells) if all(cells) else ""
        out.append({"RQ": claim.rq, "claim": claim.statement, "comparison": f"{claim.left} {claim.relation} {claim.right}",
                    "our numbers": numbers, "verdict": result,
                    **({"paper's numbers": backed[0], "paper's own table": backed[1]} if backed is not None else {})})
    return pd.DataFrame(out)


def claims_markdown(claims: pd.DataFrame) -> str:
    """The claims grouped by research question, whole: first the count of each verdict per RQ,
    then per RQ one row per claim — its statement, the two cells compared with our estimates
    and 95% intervals, and the verdict."""
    verdicts = ["holds", "does not hold", "inconclusive", "not evaluated"]
    counts = claims.groupby("RQ").verdict.value_counts().unstack(fill_value=0).reindex(columns=verdicts, fill_value=0)
    lines = ["| RQ | " + " | ".join(verdicts) + " |", "|---|" + "---|" * len(verdicts)]
    lines += [f"| {rq} | " + " | ".join(str(int(row[v])) for v in verdicts) + " |" for rq, row in counts.iterrows()]
    with_paper = "paper's own table" in claims
    if with_paper:
        unsupported = claims[claims["paper's own table"] == "does not support"]
        lines += ["", f"**The paper's own table does not support {len(unsupported)} of its {len(claims)} claims** "
                  f"(read to its two decimals; \"similar\" within {PAPER_TOLERANCE}, \"similar or better\" no more "
                  f"than {PAPER_TOLERANCE} worse): those rows are marked ⚠."]
    for rq, part in claims.groupby("RQ", sort=True):
        head = "| claim | cells compared | our numbers | verdict |" + (" paper's numbers |" if with_paper else "")
        lines += ["", f"**{rq}**", "", head, "|---|---|---|---|" + ("---|" if with_paper else "")]
        for c in part.to_dict("records"):
            row = f"| {c['claim']} | {c['comparison']} | {c['our numbers'] or '—'} | **{c['verdict']}** |"
            if with_paper:
                mark = " ⚠ the paper's table does not support it" if c["paper's own table"] == "does not support" else ""
                row += " " + (c["paper's numbers"] or "—") + mark + " |"
            lines.append(row)
    return "\n".join(lines) + "\n"
