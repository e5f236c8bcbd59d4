"""Every file the participants' page reads is bound to what it claims to be: a storyboard file
to its trajectory, title and height, stage 07's learned
answer probabilities to that stage's manifest and to their shape and sums, a format 1 session
to the study it was written for; and the page never asks a pair twice, whatever the scores.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from prefstudy.core.errors import ArtifactError
from tests.conftest import ROOT

SMOKE = ROOT / "configs/smoke.yaml"
FORMAT1 = ROOT / "tests/fixtures/format1_sessions"


# ---------------------------------------------------------------- storyboards


class _Pool:
    """A trajectory pool as the storyboard cache sees it: trajectories only."""

    def __init__(self, trajectories):
        self.trajectories = trajectories


def _fake_drawing(pool, ids, titles):
    """What storyboards_svg would draw, as text naming the trajectory, title and height drawn."""
    height = max(len(pool.trajectories[i]) for i in ids)
    return [f"<svg>{pool.trajectories[i]!r} {title} at {height}</svg>".encode() for i, title in zip(ids, titles)]


@pytest.fixture
def fake_drawings(monkeypatch):
    from prefstudy.session import drawings

    drawn = []

    def draw(pool, ids, titles):
        drawn.append((tuple(ids), tuple(titles)))
        return _fake_drawing(pool, ids, titles)

    monkeypatch.setattr(drawings, "storyboards_svg", draw)
    return drawn


POOL = _Pool([(("walk", ("a",)),), (("walk", ("b",)), ("pick", ("cup",))), (("walk", ("c",)),) * 5])


def test_a_storyboard_file_copied_over_anothers_name_is_drawn_again_never_shown(tmp_path, fake_drawings):
    """A valid file (its own hash line and all) copied over another storyboard's name: the read
    gives the right trajectory, drawn again (the predraw, which reads the same way, counts it as
    missing; committed code: the copy was shown, the participant compared trajectory 1 with 1)."""
    from prefstudy.session.drawings import StoryboardCache, cached_storyboards

    cache = StoryboardCache(tmp_path / "storyboards")
    want = _fake_drawing(POOL, (0, 1), ("A", "B"))
    assert cached_storyboards(POOL, (0, 1), ("A", "B"), cache) == want
    longest = max(len(POOL.trajectories[i]) for i in (0, 1))
    a, b = (cache.folder / f"{cache.key(POOL.trajectories[i], title, longest)}.svg" for i, title in ((0, "A"), (1, "B")))
    assert a.is_file() and b.is_file()
    shutil.copyfile(b, a)  # B's valid file under A's name
    assert cache.read(a.stem) is None
    fake_drawings.clear()
    assert cached_storyboards(POOL, (0, 1), ("A", "B"), cache) == want and fake_drawings == [((0, 1), ("A", "B"))]
    assert a.read_bytes() != b.read_bytes()  # drawn again, and kept under its own name


def test_a_storyboard_drawn_beside_a_taller_plan_is_not_the_one_drawn_beside_a_shorter(tmp_path, fake_drawings):
    """Trajectory 0 as A beside the short plan 1 and beside the tall plan 2 is two storyboards (the
    taller plan of a pair sets its height): each read gives its own height's drawing, and a file
    of the one height copied over the other's name is refused (a key without
    the height passed the page server's test)."""
    from prefstudy.session.drawings import StoryboardCache, cached_storyboards

    cache = StoryboardCache(tmp_path / "storyboards")
    short = cached_storyboards(POOL, (0, 1), ("A", "B"), cache)
    tall = cached_storyboards(POOL, (0, 2), ("A", "B"), cache)
    assert short[0] != tall[0] and len(list(cache.folder.glob("*.svg"))) == 4
    fake_drawings.clear()
    assert cached_storyboards(POOL, (0, 1), ("A", "B"), cache) == _fake_drawing(POOL, (0, 1), ("A", "B"))
    assert cached_storyboards(POOL, (0, 2), ("A", "B"), cache) == _fake_drawing(POOL, (0, 2), ("A", "B"))
    assert fake_drawings == []  # both from the cache, each at its own height
    at_2 = cache.folder / f"{cache.key(POOL.trajectories[0], 'A', 2)}.svg"
    at_5 = cache.folder / f"{cache.key(POOL.trajectories[0], 'A', 5)}.svg"
    shutil.copyfile(at_5, at_2)
    assert cache.read(at_2.stem) is None


def test_a_storyboard_files_key_is_its_first_line(tmp_path, fake_drawings):
    """The file holds its key (trajectory, title, height, drawing sources) and the read compares it."""
    from prefstudy.session.drawings import StoryboardCache, cached_storyboards

    cache = StoryboardCache(tmp_path / "storyboards")
    cached_storyboards(POOL, (0, 1), ("A", "B"), cache)
    key = cache.entry(POOL.trajectories[0], "A", 2)
    held = json.loads((cache.folder / f"{key.name}.svg").read_bytes().partition(b"\n")[0])
    assert held == {"trajectory": key.trajectory, "title": "A", "longest": 2, "drawing": key.drawing}
    assert cache.read(key) == _fake_drawing(POOL, (0, 1), ("A", "B"))[0]
    assert cache.read(cache.entry(POOL.trajectories[0], "A", 5)) is None


# ------------------------------------------------------ the learned likelihood


def _learned_study(root: Path, pairs: int = 27, preferences: int = 27):
    """A stage 07 folder under ``root`` holding a learned likelihood of ``pairs`` test pairs and
    its manifest, and the QueryPool it is of. Returns (path, pool, arrays written)."""
    from prefstudy.core.artifacts import file_sha256
    from prefstudy.evaluation.active import LEARNED_LIKELIHOOD, QueryPool, save_learned_likelihoods

    rng = np.random.default_rng(3)
    pool = QueryPool(np.stack([np.arange(pairs), np.arange(pairs) + pairs], axis=1), np.zeros(pairs, np.int64),
                     np.zeros((2 * pairs, preferences)))
    raw = rng.random((pairs, preferences, 3))
    likelihood = raw / raw.sum(axis=2, keepdims=True)
    folder = root / "smoke" / "07_active_queries"
    folder.mkdir(parents=True)
    path = folder / LEARNED_LIKELIHOOD
    save_learned_likelihoods(path, pool, {"1": likelihood})
    _sign(path)
    assert file_sha256(path)
    return path, pool, {"pairs": pool.pairs, "beta_1": likelihood}


def _sign(path: Path) -> None:
    """Stage 07's manifest for ``path`` as it is now (what the stage writes when it finishes)."""
    from prefstudy.core.artifacts import file_sha256

    manifest = {"stage": "07_active_queries", "input_hash": "x", "inputs": {}, "files": {path.name: file_sha256(path)},
                "content_hash": "x", "summary": {}}
    (path.parent / "manifest.json").write_text(json.dumps(manifest))


def _rewrite(path: Path, arrays: dict, sign: bool) -> None:
    np.savez(path.with_suffix(""), **arrays)  # np.savez adds the .npz
    if sign:
        _sign(path)


def _permuted(arrays):
    return {**arrays, "beta_1": arrays["beta_1"][np.random.default_rng(0).permutation(len(arrays["beta_1"]))]}


TAMPERINGS = {  # five tamperings of a real file, each with what the one line says
    "rows permuted": (_permuted, False, "changed since stage 07 wrote it"),
    "all NaN": (lambda a: {**a, "beta_1": np.full_like(a["beta_1"], np.nan)}, True, "are not finite"),
    "shape (27, 26, 3)": (lambda a: {**a, "beta_1": a["beta_1"][:, :26]}, True, "shape (27, 26, 3)"),
    "shape (27, 27, 2)": (lambda a: {**a, "beta_1": a["beta_1"][:, :, :2]}, True, "shape (27, 27, 2)"),
    "key pairs missing": (lambda a: {"beta_1": a["beta_1"]}, True, "key 'pairs' missing"),
}


@pytest.mark.parametrize("name", TAMPERINGS)
def test_a_tampered_learned_likelihood_is_refused_in_one_line_naming_the_file(tmp_path, name):
    """Each tampering of learned_likelihood.npz (its manifest re-signed where the
    manifest alone would catch it, so that each check is tested by itself) is refused with one
    line naming the file and what is wrong (committed code: accepted, or a bare KeyError /
    reshape ValueError far from the file)."""
    from prefstudy.evaluation.active import load_learned_likelihood

    path, pool, arrays = _learned_study(tmp_path)
    assert np.allclose(load_learned_likelihood(path, pool, "1"), arrays["beta_1"])  # untouched: read
    edit, sign, says = TAMPERINGS[name]
    _rewrite(path, edit(arrays), sign)
    with pytest.raises(ArtifactError) as raised:
        load_learned_likelihood(path, pool, "1")
    line = str(raised.value)
    assert line.startswith(f"{path}: ") and says in line and "\n" not in line
    assert "--from 07" in line


def test_a_learned_likelihood_whose_rows_do_not_sum_to_1_or_without_a_manifest_is_refused(tmp_path):
    from prefstudy.evaluation.active import load_learned_likelihood

    path, pool, arrays = _learned_study(tmp_path)
    _rewrite(path, {**arrays, "beta_1": arrays["beta_1"] * 0.9}, True)
    with pytest.raises(ArtifactError, match="sum to 0.9"):
        load_learned_likelihood(path, pool, "1")
    (path.parent / "manifest.json").unlink()
    with pytest.raises(ArtifactError, match="manifest .* is missing"):
        load_learned_likelihood(path, pool, "1")


def _smoke_copy(smoke_chain, tmp_path, monkeypatch, stages=("02_trajectory_pool", "03_simulated_users", "07_active_queries")):
    """The smoke chain's stages the page reads, copied under tmp_path (PREFSTUDY_DATA points there)."""
    source, _ = smoke_chain
    for name in stages:
        shutil.copytree(source / "data/smoke" / name, tmp_path / "data/smoke" / name)
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp_path / "data"))
    return tmp_path / "data/smoke"


def test_the_page_refuses_a_tampered_learned_likelihood_before_any_visitor(smoke_chain, tmp_path, monkeypatch):
    """page_inputs, which ``sessions serve`` (its predraw) and every kernel call before a visitor,
    refuses stage 07's file all-NaN with one line naming it; untouched, the smoke chain's file
    (the model's float32 probabilities) passes every check."""
    from prefstudy.evaluation.active import LEARNED_LIKELIHOOD
    from prefstudy.session.material import page_inputs
    from prefstudy.session.serving import draw_page_storyboards

    data = _smoke_copy(smoke_chain, tmp_path, monkeypatch)
    page_inputs(str(SMOKE))  # as stage 07 wrote it
    path = data / "07_active_queries" / LEARNED_LIKELIHOOD
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files}
    _rewrite(path, {k: np.full_like(v, np.nan) if k.startswith("beta_") else v for k, v in arrays.items()}, False)
    for read in (lambda: page_inputs(str(SMOKE)), lambda: draw_page_storyboards(SMOKE, 0, workers=1)):
        with pytest.raises(ArtifactError) as raised:
            read()
        assert str(raised.value).startswith(f"{path}: changed since stage 07 wrote it")
    assert not (data / "storyboards").exists()  # refused before anything was drawn
    _sign(path)  # re-signed: the values themselves are refused
    with pytest.raises(ArtifactError, match=r"learned_likelihood.npz: key 'beta_\w+': \d+ of \d+ probabilities are not finite"):
        page_inputs(str(SMOKE))


# ------------------------------------------------------ never a pair twice


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the NaN and infinite scores themselves
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 0.0])
def test_the_page_never_asks_a_pair_twice_whatever_the_learned_scores(tmp_path, value):
    """A learned strategy on answer probabilities that are all NaN (or infinite, or zero): every
    query of the session is another pair (committed code: pair 0 asked ten times when NaN)."""
    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.query import QuerySession

    rng = np.random.default_rng(0)
    pairs = np.stack([np.arange(12), np.arange(12) + 12], axis=1)
    candidates = QueryPool(pairs, np.zeros(12, np.int64), rng.random((24, 27)))
    learned = np.full((12, 27, 3), value)
    page = QuerySession(StudyConfig(name="tied"), candidates, ChoiceModel(0.1, 1.0), 1.0, "learned_information_gain", 0, 10,
                        tmp_path, np.random.default_rng(1), learned=lambda beta: learned)
    page.consent()
    for query in range(1, 11):
        page.mark_asked()
        assert page.answer(query, "AB"[query % 2])
    asked = [tuple(a["pair"]) for a in page.session.answers]
    assert len(asked) == 10 and len(set(asked)) == 10, asked


def test_the_query_choice_never_takes_an_asked_pair_whatever_the_scores():
    """best_available, the one-session query choice: NaN, infinite or tied scores never pick an
    asked pair; ties go to the first available; none available is an error, not a repeat."""
    from prefstudy.evaluation.active import best_available, first_best

    available = np.array([False, True, False, True])
    for score in (np.full(4, np.nan), np.full(4, -np.inf), np.full(4, np.inf), np.array([9.0, np.nan, 9.0, 1.0]),
                  np.array([np.inf, -np.inf, np.inf, -np.inf]), np.zeros(4)):
        assert best_available(score, available) in (1, 3), score
    assert best_available(np.array([0.0, 1.0, 5.0, 2.0]), available) == 3
    assert best_available(np.array([np.nan, np.nan, 0.0, 2.0]), np.ones(4, bool)) == 3  # NaN below every number
    assert int(first_best(np.array([np.nan, -np.inf, 0.5, np.nan]))) == 2
    assert int(first_best(np.array([-np.inf, np.nan, -np.inf]))) == 1  # NaN above what cannot be chosen
    with pytest.raises(ValueError, match="every candidate pair was asked"):
        best_available(np.zeros(4), np.zeros(4, bool))


# ------------------------------------------------------ format 1 sessions


def test_a_format_1_session_written_by_that_versions_page_is_read_and_scored(smoke_chain, tmp_path, monkeypatch):
    """tests/fixtures/format1_sessions/ holds a session that the page of ceaf953 (the last commit
    writing format 1) wrote for the smoke study (make_format1_session.py beside it). Stage 06
    reads it as format 2 and scores it: its ``config_sha256`` is the hash that version wrote
    (committed code recomputed it from today's config and refused the file as another study's)."""
    from prefstudy.core.config import load_config
    from prefstudy.session.study import evaluate_sessions, format1_study, study_sha256

    _smoke_copy(smoke_chain, tmp_path, monkeypatch, stages=("02_trajectory_pool", "03_simulated_users"))
    folder = tmp_path / "sessions"
    shutil.copytree(FORMAT1, folder, ignore=shutil.ignore_patterns("*.py"))
    (written,) = folder.glob("*.json")
    assert json.loads(written.read_text())["format"] == 1
    config = load_config(SMOKE)
    assert format1_study(json.loads(written.read_text())["config_sha256"]) == ("smoke", study_sha256(config))
    found = evaluate_sessions(config, folder, draws=10).found
    assert found.refused == () and [s.session_id for s in found.scored] == [written.stem]
    assert found.scored[0].answers[0]["robot_map"]["exact_posterior_map"] == 0


def test_a_format_1_session_of_a_changed_study_is_refused_saying_why(tmp_path):
    """A format 1 session whose config's study has changed since (here: another config's session
    read for smoke) is refused with a line saying it is format 1 and its study differs; one no
    format 1 page wrote is another study's."""
    from prefstudy.core.config import load_config
    from prefstudy.session.files import read_session
    from prefstudy.session.study import FORMAT1_STUDIES, StudyPairs, session_problem

    session = read_session(next(FORMAT1.glob("*.json")))
    default_hash = next(h for h, (name, _) in FORMAT1_STUDIES.items() if name == "default")
    allowed = StudyPairs({0: {tuple(a["pair"]) for a in session.answers}}, 27, 10, 100)
    config = load_config(SMOKE)
    assert session_problem(session, Path("s.json"), config, allowed) is None
    import dataclasses

    line = session_problem(dataclasses.replace(session, config_sha256=default_hash), Path("s.json"), config, allowed)
    assert line.startswith("s.json: key 'config_sha256': a format 1 session of configs/default.yaml as it then was")
    line = session_problem(dataclasses.replace(session, config_sha256="0" * 64), Path("s.json"), config, allowed)
    assert "belongs to another study" in line


# ------------------------------------------------------ before the chain ran


def test_the_page_before_the_chain_names_a_command_that_runs(tmp_path, monkeypatch):
    """``sessions serve`` (page_inputs) before ``make reproduce``, and a missing trajectory pool:
    the line names a command with its --config (committed code: ``python -m prefstudy run --to
    02``, which fails without one)."""
    from prefstudy.planning.pool import load_pool
    from prefstudy.session.material import page_inputs

    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp_path / "data"))
    with pytest.raises(ArtifactError) as raised:
        page_inputs("configs/smoke.yaml")
    assert "trajectory_pool.json: missing" in str(raised.value)
    assert str(raised.value).endswith("python -m prefstudy run --config configs/smoke.yaml --to 03")
    missing = tmp_path / "data/smoke/02_trajectory_pool/trajectory_pool.json"
    with pytest.raises(Exception) as raised:
        load_pool(missing)
    assert str(raised.value).endswith("python -m prefstudy run --config configs/smoke.yaml --to 02")
    from prefstudy.planning.domain_files import load_planning_tasks

    with pytest.raises(ArtifactError) as raised:
        load_planning_tasks(tmp_path / "data/smoke/01_pddl_domain")
    assert str(raised.value).endswith("python -m prefstudy run --config configs/smoke.yaml --to 01 --force")
