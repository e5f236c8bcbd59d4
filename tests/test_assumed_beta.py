"""The assumed-β table: simulated users answer the page's own questions, and the page's reveal is
scored; the docs' table is the command's output, between its markers."""

import numpy as np
import pytest

from prefstudy.data.users import ChoiceModel
from prefstudy.evaluation.active import QueryPool
from prefstudy.session.assumed_beta import BEGIN, END, assumed_beta_table, simulate_reveals, table_markdown, with_table
from tests.conftest import ROOT


def _pool() -> QueryPool:
    costs = np.random.default_rng(0).normal(size=(40, 27))
    return QueryPool(np.array([[i, i + 1] for i in range(39)]), np.zeros(39, dtype=np.int64), costs)


def test_a_reveal_is_doubtful_exactly_below_the_threshold_and_careful_users_are_found():
    found = simulate_reveals(_pool(), ChoiceModel(0.1, 1.0), 0, 10, 10.0, 10.0, 40, np.random.default_rng(1))
    assert all(r.doubtful == (r.probability < 0.5) for r in found)
    assert np.mean([r.revealed == r.true for r in found]) >= 0.8  # β = 10 users under β = 10: mostly found
    assert not any(r.doubtful for r in simulate_reveals(_pool(), ChoiceModel(0.1, 1.0), 0, 10, 1.0, "random", 20,
                                                        np.random.default_rng(2), threshold=0.0))
    assert all(r.doubtful for r in simulate_reveals(_pool(), ChoiceModel(0.1, 1.0), 0, 10, 1.0, "random", 20,
                                                    np.random.default_rng(2), threshold=1.01))


def test_random_clickers_are_doubted_more_under_a_lower_assumed_beta():
    table = assumed_beta_table(_pool(), ChoiceModel(0.1, 1.0), 0, 10, 60, np.random.default_rng(3), users=("random",),
                               assumed=(10.0, 0.5))
    doubt = dict(zip(table["assumed β"], table["doubtful (%)"]))
    assert doubt["0.5"] > doubt["10"] and list(table.columns)[:3] == ["user β", "assumed β", "sessions"]


def test_the_docs_table_sits_between_its_markers_as_the_command_writes_it():
    document = (ROOT / "docs/study_with_people.md").read_text()
    block = document.split(BEGIN, 1)[1].split(END, 1)[0]
    header = table_markdown(assumed_beta_table(_pool(), ChoiceModel(0.1, 1.0), 0, 2, 1, np.random.default_rng(0))).splitlines()[0]
    assert "python -m prefstudy sessions assumed-beta --config configs/default.yaml" in block and header in block
    assert len([line for line in block.splitlines() if line.startswith("| ")]) == 1 + 12  # the header, 4 users × 3 β
    assert with_table(f"a\n{BEGIN}\nold\n{END}\nz", "new") == f"a\n{BEGIN}\nnew\n{END}\nz"
    with pytest.raises(ValueError, match="END"):
        with_table(f"a {BEGIN} b", "new")
