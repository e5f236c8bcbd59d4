"""The paper's Table I as reference data, and the agreement measures (issue 23)."""

import numpy as np
import pytest

from prefstudy.data.calibration import paper_pr
from prefstudy.evaluation.paper import PAPER_MODELS, agreement, agreement_table, paper_table1, spearman, versus_paper


def test_the_reference_table_has_the_papers_96_cells_in_its_layout():
    paper = paper_table1()
    assert len(paper) == 96 and paper.paper.notna().all()
    assert list(dict.fromkeys(paper.model)) == [*PAPER_MODELS, "PR"]
    assert list(dict.fromkeys(zip(paper.metric, paper.beta_eval))) == [(m, b) for m in ("TPR", "AOR") for b in ("none", "10", "1", "0.5")]
    pr = paper[paper.model == "PR"].set_index(["metric", "beta_eval"]).paper
    assert {k: pr[k] for k in pr.index} == paper_pr()  # the PR column the calibration reads
    first = paper.set_index(["metric", "beta_eval", "model"]).paper
    assert first["TPR", "none", "distribution_none"] == 0.72 and first["AOR", "0.5", "noisy_distribution_0.5"] == 0.13


def test_spearman_ranks_with_ties_averaged():
    assert spearman(np.array([1, 2, 3, 4]), np.array([1, 3, 2, 4])) == pytest.approx(0.8)
    assert spearman(np.array([1, 2, 3]), np.array([3, 2, 1])) == pytest.approx(-1.0)
    assert spearman(np.array([1, 1, 2]), np.array([5, 5, 9])) == pytest.approx(1.0)


def test_agreement_over_the_model_cells_only():
    paper = paper_table1()
    cells = paper.rename(columns={"paper": "estimate"}).assign(low=0.0, high=1.0)
    cells.loc[cells.model == "PR", "estimate"] += 0.1
    stats = agreement(versus_paper(cells, paper))
    assert stats["model_cells"] == 88 and stats["spearman_rho"] == 1.0 and stats["mean_abs_delta"] == 0.0
    assert stats["PR_mean_abs_delta"] == pytest.approx(0.1)
    one = versus_paper(cells[cells.model.isin(["single_none", "PR"])], paper)
    assert agreement(one)["model_cells"] == 8
    table = agreement_table({"one model": one, "all": versus_paper(cells, paper)})  # a row per reading, as notebook 06 shows it
    assert list(table.index) == ["one model", "all"] and table.index.name == "reading"
    assert table["model_cells"].tolist() == [8, 88] and table["PR_mean_abs_delta"].tolist() == pytest.approx([0.1, 0.1])


def test_claims_are_read_on_the_papers_own_table():
    """The paper's Table I, read to two decimals, supports 61 of its 63 claims: the noisy
    distribution at beta_train = 1 is not better than the noise-free one at beta_eval = 1 (0.13
    vs 0.13) nor at 0.5 (0.10 vs 0.12)."""
    from prefstudy.evaluation.claims import claims_markdown, evaluate_claims, paper_claims, paper_verdict
    from prefstudy.evaluation.paper import paper_table1

    assert paper_verdict("~", 0.68, 0.69) == "supports" and paper_verdict("~", 0.6, 0.7) == "does not support"
    assert paper_verdict(">=", 0.52, 0.53) == "supports" and paper_verdict(">=", 0.50, 0.53) == "does not support"
    assert paper_verdict(">", 0.13, 0.13) == "does not support" and paper_verdict("<", 0.1, 0.2) == "supports"
    paper = paper_table1()
    rows = paper.rename(columns={"paper": "estimate"}).assign(low=lambda f: f.estimate - 0.001, high=lambda f: f.estimate + 0.001)
    claims = evaluate_claims(rows, paper_claims(), paper)
    unsupported = claims[claims["paper's own table"] == "does not support"]
    assert len(claims) == 63 and list(unsupported["paper's numbers"]) == ["0.13 vs 0.13", "0.10 vs 0.12"]
    assert (unsupported.comparison.str.startswith("noisy_distribution_1 @")).all()
    text = claims_markdown(claims)
    assert "does not support 2 of its 63 claims" in text and text.count("⚠ the paper's table does not support it") == 2


def test_seed_cells_and_claims_across_seeds():
    """A cell's range over seeds; a claim whose verdict differs between seeds is inconclusive."""
    import pandas as pd

    from prefstudy.evaluation.claims import Cell, Claim
    from prefstudy.evaluation.seeds import claims_across_seeds, seed_cells, seed_verdicts, seed_view, seeds_disagree

    def rows(single, distribution):
        return pd.DataFrame([{"model": m, "beta_eval": "none", "metric": "TPR", "estimate": v, "low": v - 0.01, "high": v + 0.01}
                             for m, v in (("single_none", single), ("distribution_none", distribution))])

    by_seed = {0: rows(0.20, 0.30), 1: rows(0.24, 0.10), 2: rows(0.22, 0.32)}
    cells = seed_cells(by_seed)
    assert cells.loc[("single_none", "none"), "range"] == pytest.approx(0.04)
    assert cells.loc[("distribution_none", "none"), "mean"] == pytest.approx(0.24)
    assert seed_view(cells).loc["Single Target† β_train=∅", "β_eval = ∅"] == "0.220 (0.200–0.240)"
    claim = Claim("RQ3", "t", Cell("distribution_none", "none"), ">", Cell("single_none", "none"))
    table = claims_across_seeds(by_seed, [claim])
    assert list(table.iloc[0][["seed 0", "seed 1", "seed 2"]]) == ["holds", "does not hold", "holds"]
    assert table.iloc[0]["across seeds"] == "inconclusive"
    assert seeds_disagree(table) == 1
    assert seed_verdicts(table).loc["holds"].tolist() == [1, 0, 1, 0]  # seeds 0, 1, 2, then across them


def test_the_scaling_study_is_rendered_from_its_committed_csv_where_data_are_absent(isolated, write_config):
    import pandas as pd

    from prefstudy.evaluation.scaling import scaling_figure, write_scaling

    path = write_config("dataset:\n  examples: 60000\n  split: pairs\ntraining:\n  models: [distribution_none]\n", "scaling_x")
    out = isolated / "scaling" / "scaling.csv"
    out.parent.mkdir()
    committed = pd.DataFrame([{"config": name, "model": "distribution_none", "split": "pairs", "M": m, "sizes": "default",
                               "patience": 60, "max_epochs": 6.0, "learning_rate": 0.01, "train sequences": m // 27,
                               "kept epoch": 4.0, "last epoch": 6.0, "test TPR none": 0.2, "test TPR 10": 0.15,
                               "test AOR none": 0.22, "test AOR 10": 0.17, "train TPR none": 0.21, "train TPR 10": 0.16,
                               "code": "0123456789ab"} for name, m in (("scaling_x", 60000), ("scaling_gone", 30000))])
    committed.to_csv(out, index=False)
    table, kept = write_scaling([path], out)
    assert kept == ["scaling_x/distribution_none"]  # no data here: its committed row is kept, and named
    assert list(table.config) == ["scaling_x"]  # a committed row of a config no longer in the study is dropped
    assert out.with_suffix(".png").is_file() and out.with_suffix(".pdf").is_file()
    assert [ax.get_title() for ax in scaling_figure(committed).axes if ax.axison] == ["Distribution† β_train=∅"]  # one panel (and the legend's cell)


def test_the_committed_scaling_csv_is_written_back_byte_identical_without_data(isolated):
    """make reproduce on a fresh clone (no scaling data): every row comes from the committed CSV,
    and the CSV keeps its bytes (6.0000 stays 6.0000), its figure is not redrawn."""
    import shutil

    from prefstudy.evaluation.scaling import SCALING_CONFIGS, SCALING_CSV, write_scaling
    from tests.conftest import ROOT

    out = isolated / "scaling" / "scaling.csv"
    shutil.copytree(SCALING_CSV.parent, out.parent)
    before = {p.name: p.read_bytes() for p in out.parent.iterdir()}
    table, kept = write_scaling(sorted(ROOT.glob(SCALING_CONFIGS)), out)
    assert len(table) == len(kept) == 53 and b",6.0000," in before["scaling.csv"]
    assert {p.name: p.read_bytes() for p in out.parent.iterdir()} == before
    out.with_suffix(".png").unlink()  # a missing figure is drawn again, from the same CSV bytes
    write_scaling(sorted(ROOT.glob(SCALING_CONFIGS)), out)
    assert out.read_bytes() == before["scaling.csv"] and out.with_suffix(".png").is_file()


def test_a_scaling_point_trained_to_fewer_epochs_than_its_line_is_labelled_with_its_cap():
    import pandas as pd

    from prefstudy.evaluation.scaling import COLUMNS, scaling_figure

    rows = [{"config": f"scaling_{m}", "model": "distribution_none", "split": "pairs", "M": m, "sizes": "paper",
             "patience": 200, "max_epochs": cap, "learning_rate": 0.001, "train sequences": m // 27, "test TPR none": 0.5,
             "train TPR none": 0.6} for m, cap in ((30000, 20.0), (120000, 20.0), (480000, 6.0))]
    figure = scaling_figure(pd.DataFrame(rows).reindex(columns=COLUMNS))
    labels = [text.get_text() for text in figure.axes[0].texts]
    assert labels == ["≤ 6 epochs"]  # only the budgeted point, not the two trained to the line's cap
