"""Hand-computed PMFs, posterior, PR draws, TPR and AOR on a 3-example dataset."""

import numpy as np
import pytest

from prefstudy.data.baselines import perfectly_rational, uniform_chance
from prefstudy.data.posterior import exact_posterior, map_preference, marginals
from prefstudy.data.targets import answer_codes, consistent_mask, group_ids, pmf_targets
from prefstudy.data.users import A, B
from prefstudy.measures.metrics import accepted_output_rate, bootstrap_interval, head_accuracy, true_positive_rate

# three preferences over two heads of two values: p0 = (0, 0), p1 = (0, 1), p2 = (1, 0)
VALUES = np.array([[0, 0], [0, 1], [1, 0]])
HEADS = (2, 2)
# trajectory 0 is cheap for p0 and p1, trajectory 1 for p2
COSTS = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 0.0]])
SEQUENCES = np.array([[[0, 1]]])  # one sequence of one query (a=0, b=1)
EXAMPLE_SEQUENCE = np.array([0, 0, 0])
TRUE = np.array([0, 1, 2])
CHOICES = np.array([[A], [A], [B]])  # the noise-free answers of p0, p1, p2


def test_pmf_targets_by_hand():
    group, size = group_ids(SEQUENCES[EXAMPLE_SEQUENCE], CHOICES)
    assert group[0] == group[1] != group[2] and sorted(size.tolist()) == [1, 2]
    head0, head1 = pmf_targets(group, VALUES[TRUE], HEADS)
    assert head0.tolist() == [[1, 0], [1, 0], [0, 1]]
    assert head1.tolist() == [[0.5, 0.5], [0.5, 0.5], [1, 0]]


def test_noise_free_posterior_and_map_by_hand():
    post = exact_posterior(SEQUENCES, EXAMPLE_SEQUENCE, CHOICES, COSTS, None, 0.1)
    assert post.tolist() == [[0.5, 0.5, 0], [0.5, 0.5, 0], [0, 0, 1]]
    assert map_preference(post).tolist() == [0, 0, 2]
    head0, head1 = marginals(post, VALUES, HEADS)
    assert head0.tolist() == [[1, 0], [1, 0], [0, 1]] and head1.tolist() == [[0.5, 0.5], [0.5, 0.5], [1, 0]]
    # a choice no preference makes: uniform over all
    odd = exact_posterior(SEQUENCES, np.array([0]), np.array([[2]]), COSTS, None, 0.1)
    assert np.allclose(odd, 1 / 3)


def test_noisy_posterior_by_hand_and_its_noise_free_limit():
    # beta = 1, tau = 0: P(A | p0) = P(A | p1) = sigmoid(1), P(A | p2) = sigmoid(-1)
    post = exact_posterior(SEQUENCES, np.array([0]), np.array([[A]]), COSTS, 1.0, 0.0)
    s = 1 / (1 + np.exp(-1.0))
    assert post[0] == pytest.approx(np.array([s, s, 1 - s]) / (2 * s + 1 - s))
    sharp = exact_posterior(SEQUENCES, EXAMPLE_SEQUENCE, CHOICES, COSTS, 1e4, 0.1)
    assert np.allclose(sharp, exact_posterior(SEQUENCES, EXAMPLE_SEQUENCE, CHOICES, COSTS, None, 0.1))


def test_tpr_aor_and_pr_by_hand():
    codes = answer_codes(SEQUENCES, COSTS, 0.1)
    assert codes.tolist() == [[A, A, B]]
    predicted = np.array([0, 0, 2])  # the MAP above: example 1 (p1) is mistaken for p0
    assert true_positive_rate(predicted, TRUE) == pytest.approx(2 / 3)
    assert accepted_output_rate(predicted, TRUE, EXAMPLE_SEQUENCE, codes) == 1.0
    assert accepted_output_rate(np.array([2, 2, 0]), TRUE, EXAMPLE_SEQUENCE, codes) == 0.0
    assert head_accuracy(predicted, TRUE, VALUES).tolist() == [1.0, pytest.approx(2 / 3)]
    consistent = consistent_mask(codes, EXAMPLE_SEQUENCE, CHOICES)
    assert consistent.tolist() == [[True, True, False], [True, True, False], [False, False, True]]
    draws = np.stack([perfectly_rational(consistent, np.random.default_rng(s)) for s in range(200)])
    assert set(draws[:, 0]) == {0, 1} and set(draws[:, 2]) == {2}
    # its draws come from the generator it is given, not numpy's global state: recorded for seed 7
    np.random.seed(1)
    assert perfectly_rational(consistent, np.random.default_rng(7)).tolist() == [1, 1, 2]
    # no consistent preference: uniform over all
    none = perfectly_rational(np.zeros((3000, 3), bool), np.random.default_rng(0))
    assert np.allclose(np.bincount(none) / 3000, 1 / 3, atol=0.03)


def test_pr_aor_is_one_on_noise_free_data_and_tpr_never_exceeds_aor():
    rng = np.random.default_rng(0)
    costs = np.round(rng.uniform(-1, 1, (30, 27)) * 5) / 5
    queries = rng.integers(30, size=(200, 10, 2))
    sequence = np.repeat(np.arange(200), 27)
    true = np.tile(np.arange(27), 200)
    codes = answer_codes(queries, costs, 0.1)
    from prefstudy.data.users import noise_free_choices

    choices = noise_free_choices(costs[queries[sequence, :, 0], true[:, None]], costs[queries[sequence, :, 1], true[:, None]], 0.1)
    pr = perfectly_rational(consistent_mask(codes, sequence, choices), rng)
    assert accepted_output_rate(pr, true, sequence, codes) == 1.0
    for predicted in (pr, uniform_chance(len(true), 27, rng)):
        assert true_positive_rate(predicted, true) <= accepted_output_rate(predicted, true, sequence, codes)


def test_bootstrap_resamples_sequences():
    hits = np.array([1, 1, 1, 0, 0, 0], float)
    sequence = np.array([0, 0, 0, 1, 1, 1])
    estimate, low, high = bootstrap_interval(hits, sequence, np.random.default_rng(0), draws=500)
    assert estimate == 0.5 and low == 0.0 and high == 1.0  # two clusters: 0, 0.5 or 1
    same = bootstrap_interval(np.ones(50), np.arange(50), np.random.default_rng(0))
    assert same == (1.0, 1.0, 1.0)
