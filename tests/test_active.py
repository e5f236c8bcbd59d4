"""Active query selection: the strategies, the sessions and their metrics."""

import numpy as np
import pytest

from prefstudy.data.users import ChoiceModel
from prefstudy.evaluation.active import (
    STRATEGIES,
    QueryPool,
    run_sessions,
    run_sessions_naive,
    session_users,
    step_metrics,
)

CHOICE = ChoiceModel(0.1, 1.0)


def hand_pool():
    # trajectory 0 costs 0 for all three preferences; pair (0, 1): everyone prefers 0 (no
    # information); pair (0, 2): p0 prefers 0, p1 and p2 prefer 2; pair (0, 3): p0 prefers 0,
    # p1 prefers 3, p2 has no preference. Noise-free, information gain = H(answer):
    # 0, H(1/3, 2/3) = 0.64 and log 3 = 1.10 nats: the third pair.
    costs = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [1.0, -1.0, 0.0]])
    return QueryPool(np.array([[0, 1], [0, 2], [0, 3]]), np.zeros(3, np.int64), costs)


def test_information_gain_picks_the_pair_computed_by_hand():
    pool = hand_pool()
    clean = pool.likelihood(CHOICE, None)
    sessions = run_sessions(pool, np.array([0, 1, 2]), np.zeros(3, np.int64), "information_gain", 1, clean, clean, seed=0)
    assert sessions.asked[:, 0].tolist() == [2, 2, 2]
    # after that one answer, every user is identified
    assert sessions.map_pref[:, 0].tolist() == [0, 1, 2]


def random_pool(seed=0, trajectories=24, preferences=27, episodes=2):
    rng = np.random.default_rng(seed)
    costs = rng.uniform(-1, 1, size=(trajectories, preferences))  # continuous: no ties within tau... almost
    episode_of = np.repeat(np.arange(episodes), trajectories // episodes)
    pairs = np.array([(i, j) for i in range(trajectories) for j in range(i + 1, trajectories) if episode_of[i] == episode_of[j]])
    return QueryPool(pairs, episode_of[pairs[:, 0]], costs)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_noise_free_posterior_is_uniform_over_the_consistent_set_and_pairs_never_repeat(strategy):
    pool = random_pool()
    choice = ChoiceModel(0.0, 1.0)  # tau = 0: no ties
    clean_lik = pool.likelihood(choice, None)
    true, episode = session_users(np.arange(27), np.arange(2), 60, np.random.default_rng(1))
    sessions = run_sessions(pool, true, episode, strategy, 6, clean_lik, clean_lik, seed=3)
    answers = pool.clean_answers(0.0)
    for s in range(len(true)):
        assert len(set(sessions.asked[s].tolist())) == 6 and (pool.episode[sessions.asked[s]] == episode[s]).all()
        consistent = (answers[sessions.asked[s]] == answers[sessions.asked[s], true[s]][:, None]).all(axis=0)
        np.testing.assert_allclose(sessions.posterior[s], consistent / consistent.sum(), atol=1e-12)
    tpr = step_metrics(sessions, answers)["TPR"]
    assert tpr.shape == (60, 6) and step_metrics(sessions, answers)["AOR"].all()  # noise-free MAP is always consistent


def test_sessions_are_reproducible_from_the_seed_and_match_the_naive_loop():
    pool = random_pool(1)
    user = pool.likelihood(CHOICE, 1.0)
    true, episode = session_users(np.arange(27), np.arange(2), 40, np.random.default_rng(2))
    a = run_sessions(pool, true, episode, "information_gain", 5, user, user, seed=7)
    b = run_sessions(pool, true, episode, "information_gain", 5, user, user, seed=7)
    c = run_sessions(pool, true, episode, "information_gain", 5, user, user, seed=8)
    assert (a.asked == b.asked).all() and (a.answers == b.answers).all() and (a.map_pref == b.map_pref).all()
    assert (a.answers != c.answers).any()
    naive = run_sessions_naive(pool, true, episode, "information_gain", 5, user, user, seed=7)
    assert (naive == a.asked).all()


def test_a_learned_posterior_equal_to_the_exact_one_asks_and_scores_the_same():
    from prefstudy.evaluation.active import queries_to_match_random, study_curves

    pool = hand_pool()
    learned = {"none": pool.likelihood(CHOICE, None), "1": pool.likelihood(CHOICE, 1.0)}
    runs, curves = study_curves(pool, np.array([0, 1, 2]), CHOICE, (None, 1.0), 30, 2, seed=4, draws=20, learned=learned)
    exact = curves[curves.posterior == "exact"].drop(columns=["posterior", "low", "high"]).reset_index(drop=True)
    mine = curves[curves.posterior == "learned"]
    assert set(mine.strategy) == {"random", "information_gain", "disagreement"}
    same = exact[exact.strategy.isin(mine.strategy)].reset_index(drop=True)
    assert same.equals(mine.drop(columns=["posterior", "low", "high"]).reset_index(drop=True))
    assert np.array_equal(runs[("learned", "information_gain", "none", "none")].asked, runs[("exact", "information_gain", "none", "none")].asked)
    matched = queries_to_match_random(curves)
    assert set(matched.posterior) == {"exact", "learned"} and "volume_removal" in matched.columns


def test_an_uninformative_learned_posterior_never_reaches_random_on_the_exact_one():
    from prefstudy.evaluation.active import queries_to_match_random, study_curves

    pool = hand_pool()
    flat = np.full(pool.likelihood(CHOICE, None).shape, 1 / 3)  # answers say nothing about the preference
    _, curves = study_curves(pool, np.array([0, 1, 2]), CHOICE, (None,), 60, 2, seed=4, draws=20, learned={"none": flat})
    learned = curves[(curves.posterior == "learned") & (curves.metric == "TPR")]
    exact = curves[(curves.posterior == "exact") & (curves.metric == "TPR") & (curves.strategy == "information_gain")]
    assert learned.estimate.max() < 0.6 < exact.estimate.max()  # chance is 1/3; two noise-free queries identify all three
    assert np.allclose(learned.estimate, 1 / 3, atol=0.2)  # every strategy: a MAP drawn among ties, chance
    assert queries_to_match_random(curves).set_index("posterior").loc["exact", "information_gain"] == "1"
