"""What a query session decides, apart from its file: which pair next, on which side, and the
posterior at the assumed β. :class:`~prefstudy.session.query.QuerySession` makes every decision
through these, and :mod:`prefstudy.session.assumed_beta` drives the same code with simulated users.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np

from ..core.errors import PrefstudyError
from ..data.posterior import entropy, posterior_from_log, sequence_log_posterior
from ..data.users import ChoiceModel
from ..evaluation.active import LEARNED_PREFIX, SESSION_STRATEGIES, QueryPool, best_available, scores


def left_is_a(session_id: str, total: int, query: int) -> bool:
    """Whether query ``query`` (1-based, of ``total``) shows A on the left. Within a session, A is
    on the left in half of the queries (one more when their number is odd), in an order shuffled
    by a generator seeded from the session id: counterbalanced within and across participants,
    and the same when a session resumes."""
    seed = int.from_bytes(hashlib.sha256(session_id.encode()).digest()[:8], "big")
    order = np.random.default_rng(seed).permutation(np.arange(total) < (total + 1) // 2)
    return bool(order[query - 1])


def example_pair(candidates: QueryPool, episode: int) -> tuple[int, int] | None:
    """The instructions' example: the last test pair of ``episode`` (None when it has none)."""
    ids = np.flatnonzero(candidates.episode == episode)
    return None if not len(ids) else (int(candidates.pairs[ids[-1]][0]), int(candidates.pairs[ids[-1]][1]))


class QueryChooser:
    """The test pairs of one episode and how the next one is chosen.

    Args:
        candidates: the test split's pairs (:func:`prefstudy.evaluation.active.test_query_pool`).
        choice: the choice model whose likelihood the posterior uses, at ``assumed_beta``.
        assumed_beta: the β the exact posterior assumes (None: noise-free).
        strategy: one of :data:`~prefstudy.evaluation.active.SESSION_STRATEGIES`.
        episode: the episode whose test pairs are asked.
        queries: how many are asked (a pair is never asked twice).
        learned: ``f(assumed beta) -> (Q, |P|, 3)``, the learned posterior's answer probabilities,
            for a ``learned_`` strategy (called only for one).
        where: what names the settings in an error (the session file, or notebook 09).

    Raises:
        PrefstudyError: one line naming ``where`` and the key when the settings cannot be served.
    """

    def __init__(self, candidates: QueryPool, choice: ChoiceModel, assumed_beta: float | None, strategy: str, episode: int,
                 queries: int, learned: Callable[[float | None], np.ndarray] | None = None, where: str = "notebook 09") -> None:
        if strategy not in SESSION_STRATEGIES:
            raise PrefstudyError(f"{where}: key 'strategy': {strategy!r}; use one of {', '.join(SESSION_STRATEGIES)}")
        if strategy.startswith(LEARNED_PREFIX) and learned is None:
            raise PrefstudyError(f"{where}: key 'strategy': {strategy!r} needs the learned posterior, "
                                 "and this study has none (notebook 07's learned_likelihood.npz)")
        self.pair_ids = np.flatnonzero(candidates.episode == episode)
        if not len(self.pair_ids):
            raise PrefstudyError(f"{where}: key 'episode': {episode} has no test pairs in this study")
        if len(self.pair_ids) < queries:
            raise PrefstudyError(f"{where}: key 'queries_total': episode {episode} has {len(self.pair_ids)} test pairs, "
                                 f"fewer than {queries} queries")
        self.strategy, self.pairs = strategy, candidates.pairs[self.pair_ids]  # (C, 2)
        self.likelihood = candidates.likelihood(choice, assumed_beta)[self.pair_ids]  # (C, |P|, 3)
        # what chooses the next query: the exact posterior's likelihood, or the learned one's
        self.selection = learned(assumed_beta)[self.pair_ids] if strategy.startswith(LEARNED_PREFIX) else self.likelihood
        self.selection_entropy = entropy(self.selection)  # (C, |P|), for information gain

    def log_posterior(self, asked: list[int], codes: np.ndarray) -> np.ndarray:
        """Shape (|P|,): log P(V | answers) + const at the assumed β, as stage 06 recomputes it."""
        return sequence_log_posterior(self.likelihood[asked], codes)

    def next(self, asked: list[int], codes: np.ndarray, rng: np.random.Generator) -> int:
        """The index (into :attr:`pairs`) of the next pair, given those ``asked`` and their answers
        ``codes``; ``rng`` draws the ``random`` strategy's pair."""
        available = np.ones(len(self.pairs), bool)
        available[asked] = False
        if self.strategy == "random":
            score = rng.random(len(self.pairs))
        else:
            post = posterior_from_log(sequence_log_posterior(self.selection[asked], codes))
            score = scores(self.strategy.removeprefix(LEARNED_PREFIX), post[None, :], self.selection, self.selection_entropy)[0]
        return best_available(score, available)

    def index_of(self, pair) -> int | None:
        """The index of test pair ``pair`` (A, B), or None when it is not one of this episode's."""
        hits = np.flatnonzero((self.pairs[:, 0] == pair[0]) & (self.pairs[:, 1] == pair[1]))
        return int(hits[0]) if len(hits) else None
