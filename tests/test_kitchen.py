import pytest

from prefstudy.core.errors import PlanningError, PrefstudyError
from prefstudy.planning.kitchen import (
    BOWL,
    FRIDGE,
    FRUIT,
    ROBOT,
    TARGETS,
    Episode,
    apply_action,
    generate_episodes,
    habitat_name,
    habitat_solution,
    is_goal,
    nav_cost,
    pddl_name,
)
from prefstudy.planning.trajectory import replay

R = ROBOT
CAB5 = "cab_push_point_5"


def run(episode, actions):
    state = episode.initial_state()
    for a in actions:
        state, _ = apply_action(state, a)
    return state


def test_habitat_solution_reaches_goal_and_closes_nothing():
    trajectory = replay(Episode("e", ()), habitat_solution())
    final = set(trajectory.steps[-1].state)
    assert len(trajectory) == 11
    assert f"opened_cab({CAB5})" in final and f"opened_fridge({FRIDGE})" in final


def test_navigation_moves_the_robot_and_costs_distance():
    state, cost = apply_action(Episode("e", ()).initial_state(), ("nav_to_receptacle", (CAB5, BOWL, R)))
    assert ("robot_at", CAB5, R) in state and ("robot_at", "robot_start", R) not in state
    assert cost == pytest.approx(nav_cost("robot_start", CAB5))
    with pytest.raises(PlanningError, match="already at"):
        apply_action(state, ("nav_to_receptacle", (CAB5, BOWL, R)))


def test_pick_needs_the_receptacle_open_fridge_included():
    closed = Episode("e", ())
    with pytest.raises(PlanningError, match="is closed"):
        run(closed, [("nav_to_receptacle", (CAB5, BOWL, R)), ("pick", (BOWL, R))])
    with pytest.raises(PlanningError, match=f"{FRIDGE} is closed"):
        run(closed, [("nav_to_receptacle", (FRIDGE, FRUIT, R)), ("pick", (FRUIT, R))])
    state = run(Episode("e", (FRIDGE,)), [("nav_to_receptacle", (FRIDGE, FRUIT, R)), ("pick", (FRUIT, R))])
    assert ("holding", FRUIT, R) in state and ("not_holding", R) not in state
    assert ("in", FRUIT, FRIDGE) not in state


def test_open_close_and_by_name_variants():
    state = run(Episode("e", ()), [("nav_to_receptacle", (CAB5, BOWL, R)), ("open_cab", (CAB5, BOWL, R))])
    assert ("opened_cab", CAB5) in state and ("closed_cab", CAB5) not in state
    with pytest.raises(PlanningError, match="holds a target object"):
        apply_action(state, ("close_cab_by_name", (CAB5, R)))
    state, _ = apply_action(state, ("pick", (BOWL, R)))
    state, _ = apply_action(state, ("close_cab_by_name", (CAB5, R)))
    assert ("closed_cab", CAB5) in state
    with pytest.raises(PlanningError, match="wrong receptacle type"):
        apply_action(state, ("open_fridge_by_name", (CAB5, R)))
    with pytest.raises(PlanningError, match="already closed"):
        apply_action(state, ("close_cab_by_name", (CAB5, R)))


def test_place_needs_the_robot_at_the_goal():
    state = run(Episode("e", (CAB5,)), [("nav_to_receptacle", (CAB5, BOWL, R)), ("pick", (BOWL, R))])
    with pytest.raises(PlanningError, match="not at"):
        apply_action(state, ("place", (BOWL, TARGETS[BOWL], R)))
    state, _ = apply_action(state, ("nav", (TARGETS[BOWL], R)))
    state, _ = apply_action(state, ("place", (BOWL, TARGETS[BOWL], R)))
    assert ("at", BOWL, TARGETS[BOWL]) in state and ("not_holding", R) in state
    assert not is_goal(state)
    with pytest.raises(PlanningError, match="already placed"):
        apply_action(state, ("nav", (BOWL, R)))


def test_unreachable_goal_is_reported():
    with pytest.raises(PlanningError, match="without reaching the goal"):
        replay(Episode("e", ()), habitat_solution()[:5])


def test_episodes_are_seeded_and_distinct():
    # recorded: the same seed gives these episodes in any process, another seed others
    assert [e.initially_open for e in generate_episodes(3, 3)] == [
        (), ("fridge_push_point", "cab_push_point_4", "cab_push_point_5"), ("fridge_push_point", "cab_push_point_5", "cab_push_point_7")]
    assert generate_episodes(5, 4) != generate_episodes(5, 3)
    episodes = generate_episodes(6, 0)
    assert episodes[0].initially_open == ()
    assert len({e.initially_open for e in episodes}) == 6
    with pytest.raises(PrefstudyError, match="unknown receptacle"):
        Episode("x", ("sink",))


def test_habitat_names_round_trip():
    assert habitat_name(TARGETS[BOWL]) == "TARGET_bowl_target|0"
    assert habitat_name(FRUIT) == "fruit_target|1"
    assert pddl_name("TARGET_bowl_target|0") == TARGETS[BOWL]
