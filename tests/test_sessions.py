"""The session file and the loader (issue 15): sessions of people as a dataset split."""

import json
import re

import numpy as np
import pytest

from prefstudy.core.errors import ArtifactError
from prefstudy.session.files import Session, load_sessions, read_session, save_session, session_path


def session(session_id, answers, complete, stated=None):
    return Session(session_id, "default", "abc", "0.1", 10.0, "random", 0, 3, "2026-12-13T00:00:00+00:00",
                   [{"query": k + 1, "pair": list(pair), "answer": answer, "asked_at": "t", "answered_at": "t"}
                    for k, (pair, answer) in enumerate(answers)], complete, stated)


def test_a_saved_session_reads_back_whole(tmp_path):
    original = session("20261213T000000-0000000a", [((1, 2), "A"), ((3, 4), "none")], False)
    path = save_session(tmp_path, original)
    assert path == tmp_path / "20261213T000000-0000000a.json" and json.loads(path.read_text())["format"] == 1
    assert read_session(path) == original


def test_the_loader_gives_a_split_of_complete_sessions_and_names_incomplete_ones(tmp_path):
    save_session(tmp_path, session("20261213T000000-00000001", [((1, 2), "A"), ((3, 4), "B"), ((5, 6), "none")], True, 4))
    save_session(tmp_path, session("20261213T000000-00000002", [((1, 2), "B")], False))
    save_session(tmp_path, session("20261213T000000-00000003", [((7, 8), "B"), ((3, 4), "A"), ((1, 2), "A")], True))
    sessions = load_sessions(tmp_path, 3)
    split = sessions.split
    assert sessions.incomplete == ("20261213T000000-00000002",) and len(sessions.sessions) == 3
    assert split.queries.shape == (2, 3, 2) and split.example_queries().tolist()[0] == [[1, 2], [3, 4], [5, 6]]
    assert split.choices(None).tolist() == [[0, 1, 2], [1, 0, 0]]  # A, B, none codes of prefstudy.data.users
    assert split.example_preference.tolist() == [4, -1] and split.preferences.tolist() == [4]
    assert len(load_sessions(tmp_path / "none_yet", 3).split) == 0


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("strategy"), "'strategy'"), (lambda d: d.update(format=2), "'format'"),
    (lambda d: d["answers"][0].update(answer="C"), "'answers[0]'"),
    (lambda d: d["answers"][0].update(pair=[-1, -2]), "'answers[0]'"),  # numpy would wrap these to the last trajectories
    (lambda d: d["answers"][0].update(pair=[1.0, 2]), "'answers[0]'"),
    (lambda d: d["answers"][0].update(pair=["1", "2"]), "'answers[0]'"),
    (lambda d: d.update(answers={"0": 1}), "'answers'"),
    (lambda d: d.update(assumed_beta=-10), "'assumed_beta'"),
    (lambda d: d.update(stated_preference="x"), "'stated_preference'"),
    (lambda d: d.update(episode=-1), "'episode'"),
    (lambda d: d.update(queries_total=0), "'queries_total'"),
])
def test_a_damaged_session_file_names_the_file_and_the_key(tmp_path, edit, key):
    path = save_session(tmp_path, session("20261213T000000-0000000b", [((1, 2), "A")], False))
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(ArtifactError, match=f"{path.name}: .*{re.escape(key)}"):
        read_session(path)


def test_a_session_that_cannot_be_written_is_a_clear_error(tmp_path):
    (tmp_path / "sessions").write_text("a file, not a folder")
    with pytest.raises(ArtifactError, match="the session cannot be saved"):
        save_session(tmp_path / "sessions", session("20261213T000000-0000000c", [], False))
    with pytest.raises(ArtifactError, match="not a session id"):
        session_path(tmp_path, "../../etc/passwd")


def test_a_query_session_records_one_answer_per_query_and_resumes(tmp_path):
    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.query import QuerySession

    costs = np.random.default_rng(0).normal(size=(12, 27))
    pairs = np.array([[i, i + 1] for i in range(11)])
    candidates = QueryPool(pairs, np.zeros(11, dtype=np.int64), costs)
    kwargs = {"candidates": candidates, "choice": ChoiceModel(0.1, 1.0), "assumed_beta": 10.0, "strategy": "information_gain",
              "episode": 0, "queries": 4, "folder": tmp_path, "rng": np.random.default_rng(1)}
    first = QuerySession(StudyConfig(name="t"), **kwargs)
    assert first.answer(1, "A") and not first.answer(1, "A")  # the second click on query 1 records nothing
    assert first.answer(2, "B")
    saved = read_session(session_path(tmp_path, first.session.session_id))
    assert len(saved.answers) == 2 and not saved.complete
    resumed = QuerySession(StudyConfig(name="t"), **{**kwargs, "rng": np.random.default_rng(2)}, resume=saved)
    assert np.allclose(resumed.posterior, first.posterior) and resumed.current == first.current
    assert resumed.answer(3, "none") and resumed.answer(4, "A") and resumed.done
    assert read_session(session_path(tmp_path, first.session.session_id)).complete


def test_sessions_that_do_not_belong_to_the_study_are_refused_and_listed(tmp_path, tiny_config):
    from prefstudy.session.files import config_sha256, session_problem

    def saved(session_id, **fields):
        original = session(session_id, [((1, 2), "A"), ((3, 4), "B"), ((5, 6), "none")], True, 4)
        original.config_sha256 = config_sha256(tiny_config)
        for key, value in fields.items():
            setattr(original, key, value)
        return save_session(tmp_path, original)

    good = saved("20261213T000000-00000010")
    other = saved("20261213T000000-00000011", config_sha256="f" * 64, config="paper")
    far = saved("20261213T000000-00000012", episode=99)
    pool = saved("20261213T000000-00000013", answers=[{"pair": [1, 2], "answer": "A"}, {"pair": [3, 400], "answer": "B"},
                                                      {"pair": [5, 6], "answer": "A"}])
    (tmp_path / "20261213T000000-00000014.json").write_text("{not json")

    def problem(found, path):
        return session_problem(found, path, tiny_config, 36, 27)

    sessions = load_sessions(tmp_path, 3, problem)
    assert [s.session_id for s in sessions.complete] == [good.stem]  # only the study's own session is scored
    refused = "\n".join(sessions.refused)
    assert f"{other.name}: key 'config_sha256': the session belongs to another study (paper" in refused
    assert f"{far.name}: key 'episode': 99 is not an episode of this study" in refused
    assert f"{pool.name}: key 'answers[1].pair': [3, 400] names a trajectory the pool does not have" in refused
    assert "20261213T000000-00000014.json: not a readable session file" in refused and len(sessions.refused) == 4


def test_sides_are_counterbalanced_recorded_and_answers_kept_in_trajectory_terms(tmp_path):
    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.query import QuerySession

    costs = np.random.default_rng(0).normal(size=(40, 27))
    candidates = QueryPool(np.array([[i, i + 1] for i in range(39)]), np.zeros(39, dtype=np.int64), costs)
    kwargs = {"candidates": candidates, "choice": ChoiceModel(0.1, 1.0), "assumed_beta": 10.0, "strategy": "random",
              "episode": 0, "queries": 10, "folder": tmp_path}
    sides = []
    for seed in range(6):
        session = QuerySession(StudyConfig(name="t"), **kwargs, rng=np.random.default_rng(seed))
        assert session.step == "consent"
        session.consent()
        assert session.step == "queries"
        for query in range(1, 11):
            a, b = session.current_pair()
            left, right = session.current_sides()
            assert {left, right} == {a, b}
            sides.append(left == a)
            session.answer_side(query, "left")  # the participant always clicks the left one
            recorded = session.session.answers[-1]
            assert recorded["pair"] == [a, b] and recorded["left"] == left
            assert recorded["answer"] == ("A" if left == a else "B")  # in trajectory terms, whatever the side
        assert session.step == "state"
        session.state(5)
        assert session.step == "reveal"
        again = QuerySession(StudyConfig(name="t"), **kwargs, rng=np.random.default_rng(99),
                             resume=read_session(session_path(tmp_path, session.session.session_id)))
        assert again.step == "reveal" and again.session.stated_preference == 5 and again.session.stated_at
        assert [again.left_is_a(q) for q in range(1, 11)] == [session.left_is_a(q) for q in range(1, 11)]
        assert sum(sides[-10:]) == 5  # A on the left in exactly half of each session's queries
    assert len({tuple(sides[i:i + 10]) for i in range(0, 60, 10)}) > 1  # in an order that differs between sessions


def test_a_session_asking_for_more_queries_than_pairs_is_refused(tmp_path):
    from prefstudy.core.config import StudyConfig
    from prefstudy.core.errors import PrefstudyError
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.query import QuerySession

    candidates = QueryPool(np.array([[0, 1], [1, 2]]), np.zeros(2, dtype=np.int64), np.zeros((3, 27)))
    with pytest.raises(PrefstudyError, match="fewer than 10 queries"):
        QuerySession(StudyConfig(name="t"), candidates, ChoiceModel(0.1, 1.0), 10.0, "random", 0, 10, tmp_path,
                     np.random.default_rng(0))


def test_sessions_export_to_one_csv_row_per_answer(isolated, tiny_config, capsys):
    import dataclasses

    import pandas as pd

    from prefstudy.core.artifacts import atomic_save_npz, data_root, stage_dir
    from prefstudy.session.files import config_sha256, export_sessions

    atomic_save_npz(stage_dir(tiny_config.name, "03_simulated_users") / "costs.npz", costs=np.zeros((36, 27)))
    folder = data_root() / tiny_config.name / "sessions"
    answers = [((k, k + 1), "AB"[k % 2]) for k in range(tiny_config.dataset.queries)]
    kept = dataclasses.replace(session("20261213T000000-00000020", answers, True, 1), queries_total=len(answers),
                               config_sha256=config_sha256(tiny_config))
    kept.answers[0]["left"] = 1
    save_session(folder, kept)
    save_session(folder, dataclasses.replace(kept, session_id="20261213T000000-00000021", config_sha256="0" * 64))
    rows = pd.read_csv(export_sessions(tiny_config, isolated / "all.csv"))
    assert rows.session.unique().tolist() == [kept.session_id] and len(rows) == len(answers)
    assert rows.loc[0, ["A", "B", "left", "answer"]].tolist() == [0, 1, 1, "A"]
    assert "the session belongs to another study" in capsys.readouterr().err


def test_the_model_shown_to_the_experimenter_runs_in_a_child_process(tmp_path):
    """The page's kernel never imports torch: the predictor lives in a child process, which
    loads while the page starts; a call waits for it; a failed load and a failed prediction are
    raised in the caller; the child ends when the page closes its pipe (or dies)."""
    import functools
    import operator

    from prefstudy.core.errors import ArtifactError
    from prefstudy.session.query import ModelProcess, model_predictor

    adder = ModelProcess(functools.partial, np.add)  # load: partial(np.add); predict(q, c) = q + c
    assert adder(np.ones((1, 2, 2)), np.full((1, 2, 2), 2)).tolist() == [[[3, 3], [3, 3]]]
    assert adder(np.zeros(1), np.ones(1)).tolist() == [1.0]  # the child answers call after call
    adder.close()
    assert adder._process.returncode == 0
    with pytest.raises(ArtifactError, match="model process ended"):
        adder(np.zeros(1), np.zeros(1))
    with pytest.raises(ZeroDivisionError):
        ModelProcess(operator.truediv, 1, 0)(np.zeros(1), np.zeros(1))  # the load fails
    reshaper = ModelProcess(functools.partial, np.reshape)
    with pytest.raises(ValueError, match="reshape"):
        reshaper(np.zeros(3), (2, 2))  # the prediction fails; the child lives on
    assert reshaper(np.zeros(4), (2, 2)).shape == (2, 2)
    assert model_predictor(None, None, None, tmp_path, "compositional_distribution_10") is None  # not trained: none shown


def test_the_consent_text_is_the_studys_own_file_beside_its_config(tmp_path):
    """`<config>.consent.html` beside the config replaces the built-in consent text; one that
    cannot be read, or is empty, is a one-line error naming the file, before any participant
    sees the page (`python -m prefstudy sessions page --config ...`)."""
    import subprocess
    import sys

    from prefstudy.core.errors import ConfigError
    from prefstudy.session.page import CONSENT, consent_html
    from tests.conftest import ROOT

    config = tmp_path / "study.yaml"
    config.write_text((ROOT / "configs/smoke.yaml").read_text())
    assert consent_html(config) == CONSENT
    own = tmp_path / "study.consent.html"
    own.write_text("<h2>Approved wording</h2><p>Protocol 2026-17.</p>", encoding="utf-8")
    assert consent_html(config) == own.read_text()
    own.write_bytes(b"\xff\xfe not UTF-8 \x80")
    with pytest.raises(ConfigError, match=r"study\.consent\.html: the consent text cannot be read.*save it as UTF-8"):
        consent_html(config)
    own.write_text("  \n")
    with pytest.raises(ConfigError, match="the consent text is empty"):
        consent_html(config)
    result = subprocess.run([sys.executable, "-m", "prefstudy", "sessions", "page", "--config", str(config), "--out",
                             str(tmp_path / "page.ipynb")], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 2 and "the consent text is empty" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "page.ipynb").exists()
