"""``sessions export`` as an analyst reads it: one row per answer with what the participant saw
(the button pressed) beside the answer in trajectory terms, the browser's decision time, the
session's identity and times; every session left out named with its reason; and the docs'
column dictionary naming exactly the columns written."""

import json
import re
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prefstudy.session import study
from prefstudy.session.export import COLUMNS, EXPORT_COLUMNS, SKIPPED_COLUMNS, skipped_path

ROOT = Path(__file__).resolve().parent.parent
CONSENT_SHA = "c0" * 32
T0 = datetime(2026, 12, 13, 9, 0, tzinfo=timezone.utc)


def candidates(queries: int):
    from prefstudy.evaluation.active import QueryPool

    pairs = np.array([[i, i + 1] for i in range(queries + 2)])
    costs = np.random.default_rng(0).normal(size=(queries + 3, 27))
    return QueryPool(pairs, np.zeros(len(pairs), dtype=np.int64), costs)


def page_session(config, folder: Path, seed: int, sides: list[str], stated: int | None = 4, finish: bool = True):
    """A session written by the page's own :class:`QuerySession` (consent, a click per side,
    the own preference, the reveal, Finish); returns it."""
    from prefstudy.data.users import ChoiceModel
    from prefstudy.session.query import QuerySession

    page = QuerySession(config, candidates(config.dataset.queries), ChoiceModel(0.1, 1.0), 10.0, "information_gain", 0,
                        config.dataset.queries, folder, np.random.default_rng(seed), consent_sha256=CONSENT_SHA)
    page.consent()
    for query, side in enumerate(sides, start=1):
        page.mark_asked()
        page.answer_side(query, side)
    if stated is not None and page.done:
        page.state(stated)
        page.reveal()
        if finish:
            page.finish("partly")
    return page


def add_browser_times(path: Path, times: dict[int, tuple]) -> dict:
    """The browser's ``shown_at`` / ``clicked_at`` of answers (0-based) written into the file, as
    the page records them; an answer not named keeps neither key (an older file's)."""
    data = json.loads(path.read_text())
    for k, (shown, clicked) in times.items():
        data["answers"][k].update(shown_at=shown, clicked_at=clicked)
    path.write_text(json.dumps(data))
    return data


@pytest.fixture
def exported(isolated, monkeypatch, tiny_config):
    """``export(**flags) -> (rows, skipped rows, stderr)`` over the tiny study's sessions folder,
    with this study's pair checks (every test pair of :func:`candidates`)."""
    queries = tiny_config.dataset.queries
    allowed = study.StudyPairs({0: {(k, k + 1) for k in range(queries + 2)}}, 27, queries, queries + 3)
    monkeypatch.setattr(study, "_study_checks", lambda config, folders: (
        None, None, lambda s, path: study.session_problem(s, path, config, allowed)))

    def export(capsys, **flags):
        out, _ = study.export_sessions(tiny_config, isolated / "export" / "sessions.csv", **flags)
        err = capsys.readouterr().err
        return pd.read_csv(out, dtype={"left": "Int64"}), pd.read_csv(skipped_path(out)), err

    from prefstudy.core.artifacts import data_root

    return export, data_root() / tiny_config.name / "sessions", tiny_config


def test_each_row_gives_the_button_pressed_and_the_trajectory_preferred_when_the_sides_are_swapped(exported, capsys):
    export, folder, config = exported
    sides = ["left", "right", "none", "left", "right", "left", "right", "left", "none", "right"][: config.dataset.queries]
    page = page_session(config, folder, 1, sides)
    path = folder / f"{page.session.session_id}.json"
    shown = [T0 + timedelta(seconds=20 * k) for k in range(len(sides))]
    data = add_browser_times(path, {k: (shown[k].isoformat().replace("+00:00", "Z"),
                                        (shown[k] + timedelta(seconds=1.5 + k)).isoformat().replace("+00:00", "Z"))
                                    for k in range(len(sides) - 2)}
                             | {len(sides) - 2: (shown[-2].isoformat(), None)})  # no click time
    rows, skipped, err = export(capsys)
    assert list(rows.columns) == EXPORT_COLUMNS and len(rows) == len(sides) and skipped.empty and err == ""
    assert rows.button.tolist() == [{"left": "A", "right": "B", "none": "none"}[s] for s in sides]  # as the participant saw them
    for row, answer, side in zip(rows.itertuples(), data["answers"], sides):
        a, b = answer["pair"]
        seen = (answer["left"], b if answer["left"] == a else a)
        assert (row.left, row.right) == seen
        assert pd.isna(row.preferred) if side == "none" else row.preferred == seen[side == "right"]
        assert row.answer == answer["answer"] and row.asked_at == answer["asked_at"] and row.answered_at == answer["answered_at"]
        assert row.robot_map == answer["robot_map"]["exact_posterior_map"] and pd.isna(row.robot_model)
    swapped = rows[rows.left == rows.B]
    assert len(swapped) and (swapped.button != swapped.answer)[swapped.button != "none"].all()  # letters differ where B was on the left
    assert rows.decision_s.tolist()[:-2] == pytest.approx([1.5 + k for k in range(len(sides) - 2)])
    assert rows.decision_s.iloc[-2:].isna().all() and rows.shown_at.iloc[-1:].isna().all()  # a missing time: an empty cell
    for key in ("page_version", "consent_sha256", "started_at", "consented_at", "stated_at", "revealed_at", "finished_at",
                "stated_preference", "revealed_preference", "reveal_answer"):
        assert (rows[key] == data[key]).all(), key
    assert rows.consent_sha256.iloc[0] == CONSENT_SHA and rows.reveal_answer.iloc[0] == "partly"
    assert (rows.study_sha256 == study.study_sha256(config)).all() and rows.complete.all()


def test_every_session_left_out_is_named_with_its_reason_on_the_terminal_and_beside_the_export(exported, capsys):
    export, folder, config = exported
    queries = config.dataset.queries
    kept = page_session(config, folder, 2, ["left"] * queries)
    stopped = page_session(config, folder, 3, ["right"] * 3)
    unstated = page_session(config, folder, 4, ["none"] * queries, stated=None)
    other = page_session(config, folder, 5, ["left"] * queries)
    foreign = folder / f"{other.session.session_id}.json"
    foreign.write_text(foreign.read_text().replace(study.study_sha256(config), "0" * 64))
    broken = folder / "20261213T000000-000000ff.json"
    broken.write_text("{not json")
    experimenter = page_session(config, folder, 6, ["left"] * queries)
    mine = folder / f"{experimenter.session.session_id}.json"
    mine.write_text(mine.read_text().replace('"mode": "participant"', '"mode": "experimenter"'))
    rows, skipped, err = export(capsys)
    assert rows.session.unique().tolist() == [kept.session.session_id]
    reasons = dict(zip(skipped.session, zip(skipped.reason, skipped.detail)))
    assert list(skipped.columns) == SKIPPED_COLUMNS and len(skipped) == 5
    assert reasons[stopped.session.session_id] == ("incomplete", "3 of 10 answers; --include-incomplete exports it")
    assert reasons[unstated.session.session_id][1].startswith("every answer, but no stated preference")
    assert reasons[other.session.session_id][0] == "refused" and "belongs to another study" in reasons[other.session.session_id][1]
    assert reasons[broken.stem][0] == "refused" and "not a readable session file" in reasons[broken.stem][1]
    assert reasons[experimenter.session.session_id][0] == "experimenter"
    assert set(skipped.file) == {str(folder / f"{s}.json") for s in reasons}
    lines = [line for line in err.splitlines() if line.startswith("skipped ")]
    assert len(lines) == 5 and all(re.match(rf"skipped {re.escape(str(folder))}/\S+\.json: (refused|incomplete|experimenter): ", line)
                                   for line in lines)
    assert "Traceback" not in err
    rows, skipped, _ = export(capsys, include_incomplete=True, include_experimenter=True)
    assert set(skipped.reason) == {"refused"} and rows.session.nunique() == 4


def test_a_browser_time_that_cannot_be_read_refuses_its_session_naming_the_file_and_the_key(exported, capsys):
    export, folder, config = exported
    paths = []
    for seed, shown in ((7, "yesterday"), (8, "2026-12-13T09:00:00")):  # unreadable; no zone (another clock)
        page = page_session(config, folder, seed, ["left"] * config.dataset.queries)
        paths.append(folder / f"{page.session.session_id}.json")
        add_browser_times(paths[-1], {0: (shown, "2026-12-13T09:00:01Z")})
    rows, skipped, err = export(capsys)
    assert rows.empty and sorted(skipped.file.tolist()) == sorted(str(p) for p in paths)
    for path in paths:
        assert f"skipped {path}: refused: key 'answers[0].shown_at'" in err, err


def test_the_docs_column_dictionary_names_exactly_the_columns_written():
    text = (ROOT / "docs/study_with_people.md").read_text()
    section = text[text.index("### The export's columns"):]
    table = section[: section.index("\n\n", section.index("| column"))]
    names = re.findall(r"^\| `([^`]+)` \|", table, flags=re.M)
    assert names == EXPORT_COLUMNS
    for column, line in zip(COLUMNS, [line for line in table.splitlines() if line.startswith("| `")]):
        assert column.unit in line, column.name  # the unit the code states is the one the docs state
    export = text[text.index("**Export**"):text.index("### The export's columns")]
    assert all(f"`{name}`" in export for name in SKIPPED_COLUMNS)  # the companion CSV's columns, named where it is told
