"""The package's random streams, by name: every stochastic function of the chain draws from one.

A stream is a numpy generator seeded with ``SeedSequence([seed, *STREAMS[name], *keys])``: the
study's seed, the stream's key and the caller's own keys (a split, a β's index, a strategy's).
Each name has a key of its own, except where two draws must be the same numbers or where a key
is kept for the bytes it gives; :data:`SHARED` names those, with why (a test holds every other
pair of keys apart, neither equal nor one the start of the other).
"""

from __future__ import annotations

import numpy as np

STREAMS: dict[str, tuple[int, ...]] = {
    "preference_split": (3, 0),  # data.dataset: which preferences go to which split
    "pair_split": (3, 1),  # data.dataset: which trajectory pairs go to which split
    "query_sequences": (3, 2),  # data.dataset: each split's query sequences (key: the split)
    "answers": (3, 4),  # data.dataset: the simulated users' answers (keys: the split, the β's index)
    "calibration_examples": (3, 5),  # data.dataset: the examples kappa's calibration answers
    "example_split": (3, 6),  # data.dataset: the examples' order under split: examples
    "calibration_answers": (3, 6),  # data.calibration: the answers of kappa's calibration
    "bootstrap": (4,),  # measures.scoring: a predictor's sequence bootstrap (keys: from its name)
    "pr_ties": (5,),  # PR's draws among the consistent preferences (key: the β's index)
    "training_batches": (6, 0),  # learning.train: each epoch's permutation
    "validation_samples": (6, 1),  # learning.train: each evaluation's validation sample
    "active_sessions": (7,),  # evaluation.active: a strategy's sessions (key: the strategy's index)
    "active_learned_inputs": (7, 5),  # evaluation.active: the trained models' inputs of the active sessions
    "active_users": (7, 99),  # evaluation.active: the sessions' users
    "random_plans": (8,),  # evaluation.closed_loop: the random trajectory of each user (key: the β's index)
    "regret_bootstrap": (9,),  # evaluation.closed_loop: the regret's intervals (key: the β's index)
}

SHARED: dict[frozenset[str], str] = {
    frozenset({"example_split", "calibration_answers"}):
        "kept for the bytes of every study's kappa; the two draws are unrelated (one orders examples, one answers queries)",
    frozenset({"active_sessions", "active_learned_inputs"}):
        "a strategy's index (0-3) never reaches 5: active_sessions' keys stay below the learned inputs'",
    frozenset({"active_sessions", "active_users"}): "a strategy's index (0-3) never reaches 99",
}


def rng(seed: int, stream: str, *keys: int) -> np.random.Generator:
    """The generator of stream ``stream`` of study seed ``seed``, for the caller's ``keys``.

    Raises:
        KeyError: ``stream`` is not in :data:`STREAMS`.
    """
    return np.random.default_rng(np.random.SeedSequence([seed, *STREAMS[stream], *keys]))


def name_keys(name: str) -> tuple[int, ...]:
    """A name as stream keys: its length and the sum of its code points (two names of equal
    length and equal sum, anagrams among them, share a stream: kept for the bytes it gives)."""
    return (len(name), sum(map(ord, name)))
