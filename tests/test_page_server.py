"""The page server's shared parts: one model process for every kernel, and storyboards drawn
once for every kernel (a file cache verified by its hash). Both must give each kernel exactly
what its own child process and its own drawing would."""

import functools
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from prefstudy.core.errors import ArtifactError
from tests.conftest import ROOT
from tests.model_loads import LOADS_ENV, counted_adder, failing_load
from tests.test_sessions import _Sketches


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
    from prefstudy.session.model_process import ModelUnavailable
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
        with pytest.raises(ModelUnavailable, match=r"did not load \(ValueError: no model here\)"):
            SharedModel(address, key, failing_load)(queries, choices)
        with pytest.raises(ModelUnavailable, match="prediction failed .ValueError"):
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
    from prefstudy.session.chooser import example_pair
    from prefstudy.session.drawings import (
        StoryboardCache,
        cached_storyboards,
        page_storyboards,
        predraw_storyboards,
        storyboards_svg,
    )
    from prefstudy.session.material import page_inputs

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


# -- the model path's failures: no answer lost, no click held --------




def _experimenter_page(tmp_path, predict, queries: int = 6):
    """An experimenter's page (panel shown, no browser) on a session of 27 synthetic preferences
    whose model is ``predict``."""
    from types import SimpleNamespace

    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.planning.preferences import preference_space
    from prefstudy.session.page import QueryPage
    from prefstudy.session.query import QuerySession

    costs = np.random.default_rng(0).normal(size=(40, 27))
    candidates = QueryPool(np.array([[i, i + 1] for i in range(39)]), np.zeros(39, dtype=np.int64), costs)
    session = QuerySession(StudyConfig(name="t"), candidates=candidates, choice=ChoiceModel(0.1, 1.0), assumed_beta=10.0,
                           strategy="information_gain", episode=0, queries=queries, folder=tmp_path / "sessions",
                           rng=np.random.default_rng(0), predict=predict, mode="experimenter")
    space = preference_space(StudyConfig(name="t"))
    page = QueryPage(session, SimpleNamespace(optimal=[list(range(space.size))]), space, experimenter=True, drawings=_Sketches())
    page.agree()
    page.start()
    return page


def _click(page, side: str = "left") -> float:
    """Click ``side`` as a participant who looked at the pair; the seconds the click took."""
    from prefstudy.session.screens import REPEAT_CLICK_S

    page.view.query.drawn_at -= REPEAT_CLICK_S
    started = time.monotonic()
    page.click(side)
    return time.monotonic() - started


def _on_disk(page) -> list[dict]:
    from prefstudy.session.files import read_session, session_path

    return read_session(session_path(page.session.folder, page.session.session.session_id)).answers


def _panel_error(page) -> str:
    """The learned model's line on the experimenter's panel ("" when it has none)."""
    import re

    found = re.search(r"<span class='model-error'[^>]*>(.*?)</span>", page.view.panel.children[0].value)
    return "" if found is None else found.group(1)


@pytest.mark.parametrize("where", ["in_the_kernel", "load_in_its_process", "prediction_in_its_process"])
def test_a_model_that_raises_loses_no_answer_and_the_panel_says_why(tmp_path, where):
    """The model's load or prediction raising RuntimeError, ValueError or EOFError (torch.load
    on a torn best_model.pt raises RuntimeError): every answer is saved, without the model's
    guess; the next answers go on; once the model answers again its guess is back; the
    experimenter's panel names the error in one bounded line."""
    from prefstudy.session.model_process import REASON_CHARS, ModelProcess
    from tests.faulty_loads import failing_then_working, raising_load

    errors = ("RuntimeError", "ValueError", "EOFError")
    predict = {"in_the_kernel": failing_then_working(errors),
               "load_in_its_process": ModelProcess(raising_load, "RuntimeError"),
               "prediction_in_its_process": ModelProcess(failing_then_working, errors)}[where]
    page = _experimenter_page(tmp_path, predict)
    try:
        for query in range(1, 7):
            _click(page, ("left", "right", "none")[query % 3])
            answers = _on_disk(page)
            assert len(answers) == query  # saved, whatever the model did
            fails = where == "load_in_its_process" or query <= len(errors)
            assert (answers[-1]["robot_map"]["model"] is None) == fails
            reason = _panel_error(page)
            if fails:
                expected = "RuntimeError" if where == "load_in_its_process" else errors[query - 1]
                assert expected in reason and "second line" not in reason and len(reason) <= REASON_CHARS + 80, reason
            else:
                assert reason == "" and answers[-1]["robot_map"]["model"] == "faulty"
        assert page.session.step == "state"  # the session went on to its end
    finally:
        if hasattr(predict, "close"):
            predict.close()


def test_a_torn_best_model_pt_loses_no_answer(smoke_model, tmp_path):
    """torch.load of a torn checkpoint (RuntimeError in the model's process): the answers are
    saved without the model's guess and the panel says the model did not load."""
    import shutil

    from prefstudy.session.model_process import ModelProcess, model_predictor

    config, space, pool, models = smoke_model
    torn = tmp_path / "05_train_model"
    shutil.copytree(models, torn)
    checkpoints = sorted(torn.rglob("best_model.pt"))
    assert checkpoints, "the smoke run has no best_model.pt"
    for checkpoint in checkpoints:
        checkpoint.write_bytes(checkpoint.read_bytes()[: checkpoint.stat().st_size // 2])
    predict = model_predictor(config, space, pool, torn, "compositional_single_1")
    assert isinstance(predict, ModelProcess)
    page = _experimenter_page(tmp_path, predict, queries=3)
    try:
        for query in range(1, 4):
            _click(page)
            assert len(_on_disk(page)) == query and _on_disk(page)[-1]["robot_map"]["model"] is None
            assert "did not load" in _panel_error(page), _panel_error(page)
    finally:
        predict.close()


def test_a_silent_connection_does_not_hold_up_a_kernel(tmp_path):
    """A local process that connects to the model server and says nothing: a kernel that
    connects after it gets its prediction at once (the handshake is off the accept loop), and the
    silent peer is dropped after the handshake's deadline."""
    import socket
    import threading

    from prefstudy.session.model_server import HANDSHAKE_S, SharedModel, new_key

    key = new_key()
    server, address = _model_server(tmp_path, key)
    silent = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        assert SharedModel(address, key, counted_adder, 1.0)(np.zeros(1), np.zeros(1)).tolist() == [1.0]  # the server is up
        silent.connect(address)
        started, replies = time.monotonic(), []
        kernel = threading.Thread(target=lambda: replies.append(SharedModel(address, key, counted_adder, 2.0)(np.zeros(1), np.ones(1))),
                                  daemon=True)
        kernel.start()
        kernel.join(HANDSHAKE_S * 3)  # on the old accept loop it waits for as long as the silent peer stays
        assert replies and replies[0].tolist() == [3.0], "the kernel got no prediction while a silent peer was connected"
        assert time.monotonic() - started < HANDSHAKE_S * 0.8, "the kernel waited for the silent peer's deadline"
        silent.settimeout(HANDSHAKE_S * 3)
        assert silent.recv(4096)  # the server's challenge; then, after the deadline, the end
        dropped = time.monotonic()
        while silent.recv(4096):
            pass
        assert time.monotonic() - dropped < HANDSHAKE_S * 2
    finally:
        silent.close()
        server.kill()
        server.wait()


def _kernels_model(kind: str, tmp_path):
    """A kernel's model (``kind``: "server", the page server's shared one, or "own", its own
    process) and the PID of the process that predicts."""
    from prefstudy.session.model_process import ModelProcess
    from prefstudy.session.model_server import SharedModel, new_key
    from tests.faulty_loads import working

    pid_file = tmp_path / "model.pid"
    if kind == "server":
        key = new_key()
        server, address = _model_server(tmp_path, key)
        return SharedModel(address, key, working, str(pid_file)), server, pid_file
    return ModelProcess(working, str(pid_file)), None, pid_file


@pytest.mark.parametrize("kind", ["server", "own"])
def test_a_stopped_model_process_costs_one_wait_and_keeps_every_answer(tmp_path, kind):
    """SIGSTOP of the model's process: the click returns within the request's deadline, the
    answer is saved without the model's guess and the panel says the model did not answer; the
    next clicks return at once; after SIGCONT the model's guesses are back."""
    import signal

    from prefstudy.session.model_process import REPLY_S

    predict, server, pid_file = _kernels_model(kind, tmp_path)
    page = _experimenter_page(tmp_path, predict, queries=10)
    try:
        _click(page)
        assert _on_disk(page)[-1]["robot_map"]["model"] == "faulty"
        pid = int(pid_file.read_text())
        os.kill(pid, signal.SIGSTOP)
        try:
            took = _click(page)
            assert took < REPLY_S + 3, f"the click took {took:.1f} s"
            assert len(_on_disk(page)) == 2 and _on_disk(page)[-1]["robot_map"]["model"] is None
            assert f"did not answer within {REPLY_S:g} s" in _panel_error(page)
            took = _click(page)
            assert took < 2, f"a second click on a stopped model took {took:.1f} s"
            assert len(_on_disk(page)) == 3 and "has not answered for" in _panel_error(page)
        finally:
            os.kill(pid, signal.SIGCONT)
        deadline = time.monotonic() + 30
        while _on_disk(page)[-1]["robot_map"]["model"] is None and time.monotonic() < deadline and not page.session.done:
            _click(page)
            time.sleep(0.2)
        assert _on_disk(page)[-1]["robot_map"]["model"] == "faulty" and _panel_error(page) == ""
    finally:
        predict.close()
        if server is not None:
            server.kill()
            server.wait()


def test_the_model_process_is_restarted_and_kernels_reconnect(tmp_path):
    """The page server's model process killed: the watch starts it again, and a kernel's next
    answers get the model's guesses again (one answer without them, at most a few)."""
    import signal

    from prefstudy.session.model_server import SharedModel, new_key
    from prefstudy.session.serving import ModelWatch

    key, address, said = new_key(), str(tmp_path / "models.sock"), []
    env = {**os.environ, LOADS_ENV: str(tmp_path / "loads.txt"), "PYTHONPATH": str(ROOT)}
    watch = ModelWatch([sys.executable, "-c", "from prefstudy.session.model_server import serve_models; "
                        f"serve_models({address!r}, {key!r}, {os.getpid()})"], env, None, give_up=lambda: None, say=said.append)
    try:
        kernel = SharedModel(address, key, counted_adder, 1.0)
        assert kernel(np.zeros(1), np.zeros(1)).tolist() == [1.0]
        first = watch.process.pid
        os.kill(first, signal.SIGKILL)
        deadline, reply = time.monotonic() + 60, None
        while reply is None and time.monotonic() < deadline:
            try:
                reply = kernel(np.zeros(1), np.zeros(1))
            except ArtifactError as error:
                assert "has ended" in str(error) or "cannot be reached" in str(error) or "did not" in str(error), error
                time.sleep(0.3)
        assert reply is not None and reply.tolist() == [1.0] and watch.process.pid != first
        assert said == ["the model process ended (exit code -9); starting it again"] and watch.failure is None
    finally:
        watch.stop()
    assert watch.process.poll() is not None


def test_a_model_process_that_keeps_ending_stops_the_page_server_with_one_line(tmp_path):
    """A model process that ends at once, every time: restarted RESTARTS times, then the watch
    gives up (the page server stops Voilà) and says why in one line."""
    import threading

    from prefstudy.session.serving import RESTARTS, ModelWatch

    gave_up, said = threading.Event(), []
    watch = ModelWatch([sys.executable, "-c", "raise SystemExit(3)"], dict(os.environ), subprocess.DEVNULL, gave_up.set, said.append)
    try:
        assert gave_up.wait(120)
    finally:
        watch.stop()
    assert len(said) == RESTARTS and watch.failure is not None and "\n" not in watch.failure
    assert f"ended {RESTARTS + 1} times" in watch.failure and "exit code 3" in watch.failure


# -- serving lives and dies as one -------------------------------------------------


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def busy_port():
    """A port held by another server (python -m http.server), as the experimenter's other work may hold it."""
    import socket

    port = _free_port()
    other = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    deadline = time.time() + 30
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            time.sleep(0.1)
    yield port
    other.kill()
    other.wait()


def test_a_busy_port_is_refused_up_front_with_one_line(busy_port, tmp_path):
    """``sessions serve`` on a port another server holds: one line naming the port, before any
    storyboard is drawn, and no address printed; page_server refuses it too; and waiting for
    Voilà is never satisfied by another process's listener."""
    from prefstudy.core.errors import PrefstudyError
    from prefstudy.session.serving import _wait_until_serving, page_server

    env = {**os.environ, "PREFSTUDY_DATA": str(tmp_path / "data"), "MPLBACKEND": "agg"}
    served = subprocess.run([sys.executable, "-m", "prefstudy", "sessions", "serve", "--config", "configs/smoke.yaml",
                             "--port", str(busy_port), "--out", str(tmp_path / "page.ipynb")],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert served.returncode != 0, served
    assert "http://" not in served.stdout and "storyboards" not in served.stdout
    lines = served.stderr.strip().splitlines()
    assert len(lines) == 1 and f"port {busy_port}" in lines[0] and "--port" in lines[0], served.stderr
    with pytest.raises(PrefstudyError, match=f"port {busy_port} on 127.0.0.1 is in use"):
        with page_server(tmp_path / "page.ipynb", busy_port):
            pass
    idle = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])  # alive, but listens nowhere
    try:
        with pytest.raises(PrefstudyError, match=f"did not listen on port {busy_port}"):
            _wait_until_serving(busy_port, idle, 2)
    finally:
        idle.kill()
        idle.wait()


def test_the_page_folder_of_a_killed_server_is_removed_on_the_next_start(tmp_path):
    """Folders of page servers that no longer run (their PID in the name) are removed; those of
    a live server, and an old-style folder whose socket still accepts, are kept."""
    import socket

    from prefstudy.session.serving import PAGE_FOLDER_PREFIX, remove_dead_page_folders

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = tmp_path / f"{PAGE_FOLDER_PREFIX}{gone.pid}-abc"
    alive = tmp_path / f"{PAGE_FOLDER_PREFIX}{os.getpid()}-abc"
    old_dead, old_alive = tmp_path / f"{PAGE_FOLDER_PREFIX}x1y2z3", tmp_path / f"{PAGE_FOLDER_PREFIX}q9w8e7"
    for folder in (dead, alive, old_dead, old_alive):
        folder.mkdir()
    (dead / "models.sock").write_text("")
    young = tmp_path / f"{PAGE_FOLDER_PREFIX}r5t6y7"  # an older version's server starting: no socket yet
    young.mkdir()
    with socket.socket(socket.AF_UNIX) as listener:
        listener.bind(str(old_alive / "models.sock"))
        listener.listen()
        for folder in (old_dead, old_alive):  # older than a starting server's
            os.utime(folder, (time.time() - 3600, time.time() - 3600))
        assert sorted(remove_dead_page_folders(tmp_path)) == sorted([dead, old_dead])
    assert alive.is_dir() and old_alive.is_dir() and young.is_dir() and not dead.exists()


# -- the URL selects, it names no file; a refused visit is one sentence and one line --


def test_the_url_selects_a_config_by_name_and_names_no_file(isolated, monkeypatch):
    """``?config=`` takes a name of configs/ (or configs/NAME.yaml); a path, a traversal or an
    unknown name is refused (the visitor's sentence, one terminal line naming the key), the
    page keeps its own config, and no file outside configs/ is ever loaded as a config."""
    from urllib.parse import urlencode

    from prefstudy.session import material
    from prefstudy.session.links import LINK_NOT_VALID, page_settings

    loaded = []
    monkeypatch.setattr(material, "load_config", lambda path: loaded.append(str(path)) or pytest.fail(f"loaded {path}"))
    own = "configs/smoke.yaml"
    for value in ("/etc/passwd", "../../etc/passwd", "configs/../../../etc/passwd", f"{ROOT}/configs/smoke.yaml", "smoke.yaml",
                  "configs/smoke.yml", "nosuch", "configs/nosuch.yaml", "", "smoke\n"):
        monkeypatch.setenv("QUERY_STRING", urlencode({"config": value, "experimenter": "1"}))
        settings = page_settings(own, "")
        assert settings["config"] == own and settings["session"] == "", value
        refusal = settings["refusal"]
        assert refusal is not None and refusal.visitor == LINK_NOT_VALID, value
        assert "key 'config'" in refusal.terminal and "\n" not in refusal.terminal and "configs/" in refusal.terminal, refusal
    for value in ("smoke", "configs/smoke.yaml"):  # the page's own config, by name
        monkeypatch.setenv("QUERY_STRING", urlencode({"config": value}))
        assert page_settings(own, "") == {"config": own, "session": "", "experimenter": False, "refusal": None}
    assert loaded == []
    monkeypatch.undo()
    monkeypatch.setenv("PREFSTUDY_DATA", str(isolated / "data"))
    monkeypatch.setenv("QUERY_STRING", "config=default")  # a config of configs/ whose stages have not run here
    settings = page_settings(own, "")
    assert settings["config"] == own and "key 'config'" in settings["refusal"].terminal and "--to 03" in settings["refusal"].terminal


def test_a_visit_the_page_cannot_serve_shows_one_sentence_and_the_terminal_one_line(tmp_path, monkeypatch, capfd):
    """A wrong, missing or unreadable ?session= and a refused ?config=: the visitor reads one
    sentence (no path, no traceback) and the terminal gets one line naming the key or file."""
    from prefstudy.core.config import StudyConfig
    from prefstudy.data.users import ChoiceModel
    from prefstudy.evaluation.active import QueryPool
    from prefstudy.session.links import CANNOT_CONTINUE, LINK_NOT_VALID, PageRefusal, page_settings
    from prefstudy.session.page import session_widgets
    from prefstudy.session.query import open_session

    costs = np.random.default_rng(0).normal(size=(40, 27))
    arguments = {"candidates": QueryPool(np.array([[i, i + 1] for i in range(39)]), np.zeros(39, dtype=np.int64), costs),
                 "choice": ChoiceModel(0.1, 1.0), "assumed_beta": 10.0, "strategy": "information_gain", "episode": 0, "queries": 10,
                 "rng": np.random.default_rng(0)}
    folder = tmp_path / "sessions"
    folder.mkdir()
    (folder / "20250101T000000-0badf11e.json").write_text('{"format": 2, "answers": [')  # torn
    monkeypatch.setenv("QUERY_STRING", "config=/etc/passwd")
    cases = {"../../etc/passwd": (LINK_NOT_VALID, "key 'session'"),
             "20250101T000000-deadbeef": (LINK_NOT_VALID, "no such session"),
             "20250101T000000-0badf11e": (CANNOT_CONTINUE.format("its saved answers cannot be read"), "0badf11e.json"),
             "refused URL": (LINK_NOT_VALID, "key 'config'")}
    for session, (sentence, named) in cases.items():
        settings = page_settings("configs/smoke.yaml", "") if session == "refused URL" else {"session": session}
        refusal = open_session(StudyConfig(name="t"), settings, folder, **arguments)
        assert isinstance(refusal, PageRefusal) and refusal.visitor == sentence, (session, refusal)
        shown = session_widgets(refusal, material=None).value
        assert sentence.replace("'", "&#x27;") in shown and "passwd" not in shown and "/" not in shown.split("</h3>")[0]
        terminal = capfd.readouterr().err.splitlines()
        assert len(terminal) == 1 and terminal[0].startswith("query page refused a visit: ") and named in terminal[0], terminal
        assert "Traceback" not in terminal[0]
    assert sorted(p.name for p in folder.iterdir()) == ["20250101T000000-0badf11e.json"]  # nothing written


# ``sessions serve`` as the experimenter runs it, but without drawing the episode's storyboards
# ahead (they are tested above; a refused visit draws none): what is tested is its processes.
SERVE_WITHOUT_PREDRAW = ("import sys; import prefstudy.session.serving as serving; "
                         "serving.draw_page_storyboards = lambda config, episode: (0, 0); "
                         "from prefstudy.chain.cli import main; sys.exit(main(sys.argv[1:]))")


def _start_serve(tmp_path, port: int, pool: int, log_name: str) -> tuple[subprocess.Popen, Path]:
    """``sessions serve`` on the smoke study, its output in ``tmp_path / log_name``, once it
    prints its address (or fails)."""
    log = tmp_path / log_name
    with log.open("w") as out:
        serve = subprocess.Popen([sys.executable, "-c", SERVE_WITHOUT_PREDRAW, "sessions", "serve", "--config", "configs/smoke.yaml",
                                  "--port", str(port), "--pool", str(pool), "--out", str(tmp_path / "page.ipynb")],
                                 cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "MPLBACKEND": "agg"})
    deadline = time.time() + 300
    while "Query session: open" not in log.read_text() and serve.poll() is None and time.time() < deadline:
        time.sleep(0.5)
    assert f"open http://127.0.0.1:{port}/" in log.read_text(), log.read_text()[-3000:]
    return serve, log


def _visit(port: int, query: str) -> str:
    """The page's HTML for ``?query`` (Voilà runs the notebook for the request)."""
    from urllib.request import urlopen

    with urlopen(f"http://127.0.0.1:{port}/?{query}", timeout=300) as response:
        assert response.status == 200
        return response.read().decode()


def test_sessions_serve_dies_as_one_refuses_bad_links_and_its_leftovers_are_removed(chain, tmp_path):
    """``sessions serve``: a ?config= path or a ?session= traversal shows the visitor the page's
    one sentence (not Voilà's cell error) and gives the terminal one line, no traceback; after
    kill -9 of serve, Voilà, its kernels and the model process are gone within seconds and the
    port is free; its page folder, left behind, is removed by the next start; SIGTERM stops
    that one, Voilà and its folder with it."""
    import glob
    import signal
    import socket
    import tempfile

    import psutil

    from prefstudy.session.links import LINK_NOT_VALID
    from prefstudy.session.serving import PAGE_FOLDER_PREFIX

    port = _free_port()
    serve, log = _start_serve(tmp_path, port, pool=1, log_name="serve.log")
    try:
        for query, key in (("config=/etc/passwd", "key 'config'"), ("session=../../etc/passwd", "key 'session'")):
            page = _visit(port, query)
            assert LINK_NOT_VALID in page and "There was an error when executing cell" not in page, page[-2000:]
            deadline = time.time() + 30
            while key not in log.read_text() and time.time() < deadline:
                time.sleep(0.2)
            refused = [line for line in log.read_text().splitlines() if line.startswith("query page refused a visit")]
            assert refused and key in refused[-1] and "Traceback" not in log.read_text(), log.read_text()[-3000:]
        processes = psutil.Process(serve.pid).children(recursive=True)
        commands = [" ".join(p.cmdline()) for p in processes]
        assert any("voila" in c for c in commands) and any("serve_models" in c for c in commands), commands
        assert any("ipykernel" in c for c in commands), commands  # the pre-started kernel, at least
        folders = glob.glob(os.path.join(tempfile.gettempdir(), f"{PAGE_FOLDER_PREFIX}{serve.pid}-*"))
        assert len(folders) == 1
    finally:
        serve.kill()
        serve.wait()
    gone, alive = psutil.wait_procs(processes, timeout=30)
    assert not alive, [" ".join(p.cmdline()) for p in alive]
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
    assert os.path.isdir(folders[0])  # the killed server could not remove it

    again, _ = _start_serve(tmp_path, port, pool=0, log_name="again.log")
    try:
        assert not os.path.exists(folders[0])
        voila = [p for p in psutil.Process(again.pid).children(recursive=True) if "voila" in " ".join(p.cmdline())]
        own = glob.glob(os.path.join(tempfile.gettempdir(), f"{PAGE_FOLDER_PREFIX}{again.pid}-*"))
        again.send_signal(signal.SIGTERM)
        again.wait(timeout=60)
    finally:
        again.kill()
        again.wait()
    assert voila and not psutil.wait_procs(voila, timeout=30)[1] and own and not any(os.path.exists(f) for f in own)
