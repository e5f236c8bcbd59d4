"""The exact posterior over preferences: the Bayes-optimal reference.

The preference space is small, so with a uniform prior over P::

    P(V | S)  proportional to  prod_q P(c_q | xi_a, xi_b, V, beta)

with the choice model of :mod:`prefstudy.data.users` as the likelihood, summed in log space. For
the noise-free user (beta = None) the posterior is uniform over the consistent preferences;
when none is consistent (noisy data read as noise-free), uniform over all of P.
"""

from __future__ import annotations

import numpy as np

from .targets import answer_codes, consistent_mask
from .users import ChoiceModel

CHUNK = 32_768  # examples per step: bounds memory at (CHUNK, L, |P|, 3) floats


def log_likelihoods(queries: np.ndarray, choices: np.ndarray, costs: np.ndarray, beta: float, choice: ChoiceModel) -> np.ndarray:
    """log P(S | V) for every example and preference.

    Args:
        queries: shape (M, L, 2). choices: shape (M, L). costs: shape (T, |P|).
        choice: the choice model (its tau, kappa and kind).

    Returns:
        Array of shape (M, |P|).
    """
    out = np.empty((len(choices), costs.shape[1]))
    for start in range(0, len(choices), CHUNK):
        q = np.asarray(queries[start : start + CHUNK])
        c = np.asarray(choices[start : start + CHUNK], dtype=np.int64)
        probs = choice.probabilities(costs[q[..., 0]], costs[q[..., 1]], beta)  # (m, L, P, 3)
        picked = np.take_along_axis(probs, c[:, :, None, None], axis=3)[..., 0]  # (m, L, P)
        out[start : start + CHUNK] = np.log(np.maximum(picked, 1e-300)).sum(axis=1)
    return out


def exact_posterior(
    sequence_queries: np.ndarray, example_sequence: np.ndarray, choices: np.ndarray, costs: np.ndarray, beta: float | None,
    choice: ChoiceModel | float,
) -> np.ndarray:
    """P(V | S) for every example.

    Args:
        sequence_queries: shape (n_seq, L, 2), the split's query sequences.
        example_sequence: shape (M,), each example's sequence.
        choices: shape (M, L).
        costs: shape (T, |P|).
        beta: the likelihood's rationality (``None``: noise-free).
        choice: the choice model; a bare float is tau of the three-outcome model with kappa = 1.

    Returns:
        Array of shape (M, |P|), rows summing to 1.
    """
    choice = choice if isinstance(choice, ChoiceModel) else ChoiceModel(tau=float(choice))
    if beta is None:
        mask = consistent_mask(answer_codes(sequence_queries, costs, choice.tau), example_sequence, choices).astype(np.float64)
        mask[mask.sum(axis=1) == 0] = 1.0
        return mask / mask.sum(axis=1, keepdims=True)
    log_post = log_likelihoods(sequence_queries[example_sequence], choices, costs, beta, choice)
    log_post -= log_post.max(axis=1, keepdims=True)
    post = np.exp(log_post)
    return post / post.sum(axis=1, keepdims=True)


def entropy(p: np.ndarray, axis: int = -1) -> np.ndarray:
    """Shannon entropy in nats along ``axis`` (0 log 0 = 0)."""
    return -(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)).sum(axis=axis)


def marginals(posterior: np.ndarray, value_indices: np.ndarray, head_sizes: tuple[int, ...]) -> list[np.ndarray]:
    """Per-head marginals of a posterior over preferences.

    Args:
        posterior: shape (M, |P|). value_indices: shape (|P|, N).

    Returns:
        N arrays, array n of shape (M, |P^n|).
    """
    out = []
    for n, k in enumerate(head_sizes):
        onehot = np.eye(k)[value_indices[:, n]]  # (|P|, k)
        out.append((posterior @ onehot).astype(np.float32))
    return out


def map_preference(posterior: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """The Bayes-optimal prediction: the most probable preference. Shape (M, |P|) -> (M,).

    Ties (common without noise: the whole consistent set is equally probable) go to the
    first preference, or, with ``rng``, to a uniformly random one of the tied — which keeps
    the prediction optimal in expectation whatever the order of the preference ids.
    """
    if rng is None:
        return np.argmax(posterior, axis=1)
    best = posterior >= posterior.max(axis=1, keepdims=True) * (1 - 1e-9)
    return np.argmax(best * rng.random(posterior.shape), axis=1)


MAP_TIE_TOLERANCE = 1e-9  # relative: posteriors this close to the best are tied


def posterior_from_log(log_posterior: np.ndarray) -> np.ndarray:
    """Log posteriors known up to a constant, normalised: shape (..., |P|) -> the same shape,
    each last-axis row summing to 1 (its maximum subtracted first, so that nothing overflows)."""
    post = np.exp(log_posterior - log_posterior.max(axis=-1, keepdims=True))
    return post / post.sum(axis=-1, keepdims=True)


def sequence_log_posterior(likelihood: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """log P(V | S) up to a constant for one query sequence, uniform prior.

    Args:
        likelihood: shape (L, |P|, 3), P(outcome | query, preference) of the queries asked, in order.
        codes: shape (L,), the answers (codes of :mod:`prefstudy.data.users`).

    Returns:
        Shape (|P|,).
    """
    picked = likelihood[np.arange(len(codes)), :, np.asarray(codes, dtype=np.int64)]  # (L, |P|)
    return np.log(np.maximum(picked, 1e-300)).sum(axis=0) if len(codes) else np.zeros(likelihood.shape[1])


def session_map(log_posterior: np.ndarray, key: str) -> int:
    """The one MAP rule of a session with a person, shared by the page (what it reveals) and
    stage 06 (what it scores): the most probable preference; preferences within
    :data:`MAP_TIE_TOLERANCE` (relative) of it are tied, and a tie goes to a uniformly random
    one of them, drawn from a generator seeded by ``key`` (the session id) alone. So the guess
    depends on that session's answers and id only, never on other sessions or their order.

    Args:
        log_posterior: shape (|P|,), from :func:`sequence_log_posterior`.
        key: the session id.
    """
    import hashlib

    post = np.exp(log_posterior - log_posterior.max())
    tied = np.flatnonzero(post >= 1.0 - MAP_TIE_TOLERANCE)
    if len(tied) == 1:
        return int(tied[0])
    seed = int.from_bytes(hashlib.sha256(f"map:{key}".encode()).digest()[:8], "big")
    return int(tied[np.random.default_rng(seed).integers(len(tied))])
