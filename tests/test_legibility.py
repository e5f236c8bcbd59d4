"""Every figure's text is at least 8 px where a reader meets it: on GitHub (888 px wide) and in
a notebook in JupyterLab at 1366 px; the kitchen that notebook 01 draws is every storyboard's map."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.patches import Rectangle

from prefstudy.evaluation.figures import active_query_figure
from prefstudy.evaluation.kitchen_map import kitchen_figure, receptacle_box
from prefstudy.evaluation.legibility import MIN_TEXT_PX, legibility
from prefstudy.evaluation.paper import paper_scatter_figure
from prefstudy.evaluation.results import split_figure
from prefstudy.evaluation.scaling import COLUMNS, scaling_figure
from prefstudy.evaluation.storyboard import query_figure, storyboard_figure
from prefstudy.evaluation.table import TABLE1_COLUMNS, learned_models
from prefstudy.planning.kitchen import CABS, FRIDGE, RECEPTACLES, START
from prefstudy.planning.trajectory import Step, Trajectory

BETAS = ("none", "10", "1", "0.5")


def _curves() -> pd.DataFrame:
    """Active-query curves as notebook 07 draws them: four matched βs and one misspecified case."""
    rows = []
    for beta, assumed in [*((b, b) for b in BETAS), ("1", "10")]:
        for strategy in ("random", "information_gain", "volume_removal", "disagreement"):
            for q in range(1, 11):
                value = 1 - 0.8 ** q
                rows.append({"metric": "TPR", "beta": beta, "assumed": assumed, "strategy": strategy, "queries": q,
                             "estimate": value, "low": value - 0.01, "high": value + 0.01})
    return pd.DataFrame(rows)


def _readings(count: int) -> dict[str, pd.DataFrame]:
    rng = np.random.default_rng(0)
    models = [*learned_models(TABLE1_COLUMNS), "PR"]
    frame = pd.DataFrame([{"metric": m, "beta_eval": b, "model": model, "paper": rng.random(), "ours": rng.random()}
                          for m in ("TPR", "AOR") for b in BETAS for model in models])
    frame["delta"] = frame.ours - frame.paper
    return {f"reading {k}": frame for k in range(count)}


def _scaling() -> pd.DataFrame:
    rows = []
    for model in ("compositional_distribution_none", "distribution_none", "single_none"):
        for k, (sizes, patience, rate, split) in enumerate([(s, p, r, sp) for s in ("default", "paper") for p in (60, 200)
                                                            for r in (0.01, 0.001) for sp in ("pairs", "headline")][:11]):
            for n in (1125, 4500, 18000):
                rows.append({**dict.fromkeys(COLUMNS, 0), "model": model, "sizes": sizes, "patience": patience, "learning_rate": rate,
                             "split": split, "train sequences": n, "max_epochs": 20, "test TPR none": 0.2 + 0.01 * k,
                             "train TPR none": 0.3 + 0.01 * k})
    return pd.DataFrame(rows)


def _split() -> pd.DataFrame:
    models = [*learned_models(TABLE1_COLUMNS), "PR", "Bayes-optimal"]
    index = pd.MultiIndex.from_tuples([(m, b) for m in models for b in BETAS], names=["model", "beta_eval"])
    table = pd.DataFrame({"pairs_and_preferences": 0.1, "pairs": 0.2}, index=index)
    table["pairs − pairs_and_preferences"] = 0.1
    return table


def _trajectory(length: int) -> Trajectory:
    """A plan that goes back and forth between the fridge and drawer 4, opening and closing."""
    steps = []
    for i in range(length):
        where = (FRIDGE, CABS[0])[i % 2]
        action = ("nav_to_receptacle", (where,)) if i % 3 == 0 else (("open_fridge_by_name" if where == FRIDGE else "open_cab_by_name"),
                                                                      (where,))
        steps.append(Step(action, 1.0, ()))
    return Trajectory("e0", tuple(steps))


FIGURES = {
    "active_queries": lambda: active_query_figure(_curves()),
    "paper_scatter (4 readings)": lambda: paper_scatter_figure(_readings(4)),
    "scaling": lambda: scaling_figure(_scaling()),
    "split_comparison": lambda: split_figure(_split()),
    "storyboard": lambda: storyboard_figure([_trajectory(21), _trajectory(9)], ["a long plan", "a short one"]),
    "queries": lambda: query_figure([(_trajectory(21), _trajectory(9), "Which do you prefer?")]),
    "kitchen": kitchen_figure,
}


@pytest.mark.parametrize("name", FIGURES)
def test_a_figures_text_is_at_least_8_px_on_github_and_in_a_notebook(name):
    fig = FIGURES[name]()
    try:
        seen = legibility(fig)
    finally:
        plt.close(fig)
    where = f"{name}: {seen.smallest_text!r} at {seen.smallest_pt:g} pt in a {seen.width_in:.1f}-in figure"
    assert seen.readme_px() >= MIN_TEXT_PX, f"{where} is {seen.readme_px():.1f} px on GitHub"
    assert seen.notebook_px() >= MIN_TEXT_PX, f"{where} is {seen.notebook_px():.1f} px in a notebook"


def test_the_check_fails_on_five_panels_in_a_row():
    """The layout these figures had: 8-pt ticks in a 15-in figure are below 8 px at 888 px."""
    fig, axes = plt.subplots(1, 5, figsize=(15.5, 3.4))
    for ax in axes:
        ax.plot([1, 10], [0, 1])
        ax.tick_params(labelsize=8)
    fig.tight_layout()
    seen = legibility(fig)
    plt.close(fig)
    assert seen.smallest_pt == 8 and seen.readme_px() < MIN_TEXT_PX and seen.notebook_px() < MIN_TEXT_PX


def test_the_kitchen_figure_draws_the_receptacles_objects_table_and_start():
    fig = kitchen_figure()
    ax = fig.axes[0]
    texts = {t.get_text() for t in ax.texts}
    plt.close(fig)
    assert {"fridge", "4", "5", "6", "7", "table", "start"} <= texts
    assert {"bowl\n(in drawer 5)", "apple\n(in the fridge)", "the bowl's place", "the apple's\nplace"} <= texts
    boxes = [tuple(np.round(p.get_bbox().bounds, 6)) for p in ax.patches if isinstance(p, Rectangle)]
    for r in RECEPTACLES:
        assert tuple(np.round(receptacle_box(r), 6)) in boxes
    start = [line for line in ax.lines if line.get_marker() == "o" and line.get_color() == "#c0392b"]
    assert len(start) == 1


def test_the_storyboards_map_is_the_kitchen_figures_map():
    """The same receptacles, table and labels: one drawing code for both."""
    trajectory = Trajectory("e0", (Step(("nav_to_receptacle", (START,)), 1.0, ()),))
    board = storyboard_figure([trajectory], ["one step"])
    kitchen = kitchen_figure()

    def drawn(ax) -> tuple:
        boxes = sorted(tuple(np.round(p.get_bbox().bounds, 6)) for p in ax.patches if isinstance(p, Rectangle))
        labels = sorted((t.get_text(), t.get_position()) for t in ax.texts if "\n" not in t.get_text() and "place" not in t.get_text())
        return boxes, labels, ax.get_xlim(), ax.get_ylim()

    inset = next(child for ax in board.axes for child in ax.child_axes)
    try:
        assert drawn(inset) == drawn(kitchen.axes[0])
    finally:
        plt.close(board)
        plt.close(kitchen)
