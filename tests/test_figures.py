"""The figures and tables as a reader meets them: files at print resolution with a vector copy,
storyboards whose marks never overlap, one number format, excerpts cut at s-expressions."""

import struct

import numpy as np
import pandas as pd
import pytest

from prefstudy.chain.notebook import frame_html, summary_text
from prefstudy.data.targets import distinct_pmf_examples
from prefstudy.evaluation.figures import PNG_DPI, save_figure
from prefstudy.evaluation.kitchen_map import map_labels
from prefstudy.evaluation.results import seen_unseen
from prefstudy.evaluation.storyboard import place_markers, state_words
from prefstudy.evaluation.table import beta_columns, number, table1_cells, table1_html
from prefstudy.planning.domain_files import pddl_excerpt
from prefstudy.planning.kitchen import CABS, FRIDGE, START
from tests.conftest import ROOT

SCREENSHOTS = {"notebook06_table1.png", "query_session.png", "query_session_final.png"}  # browser screenshots, not matplotlib figures


def png_dpi(path) -> float:
    """The resolution a PNG's pHYs chunk records (pixels per metre -> dots per inch)."""
    data = path.read_bytes()
    position = 8
    while position < len(data):
        length, kind = struct.unpack(">I4s", data[position:position + 8])
        if kind == b"pHYs":
            x, _, unit = struct.unpack(">IIB", data[position + 8:position + 17])
            assert unit == 1, f"{path.name}: pHYs unit is not the metre"
            return x * 0.0254
        position += 12 + length
    raise AssertionError(f"{path.name}: no pHYs chunk")


def test_save_figure_writes_a_print_png_and_a_pdf(tmp_path):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 1))
    ax.plot([0, 1], [0, 1])
    save_figure(fig, tmp_path / "line.png")
    assert round(png_dpi(tmp_path / "line.png")) == PNG_DPI
    assert (tmp_path / "line.pdf").read_bytes().startswith(b"%PDF")
    first = (tmp_path / "line.pdf").read_bytes()
    save_figure(fig, tmp_path / "line.png")
    assert (tmp_path / "line.pdf").read_bytes() == first  # fixed metadata: the same bytes


@pytest.mark.parametrize("png", sorted(p.name for p in (ROOT / "figures/default").glob("*.png") if p.name not in SCREENSHOTS))
def test_every_committed_figure_is_print_ready(png):
    path = ROOT / "figures/default" / png
    assert round(png_dpi(path)) >= 200, f"{png}: {png_dpi(path):.0f} dpi"  # pHYs holds whole pixels per metre
    assert path.with_suffix(".pdf").is_file(), f"{png}: no PDF beside it"


def test_storyboard_markers_never_overlap_each_other_or_a_label():
    places = [FRIDGE] * 6 + [CABS[0]] * 5 + [CABS[1]] * 5 + [START] * 3
    spots = place_markers(places, radius=0.17)
    for i, a in enumerate(spots):
        for b in spots[i + 1:]:
            assert np.hypot(*(a - b)) >= 0.34 - 1e-9
        for label in map_labels().values():
            assert np.hypot(*(a - np.array(label))) >= 0.17 + 0.16 - 1e-9
    assert [tuple(s) for s in place_markers(places)] == [tuple(s) for s in spots]  # the same plan, the same drawing


def test_state_words_name_what_is_open():
    from prefstudy.planning.trajectory import Step, Trajectory

    first = Step(("nav_to_receptacle", (CABS[0],)), 1.0, (f"opened_cab({CABS[0]})", f"opened_cab({CABS[1]})"))
    close = Step(("close_cab_by_name", (CABS[0],)), 0.0, (f"opened_cab({CABS[1]})",))
    trajectory = Trajectory("e0", (first, close))
    assert state_words(trajectory, True) == "Before: drawers 4 and 5 are open"
    assert state_words(trajectory, False) == "After: drawer 5 is open"


def test_pddl_excerpt_cuts_between_expressions_and_counts_the_rest():
    text = "(define (problem p) (:constraints (and (preference a (x)) (preference b (y)) (preference c (z)))) (:goal z))"
    cut = pddl_excerpt(text, "(:constraints", 60)
    assert cut.endswith("(preference b (y))\n  … 1 more")
    assert cut.count("(") == cut.count(")") + 2  # only the enclosing (:constraints and (and stay open
    whole = "(:constraints (and (preference a (x)) (preference b (y)) (preference c (z)))) (:goal z)"
    assert pddl_excerpt(text, "(:constraints", 1000) == whole  # up to the end of the enclosing (define …)


def test_distinct_pmf_examples_skip_one_hot_and_repeated_targets():
    heads = [np.array([[1, 0], [0.5, 0.5], [0.5, 0.5], [0.25, 0.75]])]
    sizes = np.array([1, 2, 2, 4])
    assert distinct_pmf_examples(heads, sizes, 3).tolist() == [1, 3]


def test_one_number_format_and_one_beta_order():
    assert number(0.1165) == "0.117" and number(float("nan")) == "--"
    table = pd.DataFrame({"0.5": [1.0], "none": [2.0], "10": [3.0], "1": [4.0]})
    assert list(beta_columns(table).columns) == ["∅", "10", "1", "0.5"]
    html = frame_html(pd.DataFrame({"model": ["PR"], "TPR": [0.1165]}))
    assert "0.117" in html and "<th>0</th>" not in html  # no 0, 1, 2 index beside the table's own key


def test_summary_text_is_one_line_per_key():
    assert summary_text({"TPR_after": {"a": 0.5, "b": 1}, "n": 3}) == "TPR after  a = 0.5 · b = 1\nn          3"


def test_seen_unseen_says_so_when_no_test_preference_was_seen():
    rows = pd.DataFrame({"model": ["m", "m"], "beta_eval": ["none", "none"], "metric": ["TPR seen", "TPR unseen"],
                         "estimate": [np.nan, 0.2]})
    said = seen_unseen(rows)
    assert isinstance(said, str) and said.startswith("No test preference occurs in training under this split")
    assert "*TPR unseen* equals TPR" in said and "*TPR seen* is undefined" in said
    seen = seen_unseen(rows.assign(estimate=[0.4, 0.2]))  # a seen test preference: the table, not the sentence
    assert not isinstance(seen, str) and seen.loc["m"].tolist() == [0.4, 0.2]


def test_table1_html_has_every_cell_and_its_interval():
    rows = pd.DataFrame([{"model": "PR", "beta_eval": b, "metric": m, "estimate": 0.5, "low": 0.4, "high": 0.6, "n": 10}
                         for b in ("none", "10", "1", "0.5") for m in ("TPR", "AOR")])
    html = table1_html(table1_cells(rows), "TPR")
    assert html.count(">0.40–0.60</small>") == 4 and html.count("<td") >= 4 * 15


def test_beta_labels_write_none_as_the_empty_set():
    from prefstudy.evaluation.table import beta_labels

    frame = beta_labels(pd.DataFrame({"β (users)": ["none", "10"], "TPR none": [0.5, 0.6], "n": [1, 2]}))
    assert list(frame.columns) == ["β (users)", "TPR ∅", "n"] and frame["β (users)"].tolist() == ["∅", "10"]


def test_a_pmf_figure_of_no_examples_says_so():
    from prefstudy.evaluation.figures import pmf_figure

    fig = pmf_figure([np.zeros((0, 3))], ["head"], [("a", "b", "c")], [])
    assert "one-hot" in fig.axes[0].texts[0].get_text()


def test_a_loss_point_averaging_fewer_steps_is_drawn_hollow():
    """The epoch cap can end the last averaging window early: that point is noisier, not worse,
    and is drawn hollow (with its legend entry); a curve of full windows has no hollow point."""
    from types import SimpleNamespace

    from prefstudy.evaluation.figures import loss_curve_figure

    def hollow_points(steps: list[int]) -> list[float]:
        history = pd.DataFrame({"step": steps, "epoch": np.array(steps) / 8, "train_loss": np.linspace(3, 1, len(steps)),
                                "val_loss": np.linspace(3.5, 3, len(steps))})
        kept = SimpleNamespace(epoch=1.0, val_loss=3.2)
        fig = loss_curve_figure({"bs256_lr0.01": history}, SimpleNamespace(point=SimpleNamespace(tag="bs256_lr0.01"), kept={"loss": kept}),
                                "distribution_none", "loss")
        lines = [line for line in fig.axes[0].get_lines() if line.get_marker() == "o" and line.get_markerfacecolor() == "white"]
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert ("mean of fewer steps (noisier)" in labels) == bool(lines)
        return [x for line in lines for x in line.get_xdata()]

    assert hollow_points([4, 8, 12, 16, 18]) == [18 / 8]
    assert hollow_points([4, 8, 12, 16, 20]) == []
