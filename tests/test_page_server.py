"""The page server's shared parts: one model process for every kernel, and storyboards drawn
once for every kernel (a file cache verified by its hash). Both must give each kernel exactly
what its own child process and its own drawing would."""

import functools
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from prefstudy.core.errors import ArtifactError
from tests.conftest import ROOT
from tests.model_loads import LOADS_ENV, counted_adder, failing_load


def _model_server(tmp_path, key):
    from prefstudy.session.model_server import serve_models  # noqa: F401 - the child imports it

    address = str(tmp_path / "models.sock")
    env = {**os.environ, LOADS_ENV: str(tmp_path / "loads.txt"), "PYTHONPATH": str(ROOT)}
    server = subprocess.Popen([sys.executable, "-c", "from prefstudy.session.model_server import serve_models; "
                               f"serve_models({address!r}, {key!r}, {os.getpid()})"], env=env, cwd=ROOT)
    deadline = time.time() + 30
    while not os.path.exists(address) and time.time() < deadline:
        time.sleep(0.05)
    return server, address


def test_one_model_process_serves_every_kernel_and_loads_each_model_once(tmp_path):
    """Three kernels asking for the same model share one load; another model is loaded apart;
    errors of the load and of a prediction reach the kernel that asked; a wrong key and a
    server that has ended are one-line errors, not a hang."""
    from prefstudy.session.model_server import SharedModel, new_key

    key = new_key()
    server, address = _model_server(tmp_path, key)
    try:
        kernels = [SharedModel(address, key, counted_adder, 1.0) for _ in range(3)]
        other = SharedModel(address, key, counted_adder, 10.0)
        queries, choices = np.ones((1, 2, 2)), np.full((1, 2, 2), 2.0)
        assert all(k(queries, choices).tolist() == [[[4.0, 4.0], [4.0, 4.0]]] for k in kernels)
        assert other(queries, choices)[0, 0, 0] == 13.0
        assert kernels[0](np.zeros(1), np.ones(1)).tolist() == [2.0]  # call after call
        assert sorted((tmp_path / "loads.txt").read_text().split()) == ["1.0", "10.0"]  # one load per model
        kernels[1].close()
        assert kernels[2](np.zeros(1), np.zeros(1)).tolist() == [1.0]  # one kernel gone: the others go on
        with pytest.raises(ValueError, match="no model here"):
            SharedModel(address, key, failing_load)(queries, choices)
        with pytest.raises(ValueError):
            kernels[0](np.zeros(3), np.zeros(2))  # the prediction fails; the connection lives on
        assert kernels[0](np.zeros(1), np.zeros(1)).tolist() == [1.0]
        with pytest.raises(ArtifactError, match="cannot be reached"):
            SharedModel(address, new_key(), counted_adder, 1.0)(queries, choices)
    finally:
        server.kill()
        server.wait()
    with pytest.raises(ArtifactError, match="has ended"):
        kernels[0](queries, choices)
    with pytest.raises(ArtifactError, match="cannot be reached"):
        SharedModel(address, key, counted_adder, 1.0)(queries, choices)


def test_a_kernel_under_the_page_server_uses_its_model_process_and_keeps_answers_when_it_dies(smoke_model, tmp_path, monkeypatch):
    """model_predictor gives a kernel the server's model when the page server set its address,
    with the predictions of the kernel's own child process; when the server is gone, the
    participant's answer is still saved, without the model's guess, and the experimenter is told."""
    from prefstudy.session.material import page_material
    from prefstudy.session.model_process import ModelProcess, model_predictor
    from prefstudy.session.model_server import ADDRESS_ENV, KEY_ENV, SharedModel, new_key
    from prefstudy.session.query import open_session

    config, space, pool, models = smoke_model
    key = new_key()
    server, address = _model_server(tmp_path, key)
    monkeypatch.setenv(ADDRESS_ENV, address)
    monkeypatch.setenv(KEY_ENV, key)
    try:
        shared = model_predictor(config, space, pool, models, "compositional_single_1")
        assert isinstance(shared, SharedModel)
        queries, choices = np.array([[[0, 1], [2, 3], [1, 4]]]), np.array([[0, 2, 1]])
        monkeypatch.delenv(ADDRESS_ENV)
        own = model_predictor(config, space, pool, models, "compositional_single_1")
        assert isinstance(own, ModelProcess)
        (name, marginals, preference), (own_name, own_marginals, own_preference) = shared(queries, choices), own(queries, choices)
        own.close()
        assert name == own_name == "compositional_single_1" and preference == own_preference
        assert all(np.array_equal(a, b) for a, b in zip(marginals, own_marginals))

        page_material.cache_clear()
        material = page_material(str(ROOT / "configs/smoke.yaml"), "1", 0)
        arguments = {**material.session_arguments(), "predict": shared}
        participant = open_session(material.study, {"session": ""}, tmp_path / "sessions", strategy="random", episode=0,
                                   queries=3, rng=np.random.default_rng(0), **arguments)
        assert participant.answer(1, "A") and participant.session.answers[0]["robot_map"]["model"] == "compositional_single_1"
        server.kill()
        server.wait()
        assert participant.answer(2, "B")  # the model is gone; the answer is not
        assert participant.session.answers[1]["robot_map"] == {"exact_posterior_map": participant.session.answers[1]["robot_map"]
                                                              ["exact_posterior_map"], "model": None, "model_map": None}
        assert "has ended" in participant.model_error
        from prefstudy.session.files import read_session, session_path

        assert len(read_session(session_path(tmp_path / "sessions", participant.session.session_id)).answers) == 2
    finally:
        server.kill()
        server.wait()
        page_material.cache_clear()


def test_storyboards_are_drawn_once_for_every_kernel_and_a_torn_file_is_drawn_again(smoke_chain, tmp_path, monkeypatch):
    """The cache gives the bytes a drawing gives; a second reader draws nothing; a file that does
    not match its hash is drawn again, never shown; the predrawing covers every pair of the
    episode in both orders, the example and the reveal."""
    from prefstudy.session import drawings
    from prefstudy.session.drawings import (
        StoryboardCache,
        cached_storyboards,
        page_storyboards,
        predraw_storyboards,
        storyboards_svg,
    )
    from prefstudy.session.material import page_inputs
    from prefstudy.session.page import example_pair

    tmp, _ = smoke_chain
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp / "data"))
    study, pool, candidates = page_inputs(str(ROOT / "configs/smoke.yaml"))
    cache = StoryboardCache(tmp_path / "storyboards")
    shown = page_storyboards(pool, candidates, 0, example_pair(candidates, 0))
    pairs = candidates.pairs[candidates.episode == 0]
    assert len(shown) == 2 * len(pairs) + 1 + len(set(pool.optimal[0]))
    assert predraw_storyboards(pool, shown, cache, workers=2) == len(set(shown))
    assert predraw_storyboards(pool, shown, cache) == 0  # all there: nothing drawn

    monkeypatch.setattr(drawings, "storyboards_svg", functools.partial(pytest.fail, "drew what the cache has"))
    ids, titles = shown[1]
    from_cache = cached_storyboards(pool, ids, titles, StoryboardCache(cache.folder))
    monkeypatch.undo()
    assert from_cache == storyboards_svg(pool, ids, titles)

    file = cache.folder / f"{cache.key(pool.trajectories[ids[0]], titles[0], max(len(pool.trajectories[i]) for i in ids))}.svg"
    file.write_bytes(file.read_bytes().replace(b"<svg", b"<svg data-torn='1'", 1))
    assert cache.read(file.stem) is None
    assert cached_storyboards(pool, ids, titles, cache) == storyboards_svg(pool, ids, titles)
    assert cache.read(file.stem) == storyboards_svg(pool, ids, titles)[0]  # drawn again, and kept
