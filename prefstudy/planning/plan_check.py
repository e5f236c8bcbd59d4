"""The project's check of every compiled plan it ranks, before the pool is built from them.

Three independent checks per plan of a preference's compiled task (stage 02):

1. **Validity**: unified-planning's validator on the compiled domain and problem (soft goals,
   monitors and end phase included), not only on the base problem the pool is validated on.
2. **Cost**: the planner's recorded cost equals the plan's cost recomputed from the kitchen
   model: each navigation ``ceil(cost_scale * (step + distance))``, each other skill
   ``round(cost_scale * step)``, each ``forgo_`` its soft goal's weight. Costs are integers in
   half-metres (``cost_scale`` 2): "optimal" means optimal for these rounded costs.
3. **Bookkeeping**: the end phase collects exactly the soft goals that hold under the
   preference semantics on the replayed trajectory (final receptacle states, which receptacles
   were operated, which object was placed first; :mod:`prefstudy.planning.features`) and forgoes
   the others, in the compiled order; so a plan cannot claim a preference it does not satisfy,
   even where the compiled monitors were wrong.

Verdicts are cached beside the planner's results, keyed by the task's and the plans' hashes
(a changed task or plan is checked again).
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ..core.artifacts import atomic_write_text
from ..core.config import PlannerConfig, StudyConfig
from ..core.errors import PlanningError
from .compile import PlanningTask, soft_goals, step_cost_units
from .kitchen import nav_cost
from .pddl import SoftGoal
from .planner import GroundAction, PlannerResult, task_hash
from .trajectory import Trajectory, replay, to_habitat_vocabulary

CHECK_VERSION = "1"  # bump when the checks change: cached verdicts of another version are redone


def compiled_plan_cost(plan: tuple[GroundAction, ...], goals: tuple[SoftGoal, ...], planner: PlannerConfig) -> int:
    """The plan's cost in the compiled task's integer units, recomputed from the kitchen model."""
    weights = {g.name: g.weight for g in goals}
    total = 0
    for name, args in plan:
        if name.startswith("nav"):
            total += math.ceil(planner.cost_scale * nav_cost(args[0], args[1]))
        elif name.startswith("forgo_"):
            total += weights[name.removeprefix("forgo_")]
        elif name != "end_phase" and not name.startswith("collect_"):
            total += step_cost_units(planner)
    return total


def literal_holds(literal: str, trajectory: Trajectory) -> bool:
    """Whether a soft goal's literal holds for ``trajectory`` under the preference semantics.

    Raises:
        PlanningError: for a literal of a form no sub-preference uses.
    """
    if literal.startswith("(not "):
        return not literal_holds(literal[5:-1].strip(), trajectory)
    predicate, *args = literal.strip("()").split()
    if predicate in ("opened_cab", "closed_cab", "opened_fridge", "closed_fridge"):
        return f"{predicate}({args[0]})" in trajectory.steps[-1].state
    if predicate == "operated":
        return any(name.startswith(("open_", "close_")) and a[0] == args[0] for name, a in trajectory.actions)
    if predicate == "first_placed":
        places = [a[0] for name, a in trajectory.actions if name == "place"]
        return bool(places) and places[0] == args[0]
    raise PlanningError(f"soft goal literal {literal}: no preference semantics for {predicate!r}")


def expected_end_phase(goals: tuple[SoftGoal, ...], trajectory: Trajectory) -> tuple[GroundAction, ...]:
    """The end phase a correct plan has: ``end_phase``, then per soft goal in order ``collect_``
    when it holds on ``trajectory`` and ``forgo_`` when it does not."""
    return (("end_phase", ()),
            *((("collect_" if literal_holds(g.literal, trajectory) else "forgo_") + g.name, ()) for g in goals))


def check_compiled_plan(task: PlanningTask, plan: tuple[GroundAction, ...], cost: int, goals: tuple[SoftGoal, ...],
                        planner: PlannerConfig, validator, label: str) -> None:
    """Raise :class:`PlanningError` naming ``label`` unless ``plan`` passes all three checks
    (after a replay in the kitchen model, whose error names the first failing step)."""
    trajectory = replay(task.episode, to_habitat_vocabulary(plan), label)
    validator.validate(plan, label)
    recomputed = compiled_plan_cost(plan, goals, planner)
    if recomputed != cost:
        raise PlanningError(f"{label}: the planner recorded cost {cost}, the plan costs {recomputed}")
    end = [i for i, (name, _) in enumerate(plan) if name == "end_phase"]
    if len(end) != bool(goals):  # a preference without soft goals ("no preference" throughout) has no end phase
        raise PlanningError(f"{label}: {len(end)} end_phase actions (its compiled task has {int(bool(goals))})")
    if not goals:
        return
    expected = expected_end_phase(goals, trajectory)
    if tuple(plan[end[0]:]) != expected:
        wrong = next((want, got) for want, got in zip(expected, (*plan[end[0]:], ("(missing)", ()))) if want != got)
        raise PlanningError(f"{label}: the end phase has {wrong[1][0]} where the preference semantics give {wrong[0][0]}")


def _verdict_key(task: PlanningTask, result: PlannerResult, k: int, planner: PlannerConfig) -> str:
    digest = hashlib.sha256(f"{CHECK_VERSION}\0{task_hash(task, k, planner.name)}\0{planner}".encode())
    digest.update(repr((result.plans, result.costs)).encode())
    return digest.hexdigest()[:24]


def _check_task(task: PlanningTask, result: PlannerResult, goals: tuple[SoftGoal, ...], planner: PlannerConfig) -> int:
    from .validate import UPValidator

    validator = UPValidator(task.domain, task.problem, label=result.label)
    for k, (plan, cost) in enumerate(zip(result.plans, result.costs)):
        check_compiled_plan(task, plan, cost, goals, planner, validator, f"{result.label} plan {k + 1}")
    return len(result.plans)


def check_compiled_plans(tasks: list[PlanningTask], results: list[PlannerResult], config: StudyConfig,
                         cache_dir: Path | None = None) -> int:
    """Check every plan of every preference task (``results[i]`` answers ``tasks[i]``), in
    ``planner.workers`` processes; returns the number of plans checked.

    Raises:
        PlanningError: naming the first task and plan that fails a check.
    """
    checked, failures = compiled_plan_failures(tasks, results, config, cache_dir)
    if failures:
        raise PlanningError(failures[min(failures)])
    return checked


def compiled_plan_failures(tasks: list[PlanningTask], results: list[PlannerResult], config: StudyConfig,
                           cache_dir: Path | None = None, reuse: bool = True) -> tuple[int, dict[int, str]]:
    """The plans checked, and per task index whose plans fail a check, the check's one line;
    ``reuse`` False reads no cached verdict (every plan is checked, and its verdict written anew)."""
    from .preferences import preference_space

    space = preference_space(config)
    todo = []
    checked = 0
    for index, (task, result) in enumerate(zip(tasks, results)):
        if task.preference < 0:
            continue
        key = _verdict_key(task, result, config.planner.top_k, config.planner)
        verdict = cache_dir / f"{key}.checked" if cache_dir else None
        if reuse and verdict is not None and verdict.exists():
            checked += len(result.plans)
            continue
        todo.append((index, task, result, soft_goals(task.episode, space, task.preference, config.planner), verdict))
    failures: dict[int, str] = {}
    if not todo:
        return checked, failures
    # spawn: the workers start clean (a notebook kernel's threads make fork unsafe)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, min(config.planner.workers, len(todo))), mp_context=context) as pool:
        futures = [(index, pool.submit(_check_task, task, result, goals, config.planner), verdict)
                   for index, task, result, goals, verdict in todo]
        for index, future, verdict in futures:
            try:
                checked += future.result()
            except PlanningError as error:  # the worker's, naming the task, plan and step
                failures[index] = str(error)
                continue
            if verdict is not None:
                atomic_write_text(verdict, "valid\n")
    return checked, failures
