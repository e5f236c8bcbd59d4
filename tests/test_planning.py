import json
import math
from pathlib import Path

import pytest

from prefstudy.core.errors import PlanningError
from prefstudy.planning.compile import planning_task, study_episodes
from prefstudy.planning.features import trajectory_features
from prefstudy.planning.kitchen import Episode, habitat_solution
from prefstudy.planning.plan_check import check_compiled_plans
from prefstudy.planning.planner import PlannerResult, SymKPlanner, parse_plan, solve_all
from prefstudy.planning.pool import assemble_pool, load_pool, plan_pool, save_pool
from prefstudy.planning.preferences import preference_space
from prefstudy.planning.trajectory import (
    ground_for_pddl,
    read_trajectory_json,
    replay,
    to_habitat_vocabulary,
    write_trajectory_json,
)
from prefstudy.planning.validate import UPValidator


def tasks_for(config):
    space = preference_space(config)
    return [planning_task(e, space, p, config.planner) for e in study_episodes(config) for p in range(-1, space.size)]


def test_classical_pddl_parses_and_habitat_solution_validates(tiny_config):
    space = preference_space(tiny_config)
    episode = Episode("e", ())
    for p in (-1, 0, 1):
        task = planning_task(episode, space, p, tiny_config.planner)
        UPValidator(task.domain, task.problem, "t")  # parses
    base = planning_task(episode, space, -1, tiny_config.planner)
    validator = UPValidator(base.domain, base.problem, "base")
    grounded = ground_for_pddl(episode, habitat_solution())
    validator.validate(grounded)
    broken = (grounded[2], *grounded[:2], *grounded[3:])  # pick before opening the drawer
    with pytest.raises(PlanningError, match="invalid by unified-planning"):
        validator.validate(broken, "broken plan")


def test_malformed_pddl_is_a_clear_error(tiny_config):
    task = planning_task(Episode("e", ()), preference_space(tiny_config), -1, tiny_config.planner)
    with pytest.raises(PlanningError, match="bad.pddl: unified-planning cannot parse"):
        UPValidator(task.domain.replace("(:action pick", "(:action pick (", 1), task.problem, "bad.pddl")
    broken = type(task)(task.episode, -1, task.domain[:-40], task.problem)
    result = SymKPlanner().solve(broken, 1, 60)
    assert result.error and not result.plans


def test_unreachable_goal_is_reported_by_the_planner(tiny_config):
    task = planning_task(Episode("e", ()), preference_space(tiny_config), -1, tiny_config.planner)
    # a goal no action can reach: the bowl at the fruit's target and the fruit at the bowl's
    impossible = task.problem.replace("(at bowl_target_0 target_bowl_target_0)", "(in bowl_target_0 fridge_push_point)")
    result = SymKPlanner().solve(type(task)(task.episode, -1, task.domain, impossible), 1, 60)
    assert result.error and "unsolvable" in result.error


def test_compiled_cost_is_path_cost_plus_preference_cost(tiny_config):
    """Planner cost = scaled path cost + W * scale * (cost_V(plan) + 1) for the order preference."""
    space = preference_space(tiny_config)
    episode = Episode("e", ())
    planner = tiny_config.planner
    for p in (0, 1):
        task = planning_task(episode, space, p, planner)
        result = SymKPlanner().solve(task, 2, 60)
        for plan, cost in zip(result.plans, result.costs):
            trajectory = replay(episode, to_habitat_vocabulary(plan))
            path = sum(math.ceil(planner.cost_scale * s.cost - 1e-9) for s in trajectory.steps)
            feature = trajectory_features(trajectory)["fruit_before_bowl"]
            preference_cost = space.weights[p, 0] * feature
            assert cost == path + round(planner.preference_weight * planner.cost_scale * (preference_cost + 1))
        first = replay(episode, to_habitat_vocabulary(result.plans[0]))
        places = [a[1][0] for a in first.actions if a[0] == "place"]
        assert places[0] == ("bowl_target_0" if p == 0 else "fruit_target_1")


def test_pool_is_deterministic_distinct_and_valid(tiny_config, tmp_path):
    tasks = tasks_for(tiny_config)
    pool = plan_pool(tasks, tiny_config, cache_dir=None, show_progress=False)
    again = plan_pool(tasks, tiny_config, cache_dir=tmp_path / "cache", show_progress=False)
    save_pool(tmp_path / "a.json", pool)
    save_pool(tmp_path / "b.json", again)
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert len({t.actions for t in pool.trajectories}) == len(pool) >= 3
    for t in pool.trajectories:
        replay(pool.episodes[0], t.actions)
    assert load_pool(tmp_path / "a.json").trajectories == pool.trajectories
    # each preference's first plan is the pool's best under that preference
    space = preference_space(tiny_config)
    costs = pool.feature_matrix(space) @ space.weights.T
    for p, t in enumerate(pool.optimal[0]):
        assert costs[t, p] == pytest.approx(costs[:, p].min())


def _edit_first_plan(config, edit):
    """Plan the tiny config and apply ``edit`` to task ep00/p00's first plan (a list of
    [name, args]), as a bug in the planner's own output would give it."""
    tasks = tasks_for(config)
    results = solve_all(tasks, SymKPlanner(), config.planner.top_k, config.planner.timeout_s, 2)
    first = edit([[name, list(args)] for name, args in results[1].plans[0]])
    plans = (tuple((name, tuple(args)) for name, args in first), *results[1].plans[1:])
    results[1] = PlannerResult(results[1].label, plans, results[1].costs)
    return tasks, results


def _drop_the_navigation_and_the_opening(plan):
    pick = next(i for i, (name, _) in enumerate(plan) if name == "pick")
    return plan[:pick - 2] + plan[pick:]


def _flip_the_last_soft_goal(plan):
    last = plan[-1][0]
    plan[-1][0] = ("forgo_" + last.removeprefix("collect_")) if last.startswith("collect_") else ("collect_" + last.removeprefix("forgo_"))
    return plan


def test_a_corrupted_plan_names_episode_plan_and_step(tiny_config):
    """(A cache entry that fails this check is discarded and planned again: tests/test_faults.py.)"""
    tasks, results = _edit_first_plan(tiny_config, _drop_the_navigation_and_the_opening)
    with pytest.raises(PlanningError, match=r"episode ep00, ep00/p00 plan 1, step \d+ pick"):
        check_compiled_plans(tasks, results, tiny_config)


def test_planner_failure_is_reported_after_the_rest_ran(tiny_config, tmp_path):
    tasks = tasks_for(tiny_config)
    tasks[2] = type(tasks[2])(tasks[2].episode, 1, tasks[2].domain, tasks[2].problem.replace("(:goal", "(:goal (and (in bowl_target_0 fridge_push_point))"))
    results = solve_all(tasks, SymKPlanner(), 1, 60, 2, tmp_path)
    assert [bool(r.error) for r in results] == [False, False, True]
    assert len(list(tmp_path.glob("*.json"))) == 2  # the good plans are kept
    with pytest.raises(PlanningError, match="1 of 3 planner runs failed"):
        plan_pool(tasks, tiny_config, cache_dir=tmp_path, show_progress=False)
    with pytest.raises(PlanningError):
        assemble_pool(tasks[1:], results[1:])  # no base task to validate against


def test_plan_parsing_and_trajectory_json(tmp_path):
    actions, cost = parse_plan("(nav a b robot_0)\n(pick x y robot_0)\n; cost = 12 (general cost)\n")
    assert actions == (("nav", ("a", "b", "robot_0")), ("pick", ("x", "y", "robot_0"))) and cost == 12
    with pytest.raises(ValueError, match="line 1"):
        parse_plan("nav a b\n")
    episode = Episode("e", ())
    trajectory = replay(episode, habitat_solution())
    write_trajectory_json(tmp_path / "t.json", trajectory)
    data = json.loads((tmp_path / "t.json").read_text())
    assert data[0]["action"] == ["nav_to_receptacle", ["cab_push_point_5", "bowl_target|0", "robot_0"]]
    assert read_trajectory_json(tmp_path / "t.json", episode) == trajectory
    data[3]["action"][0] = "place"
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(PlanningError, match="step 4 place"):
        read_trajectory_json(tmp_path / "bad.json", episode)
    (tmp_path / "worse.json").write_text("{")
    with pytest.raises(Exception, match="worse.json: not valid JSON"):
        read_trajectory_json(tmp_path / "worse.json", episode)


def test_symk_optimal_cost_matches_fast_downward_astar(tiny_config, tmp_path):
    """An independent planner finds the same optimal cost as SymK on a compiled problem:
    Fast Downward from up-fast-downward, A* with the blind heuristic (the universal
    preconditions become axioms, which LM-cut refuses)."""
    import subprocess
    import sys

    import up_fast_downward

    driver = Path(up_fast_downward.__file__).parent / "downward" / "fast-downward.py"
    for preference in (0, 1):
        task = planning_task(Episode("e", ("cab_push_point_5",)), preference_space(tiny_config), preference, tiny_config.planner)
        (tmp_path / "d.pddl").write_text(task.domain)
        (tmp_path / "p.pddl").write_text(task.problem)
        subprocess.run([sys.executable, str(driver), "--plan-file", str(tmp_path / "fd_plan"), str(tmp_path / "d.pddl"),
                        str(tmp_path / "p.pddl"), "--search", "astar(blind())"], cwd=tmp_path, capture_output=True, check=True, timeout=120)
        _, fd_cost = parse_plan((tmp_path / "fd_plan").read_text())
        assert fd_cost == SymKPlanner().solve(task, 1, 60).costs[0]


def test_compiled_costs_agree_with_the_feature_code_on_the_whole_space(write_config):
    """The compilation (soft goals, end phase) and prefstudy.planning.features are two implementations
    of the same costs: planner cost = path units + W * scale * sum_n (w_n f_n + |w_n|)."""
    from prefstudy.core.config import load_config

    config = load_config(write_config("episodes:\n  initially_open: [[cab_push_point_6, fridge_push_point]]\n", "full"))
    space = preference_space(config)
    planner = config.planner
    episode = study_episodes(config)[0]
    units = planner.preference_weight * planner.cost_scale
    for p in (0, 8, 13, 18, 26):
        result = SymKPlanner().solve(planning_task(episode, space, p, planner), 2, 120)
        for plan, cost in zip(result.plans, result.costs):
            trajectory = replay(episode, to_habitat_vocabulary(plan))
            path = sum(math.ceil(planner.cost_scale * s.cost - 1e-9) for s in trajectory.steps)
            features = trajectory_features(trajectory)
            weights = space.weights[p]
            preference = sum(w * features[f] + abs(w) for w, f in zip(weights, space.features))
            assert cost == path + round(units * preference), space.label(p)


class _AcceptsEverything:
    """A validator that accepts every plan: what is left is the project's own checks."""

    def validate(self, plan, label="plan"):
        pass


def _corruptions(plan):
    """(what, corrupted plan, what the project's own checks say) for one compiled plan: a dropped
    step (a close_, which the replay alone accepts, where the plan has one), two end-phase steps
    swapped, and a forgo_ turned collect_ (the recorded cost then made to match it, so that only
    the bookkeeping check is left to catch it)."""
    names = [name for name, _ in plan]
    skill = next((i for i, name in enumerate(names) if name.startswith("close_")), names.index("pick"))
    end = names.index("end_phase")
    flipped = next(i for i in range(end + 1, len(plan)) if names[i].startswith("forgo_"))
    rename = ("collect_" + names[flipped].removeprefix("forgo_"), ())
    return [
        ("dropped step", plan[:skill] + plan[skill + 1:], r"recorded cost|step \d+ p(ick|lace)"),
        ("swap", plan[:end + 1] + (plan[end + 2], plan[end + 1]) + plan[end + 3:], "the end phase has"),
        ("forgo_ -> collect_", plan[:flipped] + (rename,) + plan[flipped + 1:], "the end phase has collect_"),
    ]


def test_compiled_plans_pass_and_each_corruption_is_rejected(write_config):
    """Real SymK plans of the default preference space pass the three checks of plan_check;
    a dropped step, a swap and a forgo_ turned collect_ are each rejected, both by the whole
    check and by the project's own checks with a validator that accepts everything."""
    from prefstudy.core.config import load_config
    from prefstudy.planning.compile import soft_goals
    from prefstudy.planning.plan_check import check_compiled_plan, compiled_plan_cost

    config = load_config(write_config("seed: 0\nepisodes:\n  count: 1\nplanner:\n  top_k: 1\n", "onepisode"))
    space = preference_space(config)
    episode = study_episodes(config)[0]
    rejected = []
    for preference in (0, 10, 20):  # plans that forgo operated (0, 20) and open (10) soft goals
        task = planning_task(episode, space, preference, config.planner)
        goals = soft_goals(episode, space, preference, config.planner)
        result = SymKPlanner().solve(task, 1, 120)
        (plan,), (cost,) = result.plans, result.costs
        validator = UPValidator(task.domain, task.problem, result.label)
        check_compiled_plan(task, plan, cost, goals, config.planner, validator, "real plan")
        assert compiled_plan_cost(plan, goals, config.planner) == cost
        with pytest.raises(PlanningError, match=f"recorded cost {cost + 1}, the plan costs {cost}"):
            check_compiled_plan(task, plan, cost + 1, goals, config.planner, validator, "real plan")
        for what, bad, ours in _corruptions(plan):
            claimed = cost if what == "dropped step" else compiled_plan_cost(bad, goals, config.planner)
            with pytest.raises(PlanningError, match="corrupted"):
                check_compiled_plan(task, bad, claimed, goals, config.planner, validator, f"corrupted ({what})")
            with pytest.raises(PlanningError, match=ours):
                check_compiled_plan(task, bad, claimed, goals, config.planner, _AcceptsEverything(), f"corrupted ({what})")
            rejected.append(what)
    assert len(rejected) == 9


def test_the_plan_check_refuses_a_compiled_plan_whose_bookkeeping_is_wrong(tiny_config):
    """A plan whose last soft goal is collected where it was forgone (or the reverse)."""
    tasks, results = _edit_first_plan(tiny_config, _flip_the_last_soft_goal)
    with pytest.raises(PlanningError, match="ep00/p00 plan 1"):
        check_compiled_plans(tasks, results, tiny_config)
