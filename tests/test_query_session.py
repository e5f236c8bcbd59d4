"""Notebook 09 served by Voilà, answered by a scripted participant in a real browser (issue 15).

Debian's Chromium driven by Playwright (no browser download), on the smoke chain's artifacts.
"""

import json
import os
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from prefstudy.core.artifacts import load_npz
from prefstudy.data.dataset import load_choice_model
from prefstudy.data.users import noise_free_choices
from tests.conftest import ROOT

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytest.importorskip("playwright.sync_api", reason="playwright is not installed (make test installs it)")
if not Path(CHROMIUM).is_file():
    pytest.skip("Debian's chromium is not installed (make test installs it)", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402

from tests.test_browser import free_port  # noqa: E402

PREFERENCE = 7  # the scripted participant's preference (noise-free)
BUTTON = {0: "A", 1: "B", 2: "no preference"}  # prefstudy.data.users codes A, B, NONE
SCREENSHOT = ROOT / "figures/default/query_session.png"
LOOK_S = 1.0  # the participant looks at each pair this long (the page ignores clicks in its first 0.6 s: repeats)


@pytest.fixture
def voila(chain):
    port = free_port()
    env = {**os.environ, "MPLBACKEND": "agg"}  # chain's PREFSTUDY_DATA / _FIGURES are set by its fixture
    server = subprocess.Popen([str(ROOT / ".venv/bin/voila"), "notebooks/09_query_session.ipynb", "--no-browser",
                               f"--port={port}", "--Voila.ip=127.0.0.1", '--TagRemovePreprocessor.remove_cell_tags={"reader"}'],
                              cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 90
    while time.time() < deadline:  # until the server answers
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status", timeout=2)
            break
        except OSError:
            time.sleep(0.3)
    yield f"http://127.0.0.1:{port}/", chain / "data/smoke"
    server.terminate()
    server.wait(timeout=20)


def wait_for_query(page, number) -> None:
    page.wait_for_selector(f"[data-query='{number}']", timeout=120_000)


def shown(page) -> tuple[str, tuple[int, int]]:
    text = page.inner_text("small[data-pair]")
    a, b = page.get_attribute("small[data-pair]", "data-pair").split(",")
    return text.split("session ")[1].split(" ")[0], (int(a), int(b))


def answer_for(costs, tau, pair) -> str:
    code = noise_free_choices(costs[[pair[0]], PREFERENCE], costs[[pair[1]], PREFERENCE], tau)[0]
    return BUTTON[int(code)]


def saved(folder, session_id) -> dict:
    return json.loads((folder / "sessions" / f"{session_id}.json").read_text())


def test_a_participant_answers_ten_queries(voila):
    url, data = voila
    costs = np.asarray(load_npz(data / "03_simulated_users/costs.npz")["costs"])
    choice = load_choice_model(data / "03_simulated_users")
    wait = time.sleep
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1440, "height": 1000})
        page.goto(url + "?config=configs/smoke.yaml", timeout=120_000)
        wait_for_query(page, 1)
        assert "participants' page" not in page.inner_text("body")  # the reader's cell (tag "reader") is left out
        session_id, pair = shown(page)
        page.get_by_role("button", name=answer_for(costs, choice.tau, pair), exact=True).dblclick()
        wait_for_query(page, 2)
        wait(LOOK_S)  # a second click's callback, if any, has run by now
        assert len(saved(data, session_id)["answers"]) == 1  # the double click recorded one answer
        for number in range(2, 11):
            if number == 6:  # a plain reload starts a new session and loses nothing; the URL resumes the old one
                page.reload(timeout=120_000)
                wait_for_query(page, 1)
                assert shown(page)[0] != session_id and len(saved(data, session_id)["answers"]) == 5
                page.goto(url + f"?config=configs/smoke.yaml&session={session_id}", timeout=120_000)
                wait_for_query(page, 6)
            current, pair = shown(page)
            assert current == session_id
            wait(LOOK_S)
            if number == 7:  # mid-session: the two storyboards and the marginals after six answers
                page.screenshot(path=str(SCREENSHOT), full_page=True)
            page.get_by_role("button", name=answer_for(costs, choice.tau, pair), exact=True).click()
            wait_for_query(page, number + 1 if number < 10 else "done")
        record = saved(data, session_id)
        assert record["complete"] and [a["query"] for a in record["answers"]] == list(range(1, 11))
        # the page's inferred preference is the exact posterior's MAP for those answers
        pairs = np.array([a["pair"] for a in record["answers"]])
        codes = np.array([{"A": 0, "B": 1, "none": 2}[a["answer"]] for a in record["answers"]])
        likelihood = choice.probabilities(costs[pairs[:, 0]], costs[pairs[:, 1]], record["assumed_beta"])  # (L, |P|, 3)
        posterior = np.log(np.maximum(likelihood[np.arange(10), :, codes], 1e-300)).sum(axis=0)
        assert int(page.get_attribute("[data-preference]", "data-preference")) == int(np.argmax(posterior))
        assert SCREENSHOT.stat().st_size > 10_000
        # a sessions folder that cannot be written: the page says so, and the answer is not lost from view
        shutil.move(data / "sessions", data / "sessions_kept")
        (data / "sessions").write_text("not a folder")
        page.goto(url + "?config=configs/smoke.yaml", timeout=120_000)
        wait_for_query(page, 1)
        wait(LOOK_S)
        page.get_by_role("button", name="A", exact=True).click()
        page.wait_for_selector(".save-error", timeout=60_000)
        assert "the session cannot be saved" in page.inner_text(".save-error")
        browser.close()
