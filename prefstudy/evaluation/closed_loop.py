"""Notebook 08: the robot plans with the inferred preference, and the true one judges the plan.

For each test user (query sequence, true preference, beta_eval) and each test episode, a
predictor's output becomes a plan:

* a **MAP plan**: the predicted preference compiled to soft goals exactly as notebook 01 does
  and planned with SymK (the problems of notebook 02, so the planner cache already has them);
* an **expected-cost plan**: the plan minimising the posterior-expected cost
  sum_p P(p | S) cost(xi; p), with the posterior rounded to multiples of 1/K and compiled
  exactly in integers (:func:`prefstudy.planning.compile.expected_cost_task`). There are many distinct
  posteriors, so SymK plans a seeded sample of them and the pool's argmin stands in for the
  rest; how often the two agree on the sample is reported.

A plan is judged by the true preference: regret = true cost of the plan minus the true cost of
the true preference's optimal plan (in preference-cost units, the costs of notebook 03),
normalised regret divides it by the episode's range of true costs over the pool. Every plan the
robot executes is replayed in the kitchen simulator and validated by unified-planning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import streams
from ..core.artifacts import atomic_write_text
from ..core.config import StudyConfig
from ..core.errors import PlanningError
from ..data.users import beta_label
from ..measures.metrics import bootstrap_interval
from ..planning.compile import PlanningTask, expected_cost_task, planning_task
from ..planning.features import trajectory_features
from ..planning.planner import PLANNERS, PlannerResult, solve_all
from ..planning.pool import TrajectoryPool
from ..planning.preferences import PreferenceSpace, cost_matrix
from ..planning.trajectory import Trajectory, ground_for_pddl, replay, to_habitat_vocabulary
from ..planning.validate import UPValidator


@dataclass
class PlanBook:
    """Every plan the robot may execute: the pool's trajectories, then SymK plans beyond them.

    Attributes:
        trajectories: the plans, pool first.
        episode: shape (K,), each plan's episode.
        costs: shape (K, |P|), the true cost of each plan under each preference.
        path_units: shape (K,), each plan's path cost in the planner's integer units.
        pool_size: how many of the plans are the pool's.
    """

    trajectories: list[Trajectory]
    episode: np.ndarray
    costs: np.ndarray
    path_units: np.ndarray
    pool_size: int
    cost_scale: int
    index: dict[tuple[int, tuple], int] = field(default_factory=dict)

    @classmethod
    def from_pool(cls, pool: TrajectoryPool, space: PreferenceSpace, cost_scale: int) -> PlanBook:
        book = cls(list(pool.trajectories), np.asarray(pool.episode_index, dtype=np.int64),
                   cost_matrix(pool.feature_matrix(space), space),
                   np.array([path_units(t, cost_scale) for t in pool.trajectories], dtype=np.int64), len(pool), cost_scale)
        book.index = {(int(e), t.actions): i for i, (e, t) in enumerate(zip(book.episode, book.trajectories))}
        return book

    def add(self, episode: int, trajectory: Trajectory, space: PreferenceSpace) -> int:
        """The id of this plan, adding it when it is new."""
        key = (episode, trajectory.actions)
        if key not in self.index:
            features = trajectory_features(trajectory)
            row = cost_matrix(np.array([[features[f] for f in space.features]]), space)
            self.index[key] = len(self.trajectories)
            self.trajectories.append(trajectory)
            self.episode = np.append(self.episode, episode)
            self.costs = np.vstack([self.costs, row])
            self.path_units = np.append(self.path_units, path_units(trajectory, self.cost_scale))
        return self.index[key]

    def best(self, episodes: int) -> np.ndarray:
        """Shape (E, |P|): the lowest true cost of each preference in each episode."""
        return np.stack([self.costs[self.episode == e].min(axis=0) for e in range(episodes)])

    def cost_range(self, episodes: int) -> np.ndarray:
        """Shape (E, |P|): each preference's range of true costs over the pool's plans of each episode."""
        pool = np.arange(len(self.episode)) < self.pool_size
        return np.stack([np.ptp(self.costs[pool & (self.episode == e)], axis=0) for e in range(episodes)])


def solve_checked(tasks: list[PlanningTask], config: StudyConfig, k: int, cache_dir: Path, failed_dir: Path,
                  timeouts_allowed: bool = False) -> list[PlannerResult | None]:
    """Plan with SymK through the planner cache (failures are never cached).

    Args:
        timeouts_allowed: a run that hits ``planner.timeout_s`` gives None instead of an error
            (the caller falls back to the pool's argmin and records it), so that a busy machine
            changes which problems SymK answered, never whether the stage succeeds.

    Raises:
        PlanningError: naming the problem file of each failed task (written to ``failed_dir``).
    """
    results = solve_all(tasks, PLANNERS[config.planner.name](), k, config.planner.timeout_s, config.planner.workers, cache_dir)
    failed = [(t, r) for t, r in zip(tasks, results) if r.error or not r.plans]
    if failed:
        failed_dir.mkdir(parents=True, exist_ok=True)
        names = []
        for task, result in failed:
            stem = task.label.replace("/", "_")
            atomic_write_text(failed_dir / f"{stem}_domain.pddl", task.domain)
            atomic_write_text(failed_dir / f"{stem}_problem.pddl", task.problem)
            names.append(f"{failed_dir / (stem + '_problem.pddl')}: {result.error or 'no plan'}")
        timed_out = [r for _, r in failed if (r.error or "").startswith("timeout")]
        if not (timeouts_allowed and len(timed_out) == len(failed)):
            raise PlanningError(f"{len(failed)} of {len(tasks)} closed-loop planner runs failed: " + "; ".join(names[:3]))
    return [None if (r.error or not r.plans) else r for r in results]


def adopt_plans(book: PlanBook, tasks: list[PlanningTask], results: list[PlannerResult], episodes: tuple,
                validators: dict[int, UPValidator], space: PreferenceSpace) -> np.ndarray:
    """Each task's best plan, replayed in the simulator and validated, as a plan id. Shape (len(tasks),)."""
    ids = []
    for task, result in zip(tasks, results):
        e = episodes.index(task.episode)
        actions = to_habitat_vocabulary(result.plans[0])
        trajectory = replay(task.episode, actions, task.label)  # raises on an action the kitchen refuses
        validators[e].validate(ground_for_pddl(task.episode, actions), task.label)
        ids.append(book.add(e, trajectory, space))
    return np.array(ids, dtype=np.int64)


def episode_validators(pool: TrajectoryPool, space: PreferenceSpace, config: StudyConfig) -> dict[int, UPValidator]:
    """unified-planning validators of each episode's hard task (the goal every plan must reach)."""
    out = {}
    for e, episode in enumerate(pool.episodes):
        base = planning_task(episode, space, -1, config.planner)
        out[e] = UPValidator(base.domain, base.problem, label=f"episode {episode.name}")
    return out


def map_and_base_plans(book: PlanBook, pool: TrajectoryPool, space: PreferenceSpace, config: StudyConfig,
                       validators: dict[int, UPValidator], cache_dir: Path, failed_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """SymK's plan for every preference in every episode, shape (E, |P|), and for the hard
    goal alone (no preference), shape (E,): notebook 02's problems, so cached.

    Raises:
        PlanningError: when a preference's plan is not the pool's optimal one for it.
    """
    tasks = [planning_task(ep, space, p, config.planner) for ep in pool.episodes for p in [*range(space.size), -1]]
    results = solve_checked(tasks, config, config.planner.top_k, cache_dir, failed_dir)
    ids = adopt_plans(book, tasks, results, pool.episodes, validators, space).reshape(len(pool.episodes), space.size + 1)
    if not np.array_equal(ids[:, :-1], np.asarray(pool.optimal)):
        raise PlanningError("the planner cache's MAP plans differ from notebook 02's optimal plans; rerun --from 02 --force")
    return ids[:, :-1], ids[:, -1]


def round_posterior(posterior: np.ndarray, resolution: int) -> np.ndarray:
    """Integer counts summing to ``resolution`` per row, by largest remainder.

    Args:
        posterior: shape (M, |P|), rows summing to 1.

    Returns:
        Array of shape (M, |P|), int64: the posterior in multiples of 1/resolution.
    """
    scaled = np.asarray(posterior, dtype=np.float64) * resolution
    counts = np.floor(scaled).astype(np.int64)
    short = resolution - counts.sum(axis=1)
    order = np.argsort(-(scaled - counts), axis=1, kind="stable")
    ranks = np.argsort(order, axis=1, kind="stable")
    counts += ranks < short[:, None]
    return counts


def path_units(trajectory: Trajectory, cost_scale: int) -> int:
    """The planner's integer path cost of a plan (each step's cost in 1/cost_scale, rounded up, as compiled)."""
    return sum(math.ceil(cost_scale * step.cost - 1e-9) for step in trajectory.steps)


def planner_objective(book: PlanBook, counts: np.ndarray, ids: np.ndarray, config: StudyConfig) -> np.ndarray:
    """What the expected-cost problem minimises, K * path + W * sum_p counts_p cost_p (planner
    units), for each rounded posterior and plan. Shapes (U, |P|), (U, K_e) or (K_e,) -> (U, K_e)."""
    units = config.planner.preference_weight * config.planner.cost_scale
    return np.round(units * np.einsum("up,...kp->u...k", counts, book.costs[ids]).reshape(len(counts), -1)
                    + counts.sum(axis=1, keepdims=True) * book.path_units[ids].reshape(1, -1), 6)


def pool_argmin(book: PlanBook, counts: np.ndarray, episode: int, config: StudyConfig) -> np.ndarray:
    """The pool's plan of ``episode`` that minimises the expected-cost problem's objective under
    each rounded posterior (the lower id on ties). Shape (U, |P|) -> (U,) plan ids."""
    mine = np.flatnonzero((book.episode == episode) & (np.arange(len(book.episode)) < book.pool_size))
    return mine[np.argmin(planner_objective(book, counts, mine, config), axis=1)]


def expected_cost_plans(book: PlanBook, counts: np.ndarray, pool: TrajectoryPool, space: PreferenceSpace,
                        config: StudyConfig, validators: dict[int, UPValidator], cache_dir: Path, failed_dir: Path,
                        sample: int, rng: np.random.Generator) -> tuple[np.ndarray, pd.DataFrame]:
    """The expected-cost plan of each rounded posterior in each episode.

    Distinct posteriors are planned once. SymK plans a seeded sample of ``sample`` (posterior,
    episode) problems; the pool's argmin answers the rest.

    Args:
        counts: shape (M, |P|), rounded posteriors (:func:`round_posterior`).

    Returns:
        Plan ids of shape (M, E), and one row per sampled problem: its label, the expected
        cost of SymK's plan and of the pool's argmin, and whether they agree.
    """
    unique, inverse = np.unique(counts, axis=0, return_inverse=True)
    episodes = len(pool.episodes)
    table = np.stack([pool_argmin(book, unique, e, config) for e in range(episodes)], axis=1)  # (U, E)
    pairs = [(u, e) for u in range(len(unique)) for e in range(episodes)]
    chosen = sorted(rng.choice(len(pairs), size=min(sample, len(pairs)), replace=False).tolist())
    tasks = [expected_cost_task(pool.episodes[pairs[i][1]], space, unique[pairs[i][0]], config.planner, f"expected_{i:05d}")
             for i in chosen]
    results = solve_checked(tasks, config, 1, cache_dir, failed_dir, timeouts_allowed=True) if tasks else []
    answered = [(i, t, r) for i, t, r in zip(chosen, tasks, results) if r is not None]
    plans = dict(zip([i for i, _, _ in answered], adopt_plans(book, [t for _, t, _ in answered], [r for _, _, r in answered],
                                                               pool.episodes, validators, space)))
    rows = []
    for i in chosen:
        u, e = pairs[i]
        argmin_cost = float(unique[u] @ book.costs[table[u, e]]) / unique[u].sum()
        if i not in plans:  # SymK hit planner.timeout_s: the pool's argmin stands, and the row says so
            rows.append({"problem": f"{pool.episodes[e].name}/expected_{i:05d}", "in pool": True, "SymK objective": np.nan,
                         "pool argmin objective": float(planner_objective(book, unique[u : u + 1], table[u : u + 1, e], config)[0, 0]),
                         "agree": np.nan, "SymK expected cost": np.nan, "pool argmin expected cost": argmin_cost,
                         "timed out": True})
            continue
        plan = plans[i]
        symk, argmin = planner_objective(book, unique[u : u + 1], np.array([plan, table[u, e]]), config)[0]
        rows.append({"problem": f"{pool.episodes[e].name}/expected_{i:05d}", "in pool": bool(plan < book.pool_size),
                     "SymK objective": symk, "pool argmin objective": argmin, "agree": float(symk == argmin),
                     "SymK expected cost": float(unique[u] @ book.costs[plan]) / unique[u].sum(),
                     "pool argmin expected cost": argmin_cost, "timed out": False})
        table[u, e] = plan
    sampled = pd.DataFrame(rows)
    if len(sampled):  # planner units are whole numbers (SymK's costs are integers): shown as counts, a timeout as <NA>
        sampled = sampled.astype({c: "Int64" for c in ("SymK objective", "pool argmin objective")})
    return table[inverse.reshape(-1)], sampled


def regret(book: PlanBook, plans: np.ndarray, true: np.ndarray, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Regret and normalised regret of executed plans under the true preferences.

    Args:
        plans: shape (M, E), the plan executed for each user in each episode.
        true: shape (M,), each user's true preference.

    Returns:
        Two arrays of shape (M, E).

    Raises:
        PlanningError: when a plan beats the true preference's optimal one (negative regret).
    """
    best = book.best(episodes)
    span = book.cost_range(episodes)
    e = np.arange(episodes)[None, :]
    value = book.costs[plans, true[:, None]] - best[e, true[:, None]]
    if (value < -1e-9).any():
        raise PlanningError("a plan has negative regret: the true preference's plan is not optimal for it")
    value = np.where(value < 1e-9, 0.0, value)  # equal costs summed in another order
    return value, np.divide(value, span[e, true[:, None]], out=np.zeros_like(value), where=span[e, true[:, None]] > 0)


def summary_rows(name: str, beta_label: str, values: tuple[np.ndarray, np.ndarray], sequence: np.ndarray,
                 rng: np.random.Generator, draws: int) -> list[dict]:
    """Mean regret, normalised regret and the zero-regret fraction of one predictor at one
    beta_eval, each with a 95% bootstrap interval over query sequences (users' episodes averaged)."""
    raw, normalised = values
    rows = []
    for metric, per_user in (("regret", raw.mean(axis=1)), ("normalised regret", normalised.mean(axis=1)),
                             ("zero regret", (raw <= 1e-9).mean(axis=1))):
        estimate, low, high = bootstrap_interval(per_user, sequence, rng, draws)
        rows.append({"model": name, "beta_eval": beta_label, "metric": metric, "estimate": estimate, "low": low,
                     "high": high, "n": int(raw.size)})
    return rows


@dataclass(frozen=True)
class ClosedLoop:
    """What notebook 08 reports.

    Attributes:
        rows: summary rows (model = predictor, beta_eval, metric, estimate, low, high, n).
        normalised: per (predictor, beta_eval), the normalised regret of every user in every
            episode, flattened.
        agreement: the SymK sample of expected-cost problems against the pool's argmin.
        validated: how many distinct executed plans were replayed and validated.
    """

    rows: pd.DataFrame
    normalised: dict[tuple[str, str], np.ndarray]
    agreement: pd.DataFrame
    validated: int


def _baseline_plans(context, map_ids: np.ndarray, base_ids: np.ndarray, pool_ids: list[np.ndarray], choices: np.ndarray,
                    pr_rng: np.random.Generator, random_rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The plans that need no learned model, each of shape (M, episodes): the true preference's,
    the hard goal's, PR's MAP plan and a random trajectory of the pool."""
    from ..data.baselines import perfectly_rational
    from ..data.targets import consistent_mask

    split = context.split
    true = np.asarray(split.example_preference, dtype=np.int64)
    plans = {"true preference": map_ids[:, true].T, "hard goal only": np.broadcast_to(base_ids, (len(true), len(pool_ids)))}
    consistent = consistent_mask(context.codes, np.asarray(split.example_sequence), choices)
    plans["PR (MAP plan)"] = map_ids[:, perfectly_rational(consistent, pr_rng)].T
    plans["random trajectory"] = np.stack([ids[random_rng.integers(len(ids), size=len(true))] for ids in pool_ids], axis=1)
    return plans


def _learned_plans(predictors: dict, example_queries: np.ndarray, choices: np.ndarray, beta: float | None, map_ids: np.ndarray,
                   plans: dict[str, np.ndarray], posteriors: dict[str, np.ndarray]) -> None:
    """Each learned predictor's answer at ``beta``: a MAP model's plan goes into ``plans``, a
    posterior into ``posteriors`` (planned both ways by the caller)."""
    for entry in predictors.values():
        if entry is None:
            continue
        name, predict = entry
        out = predict(example_queries, choices, beta)
        if out is None:  # no model trained for this beta
            continue
        if out.ndim == 2:
            posteriors[name] = out
        else:
            plans[f"{name} (MAP plan)"] = map_ids[:, out].T


def run_closed_loop(context, pool: TrajectoryPool, space: PreferenceSpace, config: StudyConfig, predictors: dict,
                    cache_dir: Path, failed_dir: Path, resolution: int, sample: int, draws: int) -> ClosedLoop:
    """Every predictor's plans for every test user in every episode, judged by the true preference.

    Args:
        context: the test split (:func:`prefstudy.measures.scoring.test_context`).
        predictors: learned predictors by role, each ``(name, fn)`` where ``fn(queries, choices,
            beta_eval)`` gives preference ids of shape (M,) (a MAP model), a posterior of shape
            (M, |P|) (a model with one, planned both ways) or None (none for that beta); an
            entry may be None (no such model). See :func:`learned_predictors`.
        resolution: K, posteriors are rounded to multiples of 1/K for the expected-cost plans.
        sample: SymK plans this many expected-cost problems per posterior and beta_eval.
    """
    from ..data.posterior import exact_posterior, map_preference

    book = PlanBook.from_pool(pool, space, config.planner.cost_scale)
    validators = episode_validators(pool, space, config)
    map_ids, base_ids = map_and_base_plans(book, pool, space, config, validators, cache_dir, failed_dir)
    split = context.split
    queries, sequence = np.asarray(split.queries), np.asarray(split.example_sequence)
    true = np.asarray(split.example_preference, dtype=np.int64)
    episodes = len(pool.episodes)
    pool_ids = [np.flatnonzero(book.episode[: book.pool_size] == e) for e in range(episodes)]
    example_queries = split.example_queries()
    rows, normalised, agreement, executed = [], {}, [], set()
    for b, beta in enumerate(context.levels):
        label = beta_label(beta)
        choices = np.asarray(split.choices(beta))
        pr_rng = streams.rng(config.seed, "pr_ties", b)  # stage 04's PR draws
        # the random trajectories' draws, then the posteriors' MAP ties and expected-cost samples
        rng = streams.rng(config.seed, "random_plans", b)
        plans = _baseline_plans(context, map_ids, base_ids, pool_ids, choices, pr_rng, rng)
        posteriors = {"Bayes-optimal": exact_posterior(queries, sequence, choices, context.costs, beta, context.choice)}
        _learned_plans(predictors, example_queries, choices, beta, map_ids, plans, posteriors)
        for name, posterior in posteriors.items():
            plans[f"{name} (MAP plan)"] = map_ids[:, map_preference(posterior, rng)].T
            ids, sampled = expected_cost_plans(book, round_posterior(posterior, resolution), pool, space, config, validators,
                                               cache_dir, failed_dir, sample, rng)
            plans[f"{name} (expected-cost plan)"] = ids
            agreement.append(sampled.assign(posterior=name, beta_eval=label))
        draw_rng = streams.rng(config.seed, "regret_bootstrap", b)
        for name, executed_plans in plans.items():
            values = regret(book, executed_plans, true, episodes)
            rows += summary_rows(name, label, values, sequence, draw_rng, draws)
            normalised[(name, label)] = values[1].reshape(-1)
            executed.update(np.unique(executed_plans).tolist())
    revalidate_pool_plans(book, pool, validators, sorted(t for t in executed if t < book.pool_size))
    return ClosedLoop(pd.DataFrame(rows), normalised, pd.concat(agreement, ignore_index=True), len(executed))


def revalidate_pool_plans(book: PlanBook, pool: TrajectoryPool, validators: dict[int, UPValidator], ids: list[int]) -> None:
    """Replay and validate the pool's plans that were executed (SymK's new ones already were)."""
    for t in ids:
        episode = pool.episodes[int(book.episode[t])]
        trajectory = replay(episode, book.trajectories[t].actions, f"pool trajectory {t}")
        validators[int(book.episode[t])].validate(ground_for_pddl(episode, trajectory.actions), f"pool trajectory {t}")


def learned_predictors(config: StudyConfig, space: PreferenceSpace, pool: TrajectoryPool, models_folder: Path,
                       paper_model: str | None) -> dict:
    """The learned predictors of notebook 08: the best paper model (MAP plans) and the
    compositional model trained at the user's beta (``compositional_distribution_<beta>``),
    whose posterior gives both plans. Models that were not trained are left out."""
    from ..learning.model import pool_tensors
    from ..learning.train import predict, predict_posterior
    from ..learning.training_stage import load_trained

    tensors = pool_tensors(pool.trajectories, config.training.with_state)
    out: dict = {"paper": None, "compositional": None}
    if paper_model is not None and (model := load_trained(config, space, tensors, models_folder, paper_model)) is not None:
        out["paper"] = (paper_model, lambda q, c, beta: space.index_of(predict(model, tensors, q, c, "cpu")))

    def compositional(q: np.ndarray, c: np.ndarray, beta: float | None) -> np.ndarray | None:
        model = load_trained(config, space, tensors, models_folder, f"compositional_distribution_{beta_label(beta)}")
        return None if model is None else predict_posterior(model, tensors, q, c, "cpu")

    if any((models_folder / f"compositional_distribution_{beta_label(b)}" / "best_model.pt").is_file()
           for b in (None, *config.users.betas)):
        out["compositional"] = ("compositional (matched β)", compositional)
    return out
