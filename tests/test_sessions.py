"""The session file, its one writer, the study it belongs to, and its scoring: what the page
writes is what stage 06 reads, and nothing the page could not have written is scored."""

import dataclasses
import json
import re

import numpy as np
import pytest

from prefstudy.core.errors import ArtifactError
from prefstudy.session.files import Session, SessionElsewhere, read_session, save_session, session_path
from prefstudy.session.study import load_sessions


def session(session_id, answers, complete, stated=None, total=3):
    return Session(session_id, "default", "abc", "0.1", 10.0, "random", 0, total, "2026-12-13T00:00:00+00:00",
                   [{"query": k + 1, "pair": list(pair), "answer": answer, "asked_at": "t", "answered_at": "t"}
                    for k, (pair, answer) in enumerate(answers)], complete, stated)


def test_a_saved_session_reads_back_whole(tmp_path):
    original = session("20261213T000000-0000000a", [((1, 2), "A"), ((3, 4), "none")], False)
    path = save_session(tmp_path, original)
    assert path == tmp_path / "20261213T000000-0000000a.json" and json.loads(path.read_text())["format"] == 2
    assert read_session(path) == original and original.revision == 1


def test_a_format_1_file_still_reads_with_its_fields_renamed(tmp_path):
    path = tmp_path / "20261213T000000-0000000f.json"
    old = {"format": 1, **dataclasses.asdict(session(path.stem, [((1, 2), "A")], False))}
    for key in ("revision", "mode", "page_version", "consent_sha256", "revealed_preference", "revealed_at", "finished_at"):
        old.pop(key)
    old["answers"][0]["shown"] = {"exact_posterior_map": 3, "model": None, "model_map": None}
    path.write_text(json.dumps(old))
    read = read_session(path)
    assert read.answers[0]["robot_map"]["exact_posterior_map"] == 3 and "shown" not in read.answers[0]
    assert read.mode == "participant" and read.revision == 0


def test_the_loader_sorts_every_session_into_exactly_one_kind(tmp_path):
    save_session(tmp_path, session("20261213T000000-00000001", [((1, 2), "A"), ((3, 4), "B"), ((5, 6), "none")], True, 4))
    save_session(tmp_path, session("20261213T000000-00000002", [((1, 2), "B")], False))
    save_session(tmp_path, session("20261213T000000-00000003", [((7, 8), "B"), ((3, 4), "A"), ((1, 2), "A")], True))
    save_session(tmp_path, dataclasses.replace(session("20261213T000000-00000004", [((1, 2), "A"), ((3, 4), "B"), ((5, 6), "A")],
                                                       True, 2), mode="experimenter"))
    (tmp_path / "20261213T000000-00000005.json").write_text("{not json")
    found = load_sessions(tmp_path)
    assert [s.session_id[-1] for s in found.scored] == ["1"]
    assert [s.session_id[-1] for s in found.incomplete] == ["2", "3"]  # stopped; or every answer but no stated preference
    assert [s.session_id[-1] for s in found.experimenter] == ["4"] and len(found.refused) == 1
    assert found.counts == {"scored": 1, "incomplete": 2, "experimenter": 1, "refused": 1}
    assert [s.session_id[-1] for s in load_sessions(tmp_path, include_experimenter=True).scored] == ["1", "4"]
    assert load_sessions(tmp_path / "none_yet").counts == {"scored": 0, "incomplete": 0, "experimenter": 0, "refused": 0}


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("strategy"), "'strategy'"), (lambda d: d.update(format=3), "'format'"),
    (lambda d: d["answers"][0].update(answer="C"), "'answers[0]'"),
    (lambda d: d["answers"][0].update(pair=[-1, -2]), "'answers[0]'"),  # numpy would wrap these to the last trajectories
    (lambda d: d["answers"][0].update(pair=[1.0, 2]), "'answers[0]'"),
    (lambda d: d["answers"][0].update(pair=["1", "2"]), "'answers[0]'"),
    (lambda d: d.update(answers={"0": 1}), "'answers'"),
    (lambda d: d.update(assumed_beta=-10), "'assumed_beta'"),
    (lambda d: d.update(assumed_beta=float("inf")), "'assumed_beta'"),  # 1e999 in the JSON
    (lambda d: d.update(stated_preference="x"), "'stated_preference'"),
    (lambda d: d.update(episode=-1), "'episode'"),
    (lambda d: d.update(queries_total=0), "'queries_total'"),
    (lambda d: d.update(strategy="greedy"), "'strategy'"),
    (lambda d: d.update(complete="yes"), "'complete'"),
    (lambda d: d.update(complete=True), "'complete'"),  # true with 1 of 3 answers
    (lambda d: d.update(session_id="20261213T000000-000000aa"), "'session_id'"),
    (lambda d: d["answers"].append({**d["answers"][0], "query": 2}), "'answers[1].pair'"),  # the same pair twice
    (lambda d: d["answers"][0].update(query=4), "'answers[0].query'"),
    (lambda d: d.update(mode="admin"), "'mode'"),
])
def test_a_session_the_page_could_not_have_written_names_the_file_and_the_key(tmp_path, edit, key):
    path = save_session(tmp_path, session("20261213T000000-0000000b", [((1, 2), "A")], False))
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(ArtifactError, match=f"{path.name}: .*{re.escape(key)}"):
        read_session(path)
    assert load_sessions(tmp_path).counts["refused"] == 1  # refused and counted, never scored


def test_a_second_window_cannot_overwrite_the_first_and_a_finished_session_is_never_rewritten(tmp_path):
    """Two tabs on one session: once one has saved, the other's save is refused and writes
    nothing; after the session is finished no page writes it (the stale-tab case that replaced
    a complete file with an incomplete one)."""
    first = session("20261213T000000-0000000c", [((1, 2), "A")], False)
    save_session(tmp_path, first)
    second = read_session(session_path(tmp_path, first.session_id))  # the second tab opens ?session=
    second.answers.append({"query": 2, "pair": [3, 4], "answer": "B", "asked_at": "t", "answered_at": "t"})
    save_session(tmp_path, second)
    first.answers.append({"query": 2, "pair": [5, 6], "answer": "A", "asked_at": "t", "answered_at": "t"})
    with pytest.raises(SessionElsewhere, match="key 'revision'.*continues in another window"):
        save_session(tmp_path, first)
    assert read_session(session_path(tmp_path, first.session_id)).answers[1]["pair"] == [3, 4]
    second.finished_at = "2026-12-13T00:10:00+00:00"
    save_session(tmp_path, second)
    with pytest.raises(SessionElsewhere, match="finished"):
        save_session(tmp_path, second)  # not even the finishing window writes it again
    assert read_session(session_path(tmp_path, first.session_id)).revision == 3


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
    from prefstudy.session.study import StudyPairs, session_problem, study_sha256

    def saved(session_id, **fields):
        original = session(session_id, [((1, 2), "A"), ((3, 4), "B"), ((5, 6), "none")], True, 4)
        original.config_sha256 = study_sha256(tiny_config)
        for key, value in fields.items():
            setattr(original, key, value)
        return save_session(tmp_path, original)

    allowed = StudyPairs({0: {(1, 2), (3, 4), (5, 6), (7, 8)}}, 27, 3, 36)
    good = saved("20261213T000000-00000010")
    other = saved("20261213T000000-00000011", config_sha256="f" * 64, config="paper")
    far = saved("20261213T000000-00000012", episode=99)
    zero = saved("20261213T000000-00000013", answers=[{"query": 1, "pair": [0, 0], "answer": "A"},
                                                      {"query": 2, "pair": [3, 4], "answer": "B"},
                                                      {"query": 3, "pair": [5, 6], "answer": "A"}])
    short = saved("20261213T000000-00000014", queries_total=4, complete=False)
    stated = saved("20261213T000000-00000015", stated_preference=27)
    found = load_sessions(tmp_path, lambda s, path: session_problem(s, path, tiny_config, allowed))
    assert [s.session_id for s in found.scored] == [good.stem]  # only the study's own session is scored
    refused = "\n".join(found.refused)
    assert f"{other.name}: key 'config_sha256': the session belongs to another study (paper" in refused
    assert f"{far.name}: key 'episode': 99 is not an episode of this study" in refused
    assert f"{zero.name}: key 'answers[0].pair': [0, 0] is not a test pair of episode 0" in refused
    assert f"{short.name}: key 'queries_total': 4, but this study scores sessions of dataset.queries = 3" in refused
    assert f"{stated.name}: key 'stated_preference': 27 is not a preference id" in refused and len(found.refused) == 5


def test_a_studys_identity_is_its_science_not_its_schedule(tiny_config):
    """Sessions survive a change of training.parallel or training.models (or any training key);
    a change of the users' model or of the split makes them another study's."""
    from prefstudy.session.study import study_sha256

    same = study_sha256(tiny_config)
    training = dataclasses.replace(tiny_config.training, parallel=1, models=("single_none",), hidden=64)
    assert study_sha256(dataclasses.replace(tiny_config, training=training)) == same
    assert study_sha256(dataclasses.replace(tiny_config, planner=dataclasses.replace(tiny_config.planner, workers=1))) == same
    assert study_sha256(dataclasses.replace(tiny_config, users=dataclasses.replace(tiny_config.users, tau=0.2))) != same
    assert study_sha256(dataclasses.replace(tiny_config, dataset=dataclasses.replace(tiny_config.dataset, split="pairs"))) != same


def test_the_guess_revealed_is_the_guess_scored_whatever_the_other_sessions(tmp_path):
    """An exactly tied posterior: the page's guess and stage 06's are one rule's, drawn from the
    session's own id, so scoring it beside 0 to 5 other sessions never changes it."""
    from prefstudy.data.posterior import sequence_log_posterior, session_map
    from prefstudy.data.users import ChoiceModel
    from prefstudy.session.study import session_guess

    costs = np.zeros((6, 27))
    costs[1, :9] = 1.0  # pair (0, 1): preferences 0-8 prefer trajectory 0, the others are indifferent
    tied = dataclasses.replace(session("20261213T000000-0000abcd", [((0, 1), "A")], False, total=1), complete=True,
                               assumed_beta=None)
    choice = ChoiceModel(0.1, 1.0)
    likelihood = choice.probabilities(costs[[0]], costs[[1]], None)
    log_post = sequence_log_posterior(likelihood, np.array([0]))
    assert (np.exp(log_post - log_post.max()) == 1).sum() == 9  # nine preferences exactly tied
    page = session_map(log_post, tied.session_id)
    assert page == session_guess(tied, costs, choice)
    assert len({session_map(log_post, f"20261213T000000-{k:08x}") for k in range(40)}) > 3  # ties go to many, not the first
    for others in range(6):  # the same session, scored after other sessions, is scored the same
        folder = tmp_path / f"with_{others}"
        for k in range(others):
            save_session(folder, dataclasses.replace(tied, session_id=f"20261213T000000-0000000{k}", revision=0))
        save_session(folder, dataclasses.replace(tied, revision=0))
        assert [session_guess(s, costs, choice) for s in load_sessions(folder).incomplete if s.session_id == tied.session_id] == [page]


def test_the_pages_reveal_on_an_exactly_tied_posterior_is_the_guess_stage_06_scores(tmp_path):
    """The page itself (QuerySession, as notebook 09 drives it) on a posterior with nine exactly
    tied preferences: what it reveals and saves is what stage 06's ``session_guess`` scores from
    the saved file, and the tie is not settled by the first index (which a plain argmax would
    give), for several sessions."""
    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.query import QuerySession
    from prefstudy.session.study import session_guess

    costs = np.zeros((6, 27))
    costs[1, :9] = 1.0  # pair (0, 1): preferences 0-8 prefer trajectory 0, the others are indifferent
    candidates = QueryPool(np.array([[0, 1], [2, 3]]), np.zeros(2, dtype=np.int64), costs)
    choice = ChoiceModel(0.1, 1.0)
    revealed = []
    seeds = iter(range(1000))
    for _ in range(6):
        page = None
        while page is None or page.current_pair() != (0, 1):  # the random strategy may pick the other pair first: another session
            page = QuerySession(StudyConfig(name="tied"), candidates, choice, None, "random", 0, 1, tmp_path,
                                np.random.default_rng(next(seeds)))
        page.consent()
        page.mark_asked()
        assert page.answer(1, "A")
        page.state(0)
        shown = page.reveal().preference
        saved = read_session(session_path(tmp_path, page.session.session_id))
        assert saved.revealed_preference == shown == session_guess(saved, costs, choice)
        assert shown in range(9)
        revealed.append(shown)
    assert any(r != 0 for r in revealed)  # ties are drawn, not the first of them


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


def test_sessions_export_to_one_csv_row_per_answer_and_say_what_they_skipped(isolated, monkeypatch, tiny_config, capsys):
    import pandas as pd

    from prefstudy.core.artifacts import data_root
    from prefstudy.session import study

    allowed = study.StudyPairs({0: {(k, k + 1) for k in range(20)}}, 27, tiny_config.dataset.queries, 36)
    monkeypatch.setattr(study, "_study_checks", lambda config, folders: (
        None, None, lambda s, path: study.session_problem(s, path, config, allowed)))
    folder = data_root() / tiny_config.name / "sessions"
    answers = [((k, k + 1), "AB"[k % 2]) for k in range(tiny_config.dataset.queries)]
    kept = dataclasses.replace(session("20261213T000000-00000020", answers, True, 1, total=len(answers)),
                               config_sha256=study.study_sha256(tiny_config))
    kept.answers[0]["left"] = 1
    save_session(folder, kept)
    save_session(folder, dataclasses.replace(kept, session_id="20261213T000000-00000021", config_sha256="0" * 64, revision=0))
    save_session(folder, dataclasses.replace(kept, session_id="20261213T000000-00000022", answers=kept.answers[:2],
                                             complete=False, stated_preference=None, revision=0))
    out, counts = study.export_sessions(tiny_config, isolated / "all.csv")
    rows = pd.read_csv(out)
    assert rows.session.unique().tolist() == [kept.session_id] and len(rows) == len(answers)
    assert rows.loc[0, ["A", "B", "left", "answer"]].tolist() == [0, 1, 1, "A"]
    assert counts == {"exported": 1, "skipped incomplete": 1, "skipped experimenter": 0, "skipped refused": 1}
    assert "the session belongs to another study" in capsys.readouterr().err
    out, counts = study.export_sessions(tiny_config, isolated / "all.csv", include_incomplete=True)
    rows = pd.read_csv(out)
    assert counts["exported"] == 2 and rows.groupby("session").complete.first().tolist() == [True, False]


def test_sessions_export_that_cannot_be_written_is_one_line_naming_the_file(isolated, monkeypatch, tiny_config):
    from prefstudy.session import study

    monkeypatch.setattr(study, "_study_checks", lambda config, folders: (None, None, lambda s, path: None))
    target = isolated / "readonly" / "sessions.csv"
    target.mkdir(parents=True)  # a folder where the file must go: unwritable even as root (as a read-only folder is)
    with pytest.raises(ArtifactError, match=r"sessions\.csv: the export cannot be written .*give a writable file with --out"):
        study.export_sessions(tiny_config, target)


def test_the_model_shown_to_the_experimenter_runs_in_a_child_process(tmp_path):
    """The page's kernel never imports torch: the predictor lives in a child process, which
    loads while the page starts; a call waits for it; a failed load and a failed prediction are
    raised in the caller; the child ends when the page closes its pipe (or dies)."""
    import functools
    import operator

    from prefstudy.core.errors import ArtifactError
    from prefstudy.session.model_process import ModelProcess, ModelUnavailable, model_predictor

    adder = ModelProcess(functools.partial, np.add)  # load: partial(np.add); predict(q, c) = q + c
    assert adder(np.ones((1, 2, 2)), np.full((1, 2, 2), 2)).tolist() == [[[3, 3], [3, 3]]]
    assert adder(np.zeros(1), np.ones(1)).tolist() == [1.0]  # the child answers call after call
    adder.close()
    assert adder._process.returncode == 0
    with pytest.raises(ArtifactError, match="model process ended"):
        adder(np.zeros(1), np.zeros(1))
    with pytest.raises(ModelUnavailable, match=r"did not load \(ZeroDivisionError: division by zero\)"):
        ModelProcess(operator.truediv, 1, 0)(np.zeros(1), np.zeros(1))  # the load fails
    reshaper = ModelProcess(functools.partial, np.reshape)
    with pytest.raises(ModelUnavailable, match=r"prediction failed \(ValueError: .*reshape"):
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
    from prefstudy.session.page_text import CONSENT, consent_html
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


def _query_session(tmp_path, resume=None, **extra):
    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.query import QuerySession

    costs = np.random.default_rng(0).normal(size=(40, 27))
    candidates = QueryPool(np.array([[i, i + 1] for i in range(39)]), np.zeros(39, dtype=np.int64), costs)
    kwargs = {"candidates": candidates, "choice": ChoiceModel(0.1, 1.0), "assumed_beta": 10.0, "strategy": "information_gain",
              "episode": 0, "queries": 10, "folder": tmp_path, "rng": np.random.default_rng(0), **extra}
    return QuerySession(StudyConfig(name="t"), resume=resume, **kwargs)


def test_two_windows_on_one_session_keep_every_answer_of_the_one_that_goes_on(tmp_path):
    """Tab 1 answers 3 queries; tab 2 opens ?session=<id> and answers; tab 1's next click is
    refused (it shows "continues in another window") and the file holds tab 2's answers."""
    first = _query_session(tmp_path)
    first.consent()
    for q in range(1, 4):
        first.mark_asked()
        assert first.answer_side(q, "left")
    second = _query_session(tmp_path, resume=read_session(session_path(tmp_path, first.session.session_id)))
    assert second.step == "queries" and len(second.session.answers) == 3
    assert second.answer_side(4, "right")
    assert not first.answer_side(4, "left") and first.elsewhere and len(first.session.answers) == 3
    for q in range(5, 11):
        assert second.answer_side(q, "none")
    second.state(4)
    assert second.reveal().preference == second.map_preference() == second.session.revealed_preference
    second.finish("yes")
    assert second.step == "finished"
    on_disk = read_session(session_path(tmp_path, first.session.session_id))
    assert len(on_disk.answers) == 10 and on_disk.reveal_answer == "yes" and on_disk.finished_at
    assert [a["answer"] for a in on_disk.answers[4:]] == ["none"] * 6  # tab 2's answers, none of tab 1's fourth click
    third = _query_session(tmp_path, resume=on_disk)
    assert third.step == "finished"  # a finished session's link shows its end screen
    third.finish("no")
    assert read_session(session_path(tmp_path, first.session.session_id)).reveal_answer == "yes"  # never rewritten


def test_asked_at_is_the_kernels_shown_at_and_clicked_at_the_browsers_and_the_session_records_its_page(tmp_path):
    """``asked_at`` is the kernel's time of building the question; ``shown_at`` and ``clicked_at``
    are what the browser reported for that question (its clock, in the file's one style); a
    report on another question is dropped, and an answer the browser reported nothing for is
    saved with both null."""
    import hashlib
    import time

    from prefstudy.session.files import browser_time
    from prefstudy.session.query import page_version

    page = _query_session(tmp_path, mode="experimenter", consent_sha256=hashlib.sha256(b"consent").hexdigest())
    page.consent()
    time.sleep(0.05)
    page.mark_asked()
    asked = page.asked_at
    shown_ms = time.time() * 1000 + 1500.0  # the browser's clock need not be the kernel's
    page.browser_reported(1, "shown", shown_ms)
    page.browser_reported(2, "shown", shown_ms + 5)  # another question's report: dropped
    page.browser_reported(1, "clicked", shown_ms + 2345.0)
    assert page.answer_side(1, "left")
    page.mark_asked()
    assert page.answer_side(2, "none")  # the browser never reported on question 2
    saved = read_session(session_path(tmp_path, page.session.session_id))
    first, second = saved.answers
    assert first["asked_at"] == asked > saved.consented_at
    assert (first["shown_at"], first["clicked_at"]) == (browser_time(shown_ms), browser_time(shown_ms + 2345.0))
    assert first["shown_at"][10:] != asked[10:] and len(first["shown_at"]) == len(asked)  # the browser's time, one style
    assert second["shown_at"] is None and second["clicked_at"] is None
    assert saved.mode == "experimenter" and saved.page_version == page_version()
    assert saved.consent_sha256 == hashlib.sha256(b"consent").hexdigest()
    assert set(saved.answers[0]["robot_map"]) == {"exact_posterior_map", "model", "model_map"}


@pytest.mark.parametrize("key, value", [("shown_at", "yesterday"), ("clicked_at", 12.5), ("shown_at", "2026-12-13T09:00:00")])
def test_a_browser_time_that_is_not_an_iso_time_with_its_zone_is_refused(tmp_path, key, value):
    path = tmp_path / "20261213T000000-000000b1.json"
    data = json.loads(session(path.stem, [((1, 2), "A")], False).to_json())
    data["answers"][0][key] = value
    path.write_text(json.dumps(data))
    with pytest.raises(ArtifactError, match=rf"answers\[0\]\.{key}"):
        read_session(path)


class _Sketches:
    """Drawings for a page without matplotlib: a tiny SVG naming what it shows."""

    def prepare(self, ids, titles):
        return tuple(ids), tuple(titles)

    def storyboards(self, ids, titles):
        return [f"<svg>{t} {title}</svg>".encode() for t, title in zip(ids, titles)]

    def figure(self, make):
        return b"<svg/>"


def test_the_page_flow_without_a_browser(tmp_path):
    """QueryPage's screens and actions, driven as a participant would: one screen visible at a
    time, a repeat click ignored, Save only with every answer, the reveal the session's guess,
    and a second window that has lost the session shows so."""
    from types import SimpleNamespace

    from prefstudy.core.config import StudyConfig
    from prefstudy.planning.preferences import preference_space
    from prefstudy.session import page as page_module
    from prefstudy.session.screens import REPEAT_CLICK_S

    space = preference_space(StudyConfig(name="t"))  # the 27 preferences of _query_session's costs
    pool = SimpleNamespace(optimal=[list(range(space.size))])
    session = _query_session(tmp_path)
    page = page_module.QueryPage(session, pool, space, drawings=_Sketches())

    def visible():
        return [name for name, box in page.view.screens.items() if box.layout.display != "none"]

    assert visible() == ["consent"]
    page.agree()
    assert visible() == ["instructions"] and b"Example A" in bytes(page.view.instructions.example[0].value)
    page.start()
    assert visible() == ["query"] and session.asked_at is not None
    page.click("left")
    assert len(session.session.answers) == 0  # within REPEAT_CLICK_S of the question appearing: a repeat
    page.view.query.drawn_at -= REPEAT_CLICK_S
    page.click("left")
    assert len(session.session.answers) == 1 and "Question 2 of 10" in page.view.query.header.value
    for _ in range(9):
        page.view.query.drawn_at -= REPEAT_CLICK_S
        page.click("none")
    assert visible() == ["state"] and page.view.own.save_button.disabled
    page.save_state([None] * len(space.sub_preferences))
    assert session.session.stated_preference is None
    for radio in page.view.own.radios:
        assert page.view.own.save_button.disabled
        radio.value = radio.options[0][1]
    assert not page.view.own.save_button.disabled  # enabled once every question is answered
    page.save_state([0] * len(space.sub_preferences))
    assert visible() == ["reveal"] and f"data-preference='{session.map_preference()}'" in page.view.reveal.inferred.value
    assert read_session(session_path(tmp_path, session.session.session_id)).revealed_preference == session.map_preference()
    other = page_module.QueryPage(_query_session(tmp_path, resume=read_session(session_path(tmp_path, session.session.session_id))),
                                  pool, space, drawings=_Sketches())
    other.finish("partly")
    page.finish("yes")  # the first window lost the session to the second, which finished it
    assert visible() == ["elsewhere"] and read_session(session_path(tmp_path, session.session.session_id)).reveal_answer == "partly"
    assert "data-step='elsewhere'" in page.view.state.value


def scripted_session(data, config, preference: int, seed: int):
    """A whole noise-free participant through QuerySession on a run's artifacts (the page's logic,
    no browser): every query answered, the preference stated, the guess revealed."""
    from prefstudy.data.users import noise_free_choices
    from prefstudy.evaluation.active import test_query_pool
    from prefstudy.session.query import QuerySession
    from tests.participant_driver import study_of

    costs, choice, pool, space = study_of(data, config)
    page = QuerySession(config, test_query_pool(pool.episode_index, costs, config), choice, 10.0, "information_gain", 0,
                        config.dataset.queries, data / "sessions", np.random.default_rng(seed))
    page.consent()
    for query in range(1, config.dataset.queries + 1):
        a, b = page.current_pair()
        page.mark_asked()
        page.answer(query, ("A", "B", "none")[int(noise_free_choices(costs[[a], preference], costs[[b], preference], choice.tau)[0])])
    page.state(preference)
    page.reveal()
    return page


def test_stage_06_scores_the_snapshot_it_read_and_a_session_saved_meanwhile_makes_it_stale(chain):
    """A writer saves sessions while a forced 06 runs: 06 records the sessions it read, the runner
    says the folder changed while it ran, and the next plain run finds 06 stale. Scoring a
    participant alone: the same TPR row for the first one, with or without the others."""
    import threading

    from prefstudy.chain.stages import is_fresh
    from prefstudy.core.artifacts import read_manifest
    from prefstudy.core.config import load_config
    from tests.conftest import ROOT, run_chain

    config = load_config(ROOT / "configs/smoke.yaml")
    data = chain / "data/smoke"
    scripted_session(data, config, 7, 0)
    stop, written = threading.Event(), []

    def writer() -> None:
        seed = 1
        while not stop.is_set():
            written.append(scripted_session(data, config, seed % 27, seed).session.session_id)
            seed += 1
            stop.wait(0.5)

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        result = run_chain(chain, "--from", "06", "--to", "06", "--force")
    finally:
        stop.set()
        thread.join()
    assert result.returncode == 0, result.stderr[-2000:]
    counts = read_manifest("smoke", "06_results_table")["summary"]["sessions"]
    on_disk = len(list((data / "sessions").glob("*.json")))
    assert counts["refused"] == 0 and 1 <= counts["scored"] < on_disk == 1 + len(written)
    assert "sessions changed while it ran" in result.stdout and f"sessions: {counts['scored']} scored" in result.stdout
    assert not is_fresh(config, "06_results_table")  # the next run scores the sessions saved meanwhile


def test_stage_06_records_the_sessions_it_read_not_the_folder_at_its_finish(chain):
    """A session saved between 06's read of the sessions folder and its finish makes 06 stale:
    its manifest records the files it read. Had the finish hashed the folder as it is then, the
    session saved meanwhile would pass for read, and 06 would stay fresh without scoring it."""
    from prefstudy.chain.stages import Stage, is_fresh
    from prefstudy.core.artifacts import read_manifest
    from prefstudy.core.config import load_config
    from prefstudy.session.study import load_sessions
    from tests.conftest import ROOT

    config = load_config(ROOT / "configs/smoke.yaml")
    data = chain / "data/smoke"
    recorded = read_manifest("smoke", "06_results_table")
    scripted_session(data, config, 7, 0)

    def finish_06(save_meanwhile: bool) -> None:
        stage = Stage.open(config, "06_results_table", parameters=recorded["inputs"]["parameters"])
        read = load_sessions(data / "sessions")
        if save_meanwhile:
            scripted_session(data, config, 3, 11)
        stage.finish(list(recorded["files"]), recorded["summary"], external={"sessions": read.snapshot})

    finish_06(save_meanwhile=False)
    assert is_fresh(config, "06_results_table")  # finished on what it read, nothing since: fresh
    finish_06(save_meanwhile=True)
    assert not is_fresh(config, "06_results_table")


def test_the_page_material_is_read_once_per_kernel_with_the_example_drawn_ahead(smoke_chain, monkeypatch):
    """What notebook 09 reads before its visitor: one object per (config, β, episode) in a
    process, whose drawer has the instructions' example under way before any visitor asks."""
    from prefstudy.session.chooser import example_pair
    from prefstudy.session.drawings import storyboards_svg
    from prefstudy.session.material import page_material
    from prefstudy.session.page_text import EXAMPLE_TITLES

    tmp, _ = smoke_chain
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp / "data"))
    page_material.cache_clear()
    material = page_material("configs/smoke.yaml", "10", 0)
    try:
        assert page_material("configs/smoke.yaml", "10", 0) is material
        pair = example_pair(material.candidates, 0)
        assert pair is not None and (pair, EXAMPLE_TITLES) in material.drawings._ahead
        assert material.drawings.storyboards(pair, EXAMPLE_TITLES) == storyboards_svg(material.pool, pair, EXAMPLE_TITLES)
        assert material.assumed_beta == 10.0 and material.session_arguments()["candidates"] is material.candidates
    finally:
        if material.predict is not None:  # its model's process
            material.predict.close()
        page_material.cache_clear()
