"""The protocol-level participant of ``benchmarks/bench_server.py`` really completes a session on
the served page (its answers in the session file, each the trajectory of the button it pressed),
and the page kernels' timing records (:mod:`prefstudy.session.kernel_timing`) hold one record
per screen it met: so the benchmark cannot silently measure nothing. On stages 01–03 of the
smoke study (all the page reads)."""

import asyncio
import os
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PLANNER_CACHE, run_chain

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def smoke_page_data(tmp_path_factory):
    """The smoke study's stages 01–03, once for this module."""
    import shutil

    tmp = tmp_path_factory.mktemp("page_data")
    shutil.copytree(PLANNER_CACHE, tmp / "data/planner_cache")
    result = run_chain(tmp, "--to", "03")
    assert result.returncode == 0, result.stderr[-3000:]
    return tmp / "data"


def test_a_protocol_participant_completes_a_session_and_the_kernel_times_every_screen(smoke_page_data, tmp_path):
    from prefstudy.session.files import read_session
    from prefstudy.session.kernel_timing import read_timings, sessions_timed, timing_environment
    from prefstudy.session.page import write_participant_notebook
    from prefstudy.session.serving import page_server
    from tests.test_browser import free_port
    from tests.voila_client import BUTTONS, ProtocolParticipant, run_protocol_participants

    served = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", tmp_path / "09_query_session.ipynb")
    env = {**os.environ, "PREFSTUDY_DATA": str(smoke_page_data), **timing_environment(tmp_path / "timing")}
    port = free_port()
    with page_server(served, port, 0, env=env, cwd=ROOT):
        url = f"http://127.0.0.1:{port}/?config=configs/smoke.yaml"
        (visit,) = asyncio.run(run_protocol_participants([ProtocolParticipant(url, np.random.default_rng(3), 0.3)]))
    assert visit.problems == [] and visit.finished
    record = read_session(smoke_page_data / "smoke/sessions" / f"{visit.session}.json")
    assert record.complete and record.stated_preference is not None and record.finished_at is not None
    questions = [c for c in visit.clicks if c.step == "query"]
    assert [c.query for c in questions] == list(range(1, record.queries_total + 1)) == [a["query"] for a in record.answers]
    sides = {BUTTONS["left"]: 0, BUTTONS["right"]: 1}
    for click, answer in zip(questions, record.answers):
        preferred = {"A": answer["pair"][0], "B": answer["pair"][1]}.get(answer["answer"])
        assert int(click.shown[0]) == answer["left"]  # the question it saw is the one recorded
        assert (preferred is None) if click.pressed == BUTTONS["none"] else preferred == int(click.shown[sides[click.pressed]])
    records = read_timings(tmp_path / "timing")
    (mine,) = [r for r in records.values() if any(x.get("session") == visit.session for x in r)]
    states = [(r["step"], r["query"]) for r in mine if r["event"] == "state"]
    assert states == [("consent", None), ("instructions", None), *((("query", q)) for q in range(1, 11)), ("state", None),
                      ("reveal", None), ("finished", None)]
    (timed,) = [t for t in sessions_timed(records) if t.session == visit.session]  # what the benchmark reads
    assert [(s.step, s.query) for s in timed.screens] == states[1:]  # every click joined to the screen it led to
    assert sum(s.answer for s in timed.screens) == record.queries_total
    assert all(0 <= s.kernel_s < 60 and s.handled - 60 < s.sent <= s.handled for s in timed.screens)


def test_a_pre_started_kernel_slow_to_start_still_serves_its_visitor(smoke_page_data, tmp_path):
    """Kernels pre-started together on a busy core answer late: with 50 started at once on one
    core, one took longer than the 60 s Voilà's executor waits by default, and Voilà handed it to a
    visitor as a page that never loads ("Running …", no kernel id). ``VoilaExecutor.startup_timeout``
    in voila.json lets such a kernel finish starting; here the pool's one kernel is held 70 s
    before it starts (tests/hooks/sitecustomize.py), and its visitor still completes a session."""
    from prefstudy.session.page import write_participant_notebook
    from prefstudy.session.serving import page_server
    from tests.optimizer_steps import slow_kernel_start_env
    from tests.test_browser import free_port
    from tests.voila_client import ProtocolParticipant, run_protocol_participants

    served = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", tmp_path / "09_query_session.ipynb")
    env = slow_kernel_start_env({**os.environ, "PREFSTUDY_DATA": str(smoke_page_data)}, 70)
    port, log = free_port(), tmp_path / "voila.log"
    with open(log, "wb") as output, page_server(served, port, 1, env=env, cwd=ROOT, refill_s=600, output=output):
        url = f"http://127.0.0.1:{port}/?config=configs/smoke.yaml"
        (visit,) = asyncio.run(run_protocol_participants([ProtocolParticipant(url, np.random.default_rng(4), 0.5)]))
    assert visit.problems == [] and visit.finished and visit.session, log.read_text(errors="replace")[-4000:]
