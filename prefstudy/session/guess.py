"""The guess the page reveals, and whether it may claim it.

The robot's guess is the exact posterior's MAP by the rule stage 06 scores
(:func:`prefstudy.data.posterior.session_map`). A flat posterior (a participant whose answers
do not single out one preference) still has a MAP, often "I don't mind" on every question; the
reveal presents it as a guess only when the posterior gives it at least :data:`DOUBT_BELOW`,
and otherwise says it could not tell, with the most probable preferences and their chances.
The threshold and the page's default assumed β were chosen on the table of
:func:`prefstudy.session.assumed_beta.assumed_beta_table` (docs/study_with_people.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.posterior import posterior_from_log, session_map

# The guess is claimed only when the posterior gives it at least this. Under the page's default
# assumed β (0.5) the assumed-β table of docs/study_with_people.md then has every claimed guess of a
# β = 10 user right, 82% of a β = 1 user's, and a random clicker told "I could not tell" 2 times in 3.
DOUBT_BELOW = 0.5
ALTERNATIVES = 3  # the most probable preferences a doubtful reveal lists


@dataclass(frozen=True)
class RevealGuess:
    """What the reveal shows and the session records.

    Attributes:
        preference: the MAP (:func:`~prefstudy.data.posterior.session_map`), shown and recorded either way.
        probability: the posterior's probability of it, in [0, 1].
        doubtful: ``probability < threshold``: the reveal says it could not tell.
        alternatives: the :data:`ALTERNATIVES` most probable preferences as (id, probability),
            the MAP first, then by probability (ties by id).
    """

    preference: int
    probability: float
    doubtful: bool
    alternatives: tuple[tuple[int, float], ...]


def reveal_guess(log_posterior: np.ndarray, key: str, threshold: float = DOUBT_BELOW, top: int = ALTERNATIVES) -> RevealGuess:
    """The reveal of a session's posterior.

    Args:
        log_posterior: shape (|P|,), log P(V | answers) + const.
        key: the session id (it breaks the MAP's ties, as stage 06 does).
        threshold: the least probability the MAP needs to be claimed.
        top: how many preferences :attr:`RevealGuess.alternatives` lists.
    """
    post = posterior_from_log(np.asarray(log_posterior, dtype=np.float64))
    best = session_map(log_posterior, key)
    others = [int(p) for p in np.lexsort((np.arange(len(post)), -post)) if p != best]
    chosen = [best, *others[: max(top - 1, 0)]]
    return RevealGuess(best, float(post[best]), bool(post[best] < threshold), tuple((p, float(post[p])) for p in chosen))


def chance_words(probability: float) -> str:
    """A probability as a participant reads it: ``"about 2 in 10 (24%)"``, ``"about 1 in 14 (7%)"``,
    ``"less than 1 in 100"``."""
    if probability < 0.01:
        return "less than 1 in 100"
    if probability > 0.99:
        return "almost certain (over 99%)"
    if probability >= 0.095:
        return f"about {round(probability * 10)} in 10 ({probability:.0%})"
    return f"about 1 in {round(1 / probability)} ({probability:.0%})"
