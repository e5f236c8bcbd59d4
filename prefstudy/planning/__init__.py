"""Planning (notebooks 01-02): the symbolic kitchen, preferences as PDDL3 soft constraints, their
compilation, the top-k planner, plan validation and the trajectory pool."""
