"""The trajectory pool: top-k plans of every episode under the base task and every preference.

Every compiled plan is first checked against its own compiled problem, its recorded cost and
the preference semantics (:mod:`prefstudy.planning.plan_check`). Each plan is then mapped back
to Habitat's vocabulary, de-duplicated per episode, and validated twice: replayed by
``prefstudy``'s simulator and checked by unified-planning's validator on the episode's
classical problem.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
from tqdm import tqdm

from ..core.artifacts import atomic_write_text
from ..core.config import StudyConfig
from ..core.errors import PlanningError, PrefstudyError
from .compile import PlanningTask
from .features import trajectory_features
from .kitchen import Episode
from .plan_check import compiled_plan_failures
from .planner import PLANNERS, PlannerResult, cache_path, solve_all
from .preferences import PreferenceSpace
from .trajectory import (
    Step,
    Trajectory,
    ground_for_pddl,
    replay,
    to_habitat_vocabulary,
    write_trajectory_json,
)
from .validate import UPValidator


@dataclass(frozen=True)
class TrajectoryPool:
    """All distinct trajectories of a study.

    Attributes:
        trajectories: the trajectories, grouped by episode in episode order.
        episode_index: shape (T,), the episode of each trajectory (index into ``episodes``).
        episodes: the episodes.
        sources: for each trajectory, the preference ids whose top-k contained it (-1: base task).
        optimal: ``optimal[e][p]`` = id of the first plan found for preference p in episode e.
        compiled_plans_checked: how many compiled plans :func:`plan_pool` checked (not saved:
            0 for a pool read back by :func:`load_pool`).
    """

    trajectories: tuple[Trajectory, ...]
    episode_index: np.ndarray
    episodes: tuple[Episode, ...]
    sources: tuple[tuple[int, ...], ...]
    optimal: tuple[tuple[int, ...], ...]
    compiled_plans_checked: int = 0

    def __len__(self) -> int:
        return len(self.trajectories)

    def feature_matrix(self, space: PreferenceSpace) -> np.ndarray:
        """Shape (T, N): the feature of each sub-preference for each trajectory."""
        rows = [trajectory_features(t) for t in self.trajectories]
        return np.array([[row[f] for f in space.features] for row in rows], dtype=np.float64).reshape(-1, len(space.features))


def plan_pool(
    tasks: list[PlanningTask],
    config: StudyConfig,
    cache_dir: Path | None = None,
    show_progress: bool = True,
    say: Callable[[str], None] | None = None,
    reuse: bool | None = None,
) -> TrajectoryPool:
    """Plan every task (stage 01's compiled problems), check every compiled plan, map back,
    de-duplicate and validate.

    A cache entry whose plans fail the check is discarded and planned again, with one line
    (``say``, default stderr) naming its file; a plan that fails again came from the planner
    itself, and is an error (its entry is not kept). ``reuse`` False reads nothing of
    ``cache_dir`` (every task is planned and every plan checked again, and the cache rewritten);
    None (the default): False in a notebook of ``python -m prefstudy run --force``
    (:func:`forced`), else True.

    Raises:
        PlanningError: after every task has run, if any planner run failed (the summary names
            each task and the planner's output tail; every plan found is already cached), or
            naming the first compiled plan that fails a check.
    """
    planner = PLANNERS[config.planner.name]()
    reuse = not forced() if reuse is None else reuse
    # disable=None: shown in a terminal, not in a notebook (where it would be stderr noise)
    with tqdm(total=len(tasks), desc="planning", unit="problem", disable=None if show_progress else True) as bar:
        results = solve_all(tasks, planner, config.planner.top_k, config.planner.timeout_s,
                            config.planner.workers, cache_dir, lambda _: bar.update(), reuse)
    failures = [r for r in results if r.error]
    if failures:
        summary = "; ".join(f"{r.label}: {r.error}" for r in failures[:5])
        raise PlanningError(f"{len(failures)} of {len(results)} planner runs failed ({summary})")
    checked, failures = compiled_plan_failures(tasks, results, config, cache_dir, reuse)
    if failures and cache_dir is not None and reuse:
        say = say or (lambda line: print(line, file=sys.stderr, flush=True))
        for index, problem in sorted(failures.items()):
            path = cache_path(cache_dir, tasks[index], config.planner.top_k, planner)
            if path.exists():
                path.unlink()
                say(f"{path}: its cached plans fail the plan check ({problem}); discarded, planning it again")
        # every task of a discarded entry, not only those that failed: tasks of one compiled problem
        # share its entry (a base task and a preference without soft goals), and the base task's
        # plans are not checked (it has no soft goals), so it would keep the discarded plans
        discarded = {cache_path(cache_dir, tasks[i], config.planner.top_k, planner) for i in failures}
        redo = [i for i, task in enumerate(tasks) if cache_path(cache_dir, task, config.planner.top_k, planner) in discarded]
        fresh = solve_all([tasks[i] for i in redo], planner, config.planner.top_k, config.planner.timeout_s,
                          config.planner.workers, cache_dir)
        for i, result in zip(redo, fresh):
            results[i] = result
        failed = [r for r in fresh if r.error]
        if failed:
            raise PlanningError(f"{len(failed)} of {len(fresh)} planner runs failed ({failed[0].label}: {failed[0].error})")
        checked, failures = compiled_plan_failures(tasks, results, config, cache_dir)
    for index in failures if cache_dir is not None else ():  # the planner's own output fails: keep no entry of it
        cache_path(cache_dir, tasks[index], config.planner.top_k, planner).unlink(missing_ok=True)
    if failures:
        raise PlanningError(failures[min(failures)])
    return dataclasses.replace(assemble_pool(tasks, results), compiled_plans_checked=checked)


def forced() -> bool:
    """Whether this process is a notebook of ``python -m prefstudy run --force``
    (:data:`~prefstudy.core.artifacts.FORCE_ENV`, which the runner sets for its children): a forced
    stage 02 plans everything again instead of reading the planner cache."""
    import os

    from ..core.artifacts import FORCE_ENV

    return os.environ.get(FORCE_ENV) == "1"


def assemble_pool(tasks: list[PlanningTask], results: list[PlannerResult]) -> TrajectoryPool:
    """De-duplicate and validate planner results; ``results[i]`` answers ``tasks[i]``."""
    episodes = tuple(dict.fromkeys(t.episode for t in tasks))
    trajectories: list[Trajectory] = []
    episode_index: list[int] = []
    sources: list[list[int]] = []
    optimal: list[tuple[int, ...]] = []
    for e, episode in enumerate(episodes):
        mine = [(t, r) for t, r in zip(tasks, results) if t.episode == episode]
        base = [t for t, _ in mine if t.preference < 0]
        if not base:
            raise PlanningError(f"episode {episode.name}: no base task to validate plans against")
        validator = UPValidator(base[0].domain, base[0].problem, label=f"episode {episode.name}")
        seen: dict[tuple, int] = {}
        firsts = []
        for task, result in mine:
            for k, plan in enumerate(result.plans):
                actions = to_habitat_vocabulary(plan)
                if actions not in seen:
                    label = f"{result.label} plan {k + 1}"
                    trajectory = replay(episode, actions, label)
                    validator.validate(ground_for_pddl(episode, actions), label)
                    seen[actions] = len(trajectories)
                    trajectories.append(trajectory)
                    episode_index.append(e)
                    sources.append([])
                if task.preference not in sources[seen[actions]]:
                    sources[seen[actions]].append(task.preference)
                if k == 0 and task.preference >= 0:
                    firsts.append(seen[actions])
        optimal.append(tuple(firsts))
    return TrajectoryPool(tuple(trajectories), np.array(episode_index, dtype=np.int32), episodes,
                          tuple(tuple(s) for s in sources), tuple(optimal))


def save_pool(path: Path, pool: TrajectoryPool) -> None:
    """Write the pool as JSON (internal PDDL names; byte-stable for the same pool)."""
    data = {
        "episodes": [{"name": e.name, "initially_open": list(e.initially_open)} for e in pool.episodes],
        "optimal": [list(o) for o in pool.optimal],
        "trajectories": [
            {"episode": int(pool.episode_index[i]), "sources": list(pool.sources[i]),
             "steps": [{"cost": s.cost, "action": [s.action[0], list(s.action[1])], "state": list(s.state)}
                       for s in t.steps]}
            for i, t in enumerate(pool.trajectories)
        ],
    }
    atomic_write_text(Path(path), json.dumps(data, separators=(",", ":")) + "\n")


def load_pool(path: Path) -> TrajectoryPool:
    """Read a pool written by :func:`save_pool`.

    Raises:
        PrefstudyError: naming the file and what is wrong with it.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        episodes = tuple(Episode(e["name"], tuple(e["initially_open"])) for e in data["episodes"])
        trajectories = tuple(
            Trajectory(episodes[t["episode"]].name,
                       tuple(Step((s["action"][0], tuple(s["action"][1])), float(s["cost"]), tuple(s["state"])) for s in t["steps"]))
            for t in data["trajectories"]
        )
        return TrajectoryPool(
            trajectories,
            np.array([t["episode"] for t in data["trajectories"]], dtype=np.int32),
            episodes,
            tuple(tuple(t["sources"]) for t in data["trajectories"]),
            tuple(tuple(o) for o in data["optimal"]),
        )
    except FileNotFoundError:
        # the pool lies in data/<study>/02_trajectory_pool/
        raise PrefstudyError(f"{path}: trajectory pool missing; run notebook 02: "
                             f"python -m prefstudy run --config configs/{path.parent.parent.name}.yaml --to 02") from None
    except (json.JSONDecodeError, KeyError, IndexError, TypeError) as error:
        raise PrefstudyError(f"{path}: malformed trajectory pool ({type(error).__name__}: {error}); rerun stage 02 with --force") from None


def pool_tables(pool: TrajectoryPool, space: PreferenceSpace) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Pool size per episode, and per preference how many distinct trajectories its top-k
    held and how many it alone contributed."""
    sizes = pd.DataFrame({"episode": [e.name for e in pool.episodes],
                          "trajectories": np.bincount(pool.episode_index, minlength=len(pool.episodes))})
    rows = []
    for p in range(-1, space.size):
        held = [i for i, s in enumerate(pool.sources) if p in s]
        rows.append({"preference": "base task" if p < 0 else space.label(p), "in top-k": len(held),
                     "only here": sum(1 for i in held if len(pool.sources[i]) == 1)})
    return sizes, pd.DataFrame(rows)


def pool_arrays(pool: TrajectoryPool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-trajectory length (skills), path cost and episode name, each of shape (T,)."""
    lengths = np.array([len(t) for t in pool.trajectories])
    costs = np.array([t.cost for t in pool.trajectories])
    names = np.array([pool.episodes[e].name for e in pool.episode_index])
    return lengths, costs, names


def export_examples(folder: Path, pool: TrajectoryPool) -> list[str]:
    """Write each episode's preference-optimal trajectories in the Habitat fork's JSON form.

    Returns:
        File names relative to ``folder``.
    """
    names = []
    for e, episode in enumerate(pool.episodes):
        for i in sorted(set(pool.optimal[e])):
            name = f"habitat_json/{episode.name}_t{i:04d}.json"
            write_trajectory_json(folder / name, pool.trajectories[i])
            names.append(name)
    return names


def cost_table(pool: TrajectoryPool, space: PreferenceSpace, trajectory_ids: list[int], preference_ids: list[int]) -> pd.DataFrame:
    """Features and costs of a few trajectories under a few preferences: a row per feature
    and per preference's cost, a column per trajectory."""
    features = pool.feature_matrix(space)[trajectory_ids]
    costs = features @ space.weights[preference_ids].T
    rows = {f"feature: {name}": features[:, n] for n, name in enumerate(space.features)}
    rows.update({f"cost for {space.words(p)}": costs[:, k] for k, p in enumerate(preference_ids)})
    return pd.DataFrame(rows, index=[f"trajectory {i}" for i in trajectory_ids]).T
