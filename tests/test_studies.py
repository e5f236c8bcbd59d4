"""The committed Table I studies read back for notebook 10 (prefstudy.evaluation.studies)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prefstudy.core.errors import ArtifactError
from prefstudy.evaluation import studies
from prefstudy.evaluation.claims import evaluate_claims, paper_claims

COMMITTED = studies.read_table1_csv(studies.Path("figures/default/table1.csv"))


def _write_seed(root, seed: int, shift: float, drop: tuple[str, ...] = ()) -> None:
    cells = COMMITTED.copy()
    cells["estimate"] = cells.estimate + shift
    cells.loc[cells.model.isin(drop), ["estimate", "low", "high"]] = np.nan
    folder = root / f"table1_pairs_m9k_s{seed}"
    folder.mkdir(parents=True)
    cells.to_csv(folder / "table1.csv", index=False)


def test_seeds_are_grouped_and_averaged_with_their_spread(tmp_path):
    _write_seed(tmp_path, 0, 0.0)
    _write_seed(tmp_path, 1, 0.1, drop=("single_1",))
    (tmp_path / "table1_notastudy").mkdir()  # no _s<seed>: not a study
    (tmp_path / "table1_notastudy" / "table1.csv").write_text("x\n")
    (found,) = studies.find_table1_studies(tmp_path)
    assert found.name == "table1_pairs_m9k" and list(found.cells_by_seed) == [0, 1]
    assert found.models_trained() == {0: 11, 1: 10}
    cells = studies.seed_mean_cells(found).set_index(["metric", "beta_eval", "model"])
    base = COMMITTED.set_index(["metric", "beta_eval", "model"])
    two = cells.loc[("TPR", "none", "single_none")]
    assert two.seeds == 2 and two.estimate == pytest.approx(base.loc[("TPR", "none", "single_none")].estimate + 0.05)
    assert (two.low, two.high) == pytest.approx((base.loc[("TPR", "none", "single_none")].estimate,
                                                 base.loc[("TPR", "none", "single_none")].estimate + 0.1))
    one = cells.loc[("TPR", "none", "single_1")]  # one seed: its own interval over test sequences
    assert one.seeds == 1 and (one.low, one.high) == pytest.approx(tuple(base.loc[("TPR", "none", "single_1"), ["low", "high"]]))


def test_a_claim_on_an_untrained_cell_is_not_evaluated(tmp_path):
    _write_seed(tmp_path, 0, 0.0, drop=("single_none",))
    (found,) = studies.find_table1_studies(tmp_path)
    verdicts = studies.study_claims(found)
    full = evaluate_claims(COMMITTED, paper_claims())
    uses = [c.left.model == "single_none" or c.right.model == "single_none" for c in paper_claims()]
    assert set(verdicts["across seeds"][uses]) == {"not evaluated"}
    assert list(verdicts["across seeds"][[not u for u in uses]]) == list(full.verdict[[not u for u in uses]])


def test_the_paper_supports_61_of_its_63_claims_in_the_counts():
    counts = studies.claim_counts({"default": evaluate_claims(COMMITTED, paper_claims()).verdict})
    assert counts["the paper's own table"].to_dict() == {"holds": 61, "does not hold": 2, "inconclusive": 0}
    assert counts["default"].sum() == 63


def test_a_table1_csv_without_a_column_is_one_line_naming_it(tmp_path):
    path = tmp_path / "table1.csv"
    COMMITTED.drop(columns=["high"]).to_csv(path, index=False)
    with pytest.raises(ArtifactError, match=r"table1.csv: column 'high' is missing"):
        studies.read_table1_csv(path)
    path.write_text("")
    with pytest.raises(ArtifactError, match=r"cannot be read as Table I"):
        studies.read_table1_csv(path)


def test_the_committed_studies_read_as_their_files_say():
    found = studies.find_table1_studies(studies.Path("figures"))
    assert {s.name for s in found} >= {"table1_pairs_m120k"}
    for study in found:
        for seed, (path, digest) in study.files.items():
            assert Path(path) == Path("figures") / f"{study.name}_s{seed}" / "table1.csv"
            assert digest == hashlib.sha256(Path(path).read_bytes()).hexdigest()
            raw = pd.read_csv(path)
            cells = study.cells_by_seed[seed]
            assert len(cells) == len(raw) and np.allclose(cells.estimate, raw.estimate, equal_nan=True)
            trained = raw[raw.model.isin(studies.PAPER_MODELS) & raw.estimate.notna()].model.nunique()
            assert study.models_trained()[seed] == trained
