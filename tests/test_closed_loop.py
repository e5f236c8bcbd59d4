"""Notebook 08's closed loop (issue 14): plans from predictions, judged by the true preference."""

import numpy as np
import pytest

from prefstudy.core.config import load_config
from prefstudy.core.errors import PlanningError
from prefstudy.evaluation import closed_loop
from prefstudy.evaluation.closed_loop import (
    PlanBook,
    expected_cost_task,
    planner_objective,
    pool_argmin,
    regret,
    round_posterior,
)
from prefstudy.planning.compile import planning_task, study_episodes, weighted_soft_goals
from prefstudy.planning.planner import PlannerResult
from prefstudy.planning.pool import load_pool
from prefstudy.planning.preferences import preference_space
from tests.conftest import ROOT

SMOKE = load_config(ROOT / "configs/smoke.yaml")


@pytest.fixture
def smoke_pool(smoke_chain):
    tmp, _ = smoke_chain
    return tmp, load_pool(tmp / "data/smoke/02_trajectory_pool/trajectory_pool.json")


def test_the_true_preferences_plan_has_zero_regret_and_others_do_not(smoke_pool, tmp_path):
    tmp, pool = smoke_pool
    space = preference_space(SMOKE)
    book = PlanBook.from_pool(pool, space, SMOKE.planner.cost_scale)
    validators = closed_loop.episode_validators(pool, space, SMOKE)
    map_ids, base_ids = closed_loop.map_and_base_plans(book, pool, space, SMOKE, validators, tmp / "data/planner_cache",
                                                       tmp_path / "failed")
    true = np.arange(space.size)
    raw, normalised = regret(book, map_ids[:, true].T, true, len(pool.episodes))
    assert raw.shape == (space.size, len(pool.episodes)) and (raw == 0).all() and (normalised == 0).all()
    base, _ = regret(book, np.broadcast_to(base_ids, (space.size, len(pool.episodes))), true, len(pool.episodes))
    assert (base >= 0).all() and base.max() > 0  # the plan without preferences is wrong for someone
    wrong = map_ids[:, (true + 1) % space.size].T
    assert regret(book, wrong, true, len(pool.episodes))[0].max() > 0


def test_a_one_hot_posterior_compiles_to_exactly_the_map_problem(smoke_pool):
    _, pool = smoke_pool
    space = preference_space(SMOKE)
    book = PlanBook.from_pool(pool, space, SMOKE.planner.cost_scale)
    for e, episode in enumerate(pool.episodes):
        for p in range(space.size):
            counts = np.zeros(space.size, dtype=np.int64)
            counts[p] = 100
            expected = expected_cost_task(episode, space, counts, SMOKE.planner, "x")
            mapped = planning_task(episode, space, p, SMOKE.planner)
            assert (expected.domain, expected.problem) == (mapped.domain, mapped.problem), space.label(p)
            # the pool's argmin under the one-hot posterior scores as SymK's plan for p
            argmin = pool_argmin(book, counts[None, :], e, SMOKE)
            optimum = np.array([pool.optimal[e][p]])
            assert planner_objective(book, counts[None, :], argmin, SMOKE) == planner_objective(book, counts[None, :], optimum, SMOKE)


def test_integer_scaling_keeps_a_difference_below_the_map_compiles_precision(tiny_config):
    # one sub-preference, fruit_before_bowl (weights +1 bowl first, -1 fruit first; its indicator's
    # coefficient is 2): a posterior of 0.501 / 0.499 leaves an expected weight of 0.002, a soft
    # goal worth 0.004 preference units, below the one-preference compile's unit of 1/40
    space = preference_space(tiny_config)
    episode = study_episodes(tiny_config)[0]
    counts = np.array([501, 499], dtype=np.int64)
    units = tiny_config.planner.preference_weight * tiny_config.planner.cost_scale
    naive = weighted_soft_goals(episode, space, counts @ space.weights / counts.sum(), units)
    assert [g.weight for g in naive] == [0]  # rounding the expected weights loses the preference
    task = expected_cost_task(episode, space, counts, tiny_config.planner, "x")
    mapped = planning_task(episode, space, 0, tiny_config.planner)
    # exact: K * W * 0.004 = 1000 * 40 * 0.004 = 160 units against K = 1000 per path unit; / gcd 40
    assert sum("(increase (total-cost) 4)" in line for line in task.domain.splitlines()) == 1  # the forgo action
    nav = [int(line.split()[-1].rstrip(")")) for line in task.problem.splitlines() if "(nav-cost" in line]
    nav_map = [int(line.split()[-1].rstrip(")")) for line in mapped.problem.splitlines() if "(nav-cost" in line]
    assert nav == [25 * n for n in nav_map]
    # the same objective on a hand-built book: two plans of equal path, true costs +-1 under the two preferences
    book = PlanBook([None, None], np.array([0, 0]), np.array([[1.0, -1.0], [-1.0, 1.0]]), np.array([10, 10]), 2, 2)
    assert pool_argmin(book, counts[None, :], 0, tiny_config).tolist() == [1]  # 0.501 * -1 + 0.499 * 1 < 0
    assert pool_argmin(book, counts[None, ::-1].copy(), 0, tiny_config).tolist() == [0]


def test_rounded_posteriors_sum_to_the_resolution():
    posterior = np.random.default_rng(0).dirichlet(np.ones(27), size=200)
    counts = round_posterior(posterior, 100)
    assert (counts.sum(axis=1) == 100).all() and (np.abs(counts / 100 - posterior) < 0.01 + 1e-12).all()
    one_hot = np.eye(27)[[3, 5]]
    assert (round_posterior(one_hot, 100) == 100 * one_hot).all()


def planner_that_fails(error: str):
    """A stand-in for SymK whose every run fails with ``error`` (``{timeout}`` is filled in)."""
    class Failing:
        name = "symk"

        def solve(self, task, k, timeout_s):
            return PlannerResult(task.label, (), (), error=error.format(timeout=f"{timeout_s:g}"))

    return Failing


SLOW = "timeout after {timeout} s; log tail: ''"


def test_a_planner_failure_names_the_problem_file_and_is_not_cached(tmp_path, monkeypatch):
    monkeypatch.setitem(closed_loop.PLANNERS, "symk", planner_that_fails("search failed"))
    space = preference_space(SMOKE)
    episode = study_episodes(SMOKE)[0]
    task = expected_cost_task(episode, space, np.full(space.size, 1, dtype=np.int64), SMOKE.planner, "expected_00001")
    cache = tmp_path / "cache"
    cache.mkdir()
    with pytest.raises(PlanningError, match=r"1 of 1 closed-loop planner runs failed: .*ep00_expected_00001_problem.pddl: search failed"):
        closed_loop.solve_checked([task], SMOKE, 1, cache, tmp_path / "failed")
    assert (tmp_path / "failed/ep00_expected_00001_problem.pddl").read_text() == task.problem
    assert not list(cache.iterdir())


def test_a_timed_out_sample_problem_falls_back_to_the_pool_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setitem(closed_loop.PLANNERS, "symk", planner_that_fails(SLOW))
    space = preference_space(SMOKE)
    episode = study_episodes(SMOKE)[0]
    task = expected_cost_task(episode, space, np.full(space.size, 1, dtype=np.int64), SMOKE.planner, "expected_00002")
    cache = tmp_path / "cache"
    cache.mkdir()
    assert closed_loop.solve_checked([task], SMOKE, 1, cache, tmp_path / "failed", timeouts_allowed=True) == [None]
    with pytest.raises(PlanningError, match="timeout after"):  # where a plan is required, a timeout stays an error
        closed_loop.solve_checked([task], SMOKE, 1, cache, tmp_path / "failed")
    import pandas as pd

    from prefstudy.evaluation.regret_report import closed_loop_findings

    agreement = pd.DataFrame([{"problem": "ep00/expected_00002", "posterior": "Bayes-optimal", "beta_eval": "none", "in pool": True,
                               "SymK objective": np.nan, "pool argmin objective": 3.0, "agree": np.nan, "timed out": True}])
    rows = pd.DataFrame([{"model": m, "beta_eval": "none", "metric": k, "estimate": 0.0, "low": 0.0, "high": 0.0, "n": 1}
                         for m in ("true preference", "hard goal only", "random trajectory", "PR (MAP plan)")
                         for k in ("regret", "normalised regret", "zero regret")])
    versus = pd.DataFrame({"MAP plan": [0.1], "expected-cost plan": [0.05], "expected ≤ MAP": [True]}, index=["∅"])
    assert "1 of 1 sampled problems hit `planner.timeout_s`" in closed_loop_findings(rows, agreement, versus)


def test_expected_cost_plans_record_the_fallback_for_a_timed_out_problem(smoke_pool, tmp_path, monkeypatch):
    _, pool = smoke_pool
    space = preference_space(SMOKE)
    book = PlanBook.from_pool(pool, space, SMOKE.planner.cost_scale)
    validators = closed_loop.episode_validators(pool, space, SMOKE)
    counts = round_posterior(np.eye(space.size)[:3] * 0.5 + 0.5 / space.size, 100)
    monkeypatch.setitem(closed_loop.PLANNERS, "symk", planner_that_fails(SLOW))
    (tmp_path / "cache").mkdir()
    plans, rows = closed_loop.expected_cost_plans(book, counts, pool, space, SMOKE, validators, tmp_path / "cache",
                                                  tmp_path / "failed", 2, np.random.default_rng(0))
    argmin = np.stack([pool_argmin(book, counts, e, SMOKE) for e in range(len(pool.episodes))], axis=1)
    assert (plans == argmin).all() and rows["timed out"].all() and rows.agree.isna().all() and len(rows) == 2


def test_the_findings_say_which_predictors_do_no_better_than_ignoring_the_preference():
    import pandas as pd

    from prefstudy.evaluation.regret_report import _against_ignoring

    # normalised regret (estimate, low, high) per β = ∅, 10, 1, 0.5: the default run's, rounded
    values = {"hard goal only": [(0.410, 0.410, 0.410)] * 4,
              "PR (MAP plan)": [(0.010, 0.009, 0.011), (0.198, 0.190, 0.207), (0.417, 0.408, 0.426), (0.440, 0.431, 0.448)],
              "single_10 (MAP plan)": [(0.337, 0.330, 0.343), (0.306, 0.300, 0.311), (0.263, 0.259, 0.266), (0.307, 0.302, 0.312)]}
    rows = pd.DataFrame([{"model": m, "beta_eval": b, "metric": "normalised regret", "estimate": e, "low": lo, "high": hi}
                         for m, cells in values.items() for b, (e, lo, hi) in zip(("none", "10", "1", "0.5"), cells)])
    text = _against_ignoring(rows, ["PR (MAP plan)", "single_10 (MAP plan)"])
    assert "PR (MAP plan) removes up to 98% of it, and is no better than ignoring the preference at β = 1, worse than ignoring it at β = 0.5" in text
    assert "single_10 (MAP plan) removes 18%–36% of it;" not in text and "single_10 (MAP plan) removes 18%–36% of it." in text
    assert "single_10 (MAP plan) removes less than half of it at every β" in text
    assert "PR (MAP plan) removes less" not in text
