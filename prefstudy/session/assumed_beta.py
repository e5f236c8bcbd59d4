"""Which β the page should assume, with evidence: the project's simulated users (noisy-rational
at β ∈ {10, 1, 0.5}, and one who answers at random) answer the page's own questions, chosen by
the page's :class:`~prefstudy.session.chooser.QueryChooser` at each assumed β, and the page's
reveal (:func:`~prefstudy.session.guess.reveal_guess`) is scored against the user's true
preference. ``python -m prefstudy sessions assumed-beta --config configs/default.yaml`` writes the
table into docs/study_with_people.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..data.users import ChoiceModel, beta_label, choices_from_uniforms
from ..evaluation.active import QueryPool
from .chooser import QueryChooser
from .guess import DOUBT_BELOW, reveal_guess

USER_BETAS = (10.0, 1.0, 0.5)
ASSUMED_BETAS = (10.0, 1.0, 0.5)
RANDOM_USER = "random"  # a user who clicks each of the three answers with probability 1/3


@dataclass(frozen=True)
class SimulatedReveal:
    """One simulated session's end: its user's true preference and the page's reveal of it."""

    user: str
    assumed: str
    true: int
    revealed: int
    probability: float
    doubtful: bool


def simulate_reveals(candidates: QueryPool, choice: ChoiceModel, episode: int, queries: int, assumed_beta: float | None,
                     user: float | str, sessions: int, rng: np.random.Generator, strategy: str = "information_gain",
                     threshold: float = DOUBT_BELOW) -> list[SimulatedReveal]:
    """``sessions`` simulated users answering ``queries`` questions of ``episode`` as the page asks
    them under ``assumed_beta``; each one's reveal.

    Args:
        candidates: the study's test pairs. choice: the users' choice model.
        user: the users' β, or :data:`RANDOM_USER`. rng: draws the true preferences, the answers
            (and the ``random`` strategy's pairs).
    """
    chooser = QueryChooser(candidates, choice, assumed_beta, strategy, episode, queries)
    costs, size = candidates.costs, candidates.costs.shape[1]
    out = []
    for k in range(sessions):
        true, asked, codes = int(rng.integers(size)), [], np.zeros(0, dtype=np.int64)
        for _ in range(queries):
            index = chooser.next(asked, codes, rng)
            a, b = chooser.pairs[index]
            probs = np.full(3, 1 / 3) if user == RANDOM_USER else choice.probabilities(costs[a, true], costs[b, true], float(user))
            asked.append(index)
            codes = np.append(codes, int(choices_from_uniforms(probs, rng.random())))
        guess = reveal_guess(chooser.log_posterior(asked, codes), f"simulated-{k}", threshold)
        out.append(SimulatedReveal(_label(user), beta_label(assumed_beta), true, guess.preference, guess.probability, guess.doubtful))
    return out


def _label(user: float | str) -> str:
    return RANDOM_USER if user == RANDOM_USER else beta_label(float(user))


def assumed_beta_table(candidates: QueryPool, choice: ChoiceModel, episode: int, queries: int, sessions: int,
                       rng: np.random.Generator, users=(*USER_BETAS, RANDOM_USER), assumed=ASSUMED_BETAS,
                       threshold: float = DOUBT_BELOW) -> pd.DataFrame:
    """For every (user, assumed β): how often the page's guess is right, how often the reveal
    says it could not tell, and how often a guess it claims is right.

    Returns:
        One row per (user, assumed β), columns ``user β``, ``assumed β``, ``sessions``,
        ``guess right (%)``, ``doubtful (%)``, ``claimed guesses right (%)``, ``claimed and wrong (%)``
        (of all sessions), ``median P(guess)``.
    """
    rows = []
    for user in users:
        for beta in assumed:
            found = simulate_reveals(candidates, choice, episode, queries, beta, user, sessions, rng, threshold=threshold)
            right = np.array([r.revealed == r.true for r in found])
            doubtful = np.array([r.doubtful for r in found])
            claimed = ~doubtful
            rows.append({"user β": _label(user), "assumed β": beta_label(beta), "sessions": len(found),
                         "guess right (%)": 100 * right.mean(), "doubtful (%)": 100 * doubtful.mean(),
                         "claimed guesses right (%)": 100 * right[claimed].mean() if claimed.any() else float("nan"),
                         "claimed and wrong (%)": 100 * (claimed & ~right).mean(),
                         "median P(guess)": float(np.median([r.probability for r in found]))})
    return pd.DataFrame(rows)


def table_markdown(table: pd.DataFrame) -> str:
    """The table as a markdown table (percentages to whole numbers, P(guess) to 2 decimals)."""
    columns = list(table.columns)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for _, row in table.iterrows():
        cells = [f"{v:.2f}" if c == "median P(guess)" else ("–" if isinstance(v, float) and np.isnan(v) else f"{v:.0f}")
                 if isinstance(v, (float, np.floating)) else str(v) for c, v in row.items()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def assumed_beta_block(config: str, episode: int, sessions: int, seed: int) -> str:
    """The table for the study of ``config`` (its stages 02 and 03 must have run), as the docs
    show it: the command that made it, then the table (:func:`assumed_beta_table`, threshold
    :data:`~prefstudy.session.guess.DOUBT_BELOW`, the users' generator seeded by ``seed``)."""
    from ..core.artifacts import stage_dir
    from ..data.dataset import load_choice_model
    from .material import page_inputs

    study, _, candidates = page_inputs(config)
    choice = load_choice_model(stage_dir(study.name, "03_simulated_users"))
    table = assumed_beta_table(candidates, choice, episode, study.dataset.queries, sessions, np.random.default_rng(seed))
    return (f"`python -m prefstudy sessions assumed-beta --config {config} --episode {episode} --sessions {sessions} "
            f"--seed {seed}` (episode {episode}'s {int((candidates.episode == episode).sum())} test pairs, "
            f"{study.dataset.queries} questions, a guess claimed from P ≥ {DOUBT_BELOW:g}):\n\n{table_markdown(table)}")


BEGIN = "<!-- assumed-beta table: written by `python -m prefstudy sessions assumed-beta`; do not edit -->"
END = "<!-- end of the assumed-beta table -->"


def with_table(document: str, block: str) -> str:
    """``document`` with the text between :data:`BEGIN` and :data:`END` replaced by ``block``.

    Raises:
        ValueError: when the document lacks either marker (it says which).
    """
    if BEGIN not in document or END not in document:
        raise ValueError(f"the document has no {'BEGIN' if BEGIN not in document else 'END'} marker of the assumed-beta table")
    head, rest = document.split(BEGIN, 1)
    return f"{head}{BEGIN}\n{block}\n{END}{rest.split(END, 1)[1]}"
