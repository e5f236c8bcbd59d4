"""Notebook 07's findings in words, with their numbers (markdown): what the exact posterior's
strategies did (:func:`active_findings`) and what the learned posterior did, on the users the
chain simulates and on the robustness study's (:func:`learned_posterior_findings`).

Every function reads the frames that notebook 07 computes and writes (``curves.csv``,
``queries_needed.csv``, ``learned.csv``, ``queries_to_match_random.csv``); β labels are the
frames' own, in the order in which the frames give them (the config's ``users.betas``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .active import LEARNED_STRATEGIES
from .table import beta_md


def _words(strategy: str) -> str:
    return strategy.replace("_", " ")


def _matched_betas(keys) -> list[str]:
    """The users' β of every (…, beta, assumed) key whose robot assumes the users' β, in order."""
    return list(dict.fromkeys(k[-2] for k in keys if k[-2] == k[-1]))


def _strategy_lines(tpr: pd.Series, strategies: list[str], queries: int) -> list[str]:
    lines = []
    for beta in _matched_betas(tpr.index):
        by = {s: float(tpr[(s, beta, beta)]) for s in strategies if (s, beta, beta) in tpr.index}
        best = max(by, key=by.get)
        lines.append(f"- **Users at β = {beta_md(beta)}:** after {queries} queries the MAP's TPR is "
                     + ", ".join(f"{_words(s)} {v:.3f}" for s, v in by.items())
                     + f"; the best is {_words(best)} ({by[best] - by.get('random', by[best]):+.3f} against random).")
    return lines


def _queries_needed_lines(needed: pd.DataFrame, queries: int) -> list[str]:
    clean = needed[(needed["β (users)"] == "none") & (needed["β (assumed)"] == "none")]
    if not len(clean):
        return []
    target = float(clean["target TPR"].iloc[0])
    counts = ", ".join(f"{_words(s)} {n}" for s, n in clean[["strategy", "queries needed"]].itertuples(index=False, name=None))
    return [f"- **Queries needed** to reach {target:.3f} (90% of random's TPR after {queries}, noise-free users): {counts}."]


def _identical_curves_lines(curves: pd.DataFrame, strategies: list[str]) -> list[str]:
    lines = []
    for i, a in enumerate(strategies):
        for b in strategies[i + 1:]:
            left = curves[(curves.strategy == a) & (curves.metric == "TPR")].estimate.to_numpy()
            right = curves[(curves.strategy == b) & (curves.metric == "TPR")].estimate.to_numpy()
            if len(left) == len(right) and len(left) and float(np.abs(left - right).max()) < 1e-9:
                lines.append(f"- **{_words(a)} and {_words(b)} give identical curves** in every case: they "
                             "asked the same queries (both are maximised by the pair whose predicted answer is most uncertain, "
                             "here always the same pair). Their lines coincide in the figure.")
    return lines


def _misspecified_lines(tpr: pd.Series, strategies: list[str]) -> list[str]:
    lines = []
    for beta, assumed in dict.fromkeys((k[1], k[2]) for k in tpr.index if k[1] != k[2]):
        changes = {s: (float(tpr[(s, beta, beta)]), float(tpr[(s, beta, assumed)])) for s in strategies
                   if (s, beta, beta) in tpr.index and (s, beta, assumed) in tpr.index}
        if not changes:
            continue
        text = ", ".join(f"{_words(s)} {wrong:.3f} (right β: {right:.3f})" for s, (right, wrong) in changes.items())
        lines.append(f"- **Misspecified: users at β = {beta_md(beta)}, the robot assuming β = {beta_md(assumed)}:** {text}.")
        gains = {s: wrong - right for s, (right, wrong) in changes.items()}
        s = max(gains, key=gains.get)
        if gains[s] > 0.05:
            lines.append(f"  *Surprising:* assuming the wrong β = {beta_md(assumed)} lifts {_words(s)} from "
                         f"{changes[s][0]:.3f} to {changes[s][1]:.3f}.")
    return lines


def _learned_model_lines(learned: pd.DataFrame) -> list[str]:
    if not len(learned):
        return []
    lines = []
    last = learned[learned.queries == learned.groupby("model").queries.transform("max")]
    for model, part in last.groupby("model", sort=False):
        table = part.pivot_table(index="strategy", columns="beta", values="TPR")
        if "random" not in table.index:
            continue
        shifts = (table.drop(index="random") - table.loc["random"]).stack()
        lines.append(f"- **{model} on active queries:** its TPR changes by {shifts.min():+.3f} to {shifts.max():+.3f} "
                     "against random queries (over strategies and β), the effect of asking it queries unlike its "
                     "training data.")
    return lines


def active_findings(curves: pd.DataFrame, needed: pd.DataFrame, learned: pd.DataFrame, queries: int) -> str:
    """What notebook 07 found on the exact posterior, from
    :func:`~prefstudy.evaluation.active.study_curves`' curves,
    :func:`~prefstudy.evaluation.active.queries_needed` and
    :func:`~prefstudy.evaluation.active.learned_curves` (the trained models asked the active queries)."""
    curves = curves[curves.posterior == "exact"]
    tpr = curves[(curves.metric == "TPR") & (curves.queries == queries)].set_index(["strategy", "beta", "assumed"]).estimate
    strategies = list(dict.fromkeys(k[0] for k in tpr.index))
    return "\n".join([*_strategy_lines(tpr, strategies, queries), *_queries_needed_lines(needed, queries),
                      *_identical_curves_lines(curves, strategies), *_misspecified_lines(tpr, strategies),
                      *_learned_model_lines(learned)])


def _final_tpr(curves: pd.DataFrame, last: int) -> pd.Series:
    part = curves[(curves.metric == "TPR") & (curves.queries == last)]
    return part.set_index(["posterior", "strategy", "beta", "assumed"]).estimate


def _needed_words(matched: pd.DataFrame, posterior: str, beta: str, last: int, strategy: str = "information_gain") -> str | None:
    row = matched[(matched.posterior == posterior) & (matched["β (users)"] == beta) & (matched["β (assumed)"] == beta)]
    if row.empty or strategy not in row.columns:
        return None
    value = str(row[strategy].iloc[0])
    return f"after {value} queries" if value.isdigit() else f"not within {last} queries"


def _learned_lines(tpr: pd.Series, matched: pd.DataFrame, last: int, strategies: tuple[str, ...]) -> list[str]:
    lines = []
    for beta in _matched_betas(k for k in tpr.index if k[:2] == ("learned", "random")):
        learned = {s: float(tpr[("learned", s, beta, beta)]) for s in strategies if ("learned", s, beta, beta) in tpr.index}
        if "information_gain" not in learned:
            continue
        text = (f"- **Users at β = {beta_md(beta)}, learned posterior:** information gain reaches random's {last}-query "
                f"TPR ({learned['random']:.3f}) {_needed_words(matched, 'learned', beta, last)}, and {learned['information_gain']:.3f} "
                f"after {last}")
        if ("exact", "information_gain", beta, beta) in tpr.index:
            text += f" (on the exact posterior: {float(tpr[('exact', 'information_gain', beta, beta)]):.3f})"
        if "disagreement" in learned:
            text += f"; disagreement {learned['disagreement']:.3f}"
        lines.append(text + ".")
    return lines


ROBUST_WORDS = {"exact": "the exact posterior (the three-outcome model, now misspecified)",
                "learned": "the learned posterior (the robustness study's compositional model, trained on Boltzmann users)"}


def _robust_lines(tpr: pd.Series, robust: pd.DataFrame, robust_matched: pd.DataFrame | None, last: int) -> list[str]:
    other, lines = _final_tpr(robust, last), []
    for beta in _matched_betas(k for k in other.index if k[:2] == ("exact", "information_gain")):
        parts = {p: (float(tpr[key]), float(other[key])) for p in ("exact", "learned")
                 if (key := (p, "information_gain", beta, beta)) in tpr.index and key in other.index}
        if not parts:
            continue
        reached = {p: _needed_words(robust_matched, p, beta, last) if robust_matched is not None else None for p in parts}
        text = "; ".join(f"{ROBUST_WORDS[p]} {own:.3f} → {boltz:.3f}" + (f", reaching random's TPR {reached[p]}" if reached[p] else "")
                         for p, (own, boltz) in parts.items())
        verdict = ""
        if len(parts) == 2:
            drops = {p: own - boltz for p, (own, boltz) in parts.items()}
            worse = max(drops, key=drops.get)
            verdict = (f" The {worse} posterior loses more ({drops[worse]:+.3f} against {min(drops.values()):+.3f} TPR)."
                       if drops[worse] - min(drops.values()) > 0.01 else " Both change alike (within 0.01).")
        lines.append(f"- **Two-option Boltzmann users at β = {beta_md(beta)}** (information gain, TPR after {last}, "
                     f"three-outcome users → Boltzmann users): {text}.{verdict}")
    return lines


def learned_posterior_findings(curves: pd.DataFrame, matched: pd.DataFrame, robust: pd.DataFrame | None = None,
                               robust_matched: pd.DataFrame | None = None) -> str:
    """What the learned posterior did in notebook 07.

    Args:
        curves: :func:`~prefstudy.evaluation.active.study_curves` with a learned posterior;
            matched: its :func:`~prefstudy.evaluation.active.queries_to_match_random`.
        robust, robust_matched: the same on users of another choice model (the robustness study's).
    """
    if curves.empty or not (curves.posterior == "learned").any():
        return "- **The learned posterior:** no compositional model is trained in this run, so it chose no query."
    last = int(curves.queries.max())
    tpr = _final_tpr(curves, last)
    lines = _learned_lines(tpr, matched, last, LEARNED_STRATEGIES)
    if robust is not None and not robust.empty:
        lines += _robust_lines(tpr, robust, robust_matched, last)
    return "\n".join(lines)


def learned_table(learned: pd.DataFrame) -> pd.DataFrame:
    """Notebook 07's learned-posterior table: TPR per (model by its Table I label, strategy,
    queries asked) and users' β, from :func:`~prefstudy.evaluation.active.learned_curves`' rows."""
    from .table import beta_columns, model_label

    labelled = learned.assign(model=learned.model.map(model_label))
    return beta_columns(labelled.pivot_table(index=["model", "strategy", "queries"], columns="beta", values="TPR"), "users' β")
