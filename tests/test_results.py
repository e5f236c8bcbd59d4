import pandas as pd

from prefstudy.evaluation.claims import Cell, Claim, evaluate_claims, paper_claims, verdict
from prefstudy.evaluation.table import PAPER_LEVELS, table1_cells, table1_latex, table1_markdown
from tests.conftest import ROOT


def rows(values):
    return pd.DataFrame([{"model": m, "beta_eval": b, "metric": "TPR", "estimate": e, "low": e - h, "high": e + h, "n": 10}
                         for (m, b), (e, h) in values.items()])


def test_claim_evaluator_reads_the_right_cells():
    table = rows({("PR", "none"): (0.9, 0.01), ("single_none", "none"): (0.5, 0.01), ("distribution_none", "none"): (0.89, 0.05),
                  ("single_10", "10"): (0.6, 0.01), ("PR", "10"): (0.3, 0.01)})
    claims = paper_claims()
    result = evaluate_claims(table, claims).set_index("comparison").verdict
    assert result["single_none @ β_eval=none (TPR) < PR @ β_eval=none (TPR)"] == "holds"
    assert result["distribution_none @ β_eval=none (TPR) < PR @ β_eval=none (TPR)"] == "inconclusive"
    assert result["single_10 @ β_eval=10 (TPR) >= PR @ β_eval=10 (TPR)"] == "holds"
    assert result["single_1 @ β_eval=1 (TPR) >= PR @ β_eval=1 (TPR)"] == "not evaluated"
    swapped = rows({("PR", "none"): (0.5, 0.01), ("single_none", "none"): (0.9, 0.01)})
    one = [Claim("RQ1", "x", Cell("single_none", "none"), "<", Cell("PR", "none"))]
    assert evaluate_claims(swapped, one).verdict.tolist() == ["does not hold"]


def test_verdict_relations():
    hi, lo, mid = (0.8, 0.75, 0.85), (0.2, 0.15, 0.25), (0.78, 0.7, 0.9)
    assert verdict(">", hi, lo) == "holds" and verdict(">", lo, hi) == "does not hold" and verdict(">", hi, mid) == "inconclusive"
    assert verdict("<", lo, hi) == "holds"
    assert verdict(">=", hi, mid) == "holds" and verdict(">=", lo, hi) == "does not hold"
    assert verdict("~", hi, mid) == "holds" and verdict("~", hi, lo) == "does not hold"


def test_table1_layout_has_the_papers_rows_and_columns():
    table = rows({("PR", "none"): (0.9, 0.01), ("single_10", "0.5"): (0.25, 0.02)})
    assert len(table1_cells(table)) == 4 * 9  # the levels of the rows, ∅ and 0.5: 2 + 2 + 1 models and 4 baselines
    cells = table1_cells(table, levels=PAPER_LEVELS)
    assert len(cells) == 8 * 15 and sorted(cells.row.unique()) == list(range(1, 9))
    markdown = table1_markdown(cells)
    assert "| TPR | ∅ |" in markdown and "0.900 [0.890, 0.910]" in markdown and "(8) |" in markdown
    latex = table1_latex(cells)
    assert latex.count("\\cmidrule") == 7 and "\\beta_{eval}=\\emptyset" in latex and "\\bottomrule" in latex


def test_readme_embeds_the_default_table_verbatim():
    table = (ROOT / "figures/default/table1.md").read_text()
    assert table.strip() in (ROOT / "README.md").read_text()


def test_beta_labels_are_ordered_spelled_and_coloured_from_the_levels_given():
    from prefstudy.evaluation.figures import beta_colours
    from prefstudy.evaluation.table import beta_md, beta_order, beta_tex, table1_columns

    assert beta_order(["0.5", "none", "10", "N/A", "1", "10"]) == ["none", "10", "1", "0.5", "N/A"]
    assert beta_order(["2", "20", "none"]) == ["none", "20", "2"]
    assert [beta_md(b) for b in ("none", "20", "N/A")] == ["∅", "20", "N/A"]
    assert [beta_tex(b) for b in ("none", "0.5", "N/A")] == [r"$\emptyset$", "$0.5$", "N/A"]
    assert beta_colours(PAPER_LEVELS) == {"none": "#222222", "10": "#1f77b4", "1": "#ff7f0e", "0.5": "#2ca02c"}
    assert list(beta_colours(["2", "none", "20"])) == ["none", "20", "2"]
    noisy = [c for c in table1_columns(["none", "20", "2"]) if c[0].startswith("Noisy")]
    assert noisy == [("Noisy Distribution‡", "20", "noisy_distribution_20"), ("Noisy Distribution‡", "2", "noisy_distribution_2")]


def test_model_rows_write_table_one_labels_on_the_model_level_only():
    """A table's models get Table I's labels; a query count or a β beside them stays as it is."""
    import pandas as pd

    from prefstudy.evaluation.table import model_rows

    table = pd.DataFrame({"TPR": [0.5, 0.7]},
                         index=pd.MultiIndex.from_tuples([("single_none", 1), ("PR", 2)], names=["model", "queries"]))
    assert list(model_rows(table).index) == [("Single Target† β_train=∅", 1), ("PR", 2)]
    assert list(model_rows(pd.DataFrame({"TPR": [0.1]}, index=["distribution_10"])).index) == ["Distribution† β_train=10"]


def test_the_learned_table_names_models_by_their_labels_per_strategy_and_queries():
    """Notebook 07's learned table: one row per (labelled model, strategy, queries), a column per users' β."""
    import pandas as pd

    from prefstudy.evaluation.active_report import learned_table

    rows = pd.DataFrame({"model": ["single_none"] * 2, "strategy": ["random"] * 2, "queries": [1, 1], "beta": ["none", "10"],
                         "TPR": [0.25, 0.5]})
    table = learned_table(rows)
    assert list(table.index) == [("Single Target† β_train=∅", "random", 1)] and table.shape == (1, 2)
