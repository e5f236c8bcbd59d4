"""PMF targets (paper Sec. III-C) and the consistency of preferences with query answers.

For example m, C_m is the set of examples of the same split whose query sequence — pairs
**and** choices — is identical to S_m; the target of head n is the empirical distribution of
v^n over C_m. Grouping sorts the (L x 3) integer rows of the examples (exact, vectorised).
"""

from __future__ import annotations

import numpy as np

from .users import noise_free_choices


def group_ids(queries: np.ndarray, choices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group examples whose sequences (pairs and choices) are identical.

    Args:
        queries: shape (M, L, 2), trajectory ids of each example's queries.
        choices: shape (M, L), the choices.

    Returns:
        ``group`` of shape (M,) (ids 0..G-1, in order of first sorted key) and ``size`` of
        shape (G,), the number of examples in each group.
    """
    m, length = choices.shape
    rows = np.concatenate([np.asarray(queries, dtype=np.int32).reshape(m, 2 * length),
                           np.asarray(choices, dtype=np.int32)], axis=1)
    rows = np.ascontiguousarray(rows)
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, group, size = np.unique(keys, return_inverse=True, return_counts=True)
    return group.astype(np.int64).ravel(), size


def pmf_targets(group: np.ndarray, value_indices: np.ndarray, head_sizes: tuple[int, ...]) -> list[np.ndarray]:
    """Per-head PMF targets: the distribution of v^n over each example's group.

    Args:
        group: shape (M,), group ids from :func:`group_ids`.
        value_indices: shape (M, N), the sub-preference values of each example's preference.
        head_sizes: (|P^1|, ..., |P^N|).

    Returns:
        N arrays, array n of shape (M, |P^n|), float32, rows summing to 1.
    """
    n_groups = int(group.max()) + 1 if len(group) else 0
    out = []
    for n, k in enumerate(head_sizes):
        counts = np.bincount(group * k + value_indices[:, n], minlength=n_groups * k).reshape(n_groups, k)
        table = counts / counts.sum(axis=1, keepdims=True)
        out.append(table[group].astype(np.float32))
    return out


def answer_codes(queries: np.ndarray, costs: np.ndarray, tau: float) -> np.ndarray:
    """Noise-free answers of every preference to every sequence, as base-3 codes.

    Args:
        queries: shape (n_seq, L, 2).
        costs: shape (T, |P|).

    Returns:
        Array of shape (n_seq, |P|), int64: code[s, p] = sum_q 3^q * choice of p on query q.
    """
    codes = np.zeros((len(queries), costs.shape[1]), dtype=np.int64)
    for q in range(queries.shape[1]):  # a loop over the L queries, vectorised over sequences
        choices = noise_free_choices(costs[queries[:, q, 0]], costs[queries[:, q, 1]], tau)
        codes += choices.astype(np.int64) * 3**q
    return codes


def choice_codes(choices: np.ndarray) -> np.ndarray:
    """Base-3 codes of choice rows. Shape (M, L) -> (M,)."""
    return (np.asarray(choices, dtype=np.int64) * 3 ** np.arange(choices.shape[1])).sum(axis=1)


def consistent_mask(codes: np.ndarray, example_sequence: np.ndarray, choices: np.ndarray) -> np.ndarray:
    """Which preferences answer each example's queries exactly as its choices say.

    Args:
        codes: shape (n_seq, |P|), from :func:`answer_codes`.
        example_sequence: shape (M,).
        choices: shape (M, L).

    Returns:
        Boolean array of shape (M, |P|).
    """
    return codes[example_sequence] == choice_codes(choices)[:, None]


def consistent_set_sizes(codes: np.ndarray) -> np.ndarray:
    """How many preferences give the same noise-free answers as each preference.

    Args:
        codes: shape (n_seq, |P|), from :func:`answer_codes`.

    Returns:
        Array of shape (n_seq, |P|): the size of the consistent set of each true preference
        (1: identifiable from the sequence).
    """
    return (codes[:, :, None] == codes[:, None, :]).sum(axis=2)


def distinct_pmf_examples(heads: list[np.ndarray], sizes: np.ndarray, count: int) -> np.ndarray:
    """The first ``count`` examples whose PMF target is not one-hot (|C_m| > 1) and differs
    from every earlier one's, for showing a few different targets.

    Args:
        heads: N arrays, array n of shape (M, |P^n|): each example's target per head.
        sizes: shape (M,), |C_m|.

    Returns:
        Shape (≤ count,): example indices, in order.
    """
    chosen: list[int] = []
    seen: set[bytes] = set()
    for m in np.flatnonzero(np.asarray(sizes) > 1):
        key = np.concatenate([np.round(np.asarray(h[m], dtype=np.float64), 6) for h in heads]).tobytes()
        if key not in seen:
            seen.add(key)
            chosen.append(int(m))
            if len(chosen) == count:
                break
    return np.array(chosen, dtype=np.int64)
