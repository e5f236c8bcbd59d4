"""Notebook 09 served by Voilà, answered by scripted participants in a real browser: one by
hand-written steps, two windows on one session, and five at once on a busy machine.

Debian's Chromium driven by Playwright (no browser download), on the smoke chain's artifacts.
Screenshots go to ``runs/test-artifacts/`` (README figures come from ``make publish`` alone).
"""

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from prefstudy.core.artifacts import load_npz
from prefstudy.core.config import load_config
from prefstudy.data.dataset import load_choice_model
from prefstudy.data.users import noise_free_choices
from tests.conftest import ROOT

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytest.importorskip("playwright.sync_api", reason="playwright is not installed (make test installs it)")
if not Path(CHROMIUM).is_file():
    pytest.skip("Debian's chromium is not installed (make test installs it)", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402

from tests.test_browser import SCREENSHOTS as ARTIFACTS  # noqa: E402  (runs/test-artifacts/, or PREFSTUDY_SCREENSHOTS)
from tests.test_browser import free_port  # noqa: E402

PREFERENCE = 7  # the scripted participant's preference (noise-free)
SCREENSHOT = ARTIFACTS / "query_session.png"
FINAL_SCREENSHOT = ARTIFACTS / "query_session_final.png"
LOOK_S = 1.0  # the participant looks at each pair this long (the page ignores clicks in its first 0.25 s: repeats)


def serve(chain, pool: int = 0, **parameters):
    """Notebook 09 (with the experimenter's ``parameters``) served on the chain's artifacts as
    ``make session`` serves it (one model process for every kernel, storyboards kept for every
    kernel), with ``pool`` kernels pre-started, 0 for none."""
    from prefstudy.session.page import write_participant_notebook
    from prefstudy.session.serving import page_server

    port = free_port()
    served = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", chain / "session/09_query_session.ipynb", **parameters)
    with page_server(served, port, pool, cwd=ROOT):  # the chain's PREFSTUDY_DATA / _FIGURES are set by its fixture
        yield f"http://127.0.0.1:{port}/", chain / "data/smoke"


@pytest.fixture
def voila(chain):
    yield from serve(chain)


@pytest.fixture
def voila_preheated(chain):
    yield from serve(chain, pool=1)


@pytest.fixture
def voila_learned(chain):
    # the smoke run trains the compositional model at β = 1 only
    yield from serve(chain, strategy="learned_information_gain", assumed_beta="1")


def page_state(page) -> dict:
    """The page's state, mirrored in its hidden ``span.page-state`` (step, query, left, right, session)."""
    page.wait_for_selector("span.page-state", state="attached", timeout=120_000)
    return page.evaluate("() => ({...document.querySelector('span.page-state').dataset})")


def wait_for_step(page, step, query=None) -> dict:
    selector = f"span.page-state[data-step='{step}']" + (f"[data-query='{query}']" if query is not None else "")
    page.wait_for_selector(selector, state="attached", timeout=120_000)
    return page_state(page)


def answer_for(costs, tau, left, right) -> str:
    """The button a noise-free participant with PREFERENCE clicks for the pair shown."""
    code = noise_free_choices(costs[[left], PREFERENCE], costs[[right], PREFERENCE], tau)[0]
    return ("I prefer A", "I prefer B", "No preference")[int(code)]


def saved(folder, session_id) -> dict:
    return json.loads((folder / "sessions" / f"{session_id}.json").read_text())


def inside_viewport(page, name) -> bool:
    box = page.get_by_role("button", name=name, exact=True).bounding_box()
    size = page.viewport_size
    return box is not None and box["y"] >= 0 and box["y"] + box["height"] <= size["height"] and box["x"] + box["width"] <= size["width"]


def state_my_preference(page, space) -> None:
    """Answer the questions about the participant's own preference (PREFERENCE)."""
    from prefstudy.session.page_text import question

    for sub, value in zip(space.sub_preferences, space.value_indices[PREFERENCE]):
        words = dict((i, w) for w, i in question(sub)[1])[int(value)]
        group = page.locator(".widget-radio-box").nth(list(space.sub_preferences).index(sub))
        group.get_by_label(words, exact=True).check()


def test_a_participant_answers_ten_queries(voila):
    from prefstudy.planning.preferences import preference_space

    url, data = voila
    costs = np.asarray(load_npz(data / "03_simulated_users/costs.npz")["costs"])
    choice = load_choice_model(data / "03_simulated_users")
    space = preference_space(load_config(ROOT / "configs/smoke.yaml"))
    wait = time.sleep
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.goto(url + "?config=configs/smoke.yaml", timeout=120_000)
        session_id = wait_for_step(page, "consent")["session"]
        assert "participants' page" not in page.inner_text("body")  # the reader's cell (tag "reader") is left out
        page.get_by_role("button", name="I agree, start").click()
        wait_for_step(page, "instructions")
        page.get_by_role("button", name="Start the questions").click()
        state = wait_for_step(page, "query", 1)
        body = page.inner_text("body")
        assert session_id not in body and "trajectory" not in body and "posterior" not in body  # blind
        assert all(inside_viewport(page, n) for n in ("I prefer A", "I prefer B", "No preference"))  # no scrolling at 1366x768
        wait(LOOK_S)  # the participant looks at the pair (a click in the first 0.25 s would count as a repeat)
        page.get_by_role("button", name=answer_for(costs, choice.tau, int(state["left"]), int(state["right"])), exact=True).dblclick()
        wait_for_step(page, "query", 2)
        wait(LOOK_S)  # a second click's callback, if any, has run by now
        assert len(saved(data, session_id)["answers"]) == 1  # the double click recorded one answer
        for number in range(2, 11):
            if number == 6:  # a plain reload starts a new session and loses nothing; the URL resumes the old one
                page.reload(timeout=120_000)
                assert wait_for_step(page, "consent")["session"] != session_id and len(saved(data, session_id)["answers"]) == 5
                page.goto(url + f"?config=configs/smoke.yaml&session={session_id}", timeout=120_000)
                wait_for_step(page, "query", 6)
            state = page_state(page)
            assert state["session"] == session_id
            wait(LOOK_S)
            if number == 7:
                page.screenshot(path=str(SCREENSHOT))  # what a participant sees at 1366x768
            page.get_by_role("button", name=answer_for(costs, choice.tau, int(state["left"]), int(state["right"])), exact=True).click()
            if number < 10:
                wait_for_step(page, "query", number + 1)
        wait_for_step(page, "state")
        record = saved(data, session_id)
        assert record["complete"] and [a["query"] for a in record["answers"]] == list(range(1, 11))
        pairs = [tuple(a["pair"]) for a in record["answers"]]
        assert len(set(pairs)) == 10  # never a pair twice, across the resume
        lefts = [a["left"] == a["pair"][0] for a in record["answers"]]
        assert sum(lefts) == 5  # A on the left in half of the queries, across the resume
        save = page.get_by_role("button", name="Save my answers")
        assert save.is_disabled() and page.locator("[data-preference]").count() == 0  # nothing revealed before it is asked
        assert saved(data, session_id)["revealed_preference"] is None
        state_my_preference(page, space)
        page.wait_for_function("() => [...document.querySelectorAll('button')].some(b => b.textContent.includes('Save my answers') && !b.disabled)",
                               timeout=30_000)  # enabled once every question is answered
        save.click()
        wait_for_step(page, "reveal")
        record = saved(data, session_id)
        assert record["stated_preference"] == PREFERENCE and record["stated_at"] <= record["revealed_at"]  # saved before the reveal
        # the inferred preference is the exact posterior's MAP for those answers, by the rule stage 06 scores
        from prefstudy.session.files import read_session
        from prefstudy.session.study import session_guess

        revealed = int(page.get_attribute("[data-preference]", "data-preference"))
        assert revealed == record["revealed_preference"] == session_guess(read_session(data / "sessions" / f"{session_id}.json"), costs, choice)
        # the reveal, whole from its heading: the page scrolls inside Voilà's container (which full_page
        # does not measure) and keeps the state screen's offset, so every container goes back to the top
        # and the window grows to the content's height for the shot
        tall = page.evaluate("""() => {
          window.scrollTo(0, 0);
          for (const e of document.querySelectorAll('*')) if (e.scrollTop) e.scrollTop = 0;
          return Math.max(...[...document.querySelectorAll('*')].map(e => e.scrollHeight));
        }""")
        page.set_viewport_size({"width": 1366, "height": max(768, int(tall))})
        page.wait_for_timeout(300)
        page.screenshot(path=str(FINAL_SCREENSHOT), full_page=True)
        page.set_viewport_size({"width": 1366, "height": 768})
        page.get_by_label("Yes", exact=True).check()
        page.get_by_role("button", name="Finish").click()
        wait_for_step(page, "finished")
        assert saved(data, session_id)["reveal_answer"] == "yes" and saved(data, session_id)["finished_at"]
        # a finished session's link shows its end screen; nothing can be answered again
        page.goto(url + f"?config=configs/smoke.yaml&session={session_id}", timeout=120_000)
        wait_for_step(page, "finished")
        assert page.get_by_role("button", name="Save my answers").count() == 0 and page.get_by_role("button", name="Finish").count() == 0
        # the experimenter's view shows what participants never see, in a panel under the page, no path shown
        page.goto(url + f"?config=configs/smoke.yaml&session={session_id}&experimenter=1", timeout=120_000)
        wait_for_step(page, "finished")
        panel = page.locator(".experimenter")
        assert session_id in panel.inner_text() and "chosen by: information gain" in panel.inner_text()
        assert str(ROOT) not in page.inner_text("body") and str(data) not in page.inner_text("body")  # no path of the machine
        box = panel.bounding_box()
        assert box["x"] + box["width"] <= 1366 and box["y"] < 768
        assert page.locator("table.answers tr").count() == 11  # a header and the ten answers with their times
        # a sessions folder that cannot be written: the page says so
        shutil.move(data / "sessions", data / "sessions_kept")
        (data / "sessions").write_text("not a folder")
        page.goto(url + "?config=configs/smoke.yaml", timeout=120_000)
        wait_for_step(page, "consent")
        page.get_by_role("button", name="I agree, start").click()
        page.wait_for_selector(".save-error", timeout=60_000)
        assert "the session cannot be saved" in page.inner_text(".save-error")
        browser.close()
    assert SCREENSHOT.stat().st_size > 10_000 and FINAL_SCREENSHOT.stat().st_size > 10_000


def now_iso() -> str:
    from prefstudy.session.files import now

    return now()


def test_two_windows_on_one_session_lose_no_answer(voila):
    """A participant answers 3 queries; a second tab opens the session's link and answers; the
    first tab's next click is refused, it says the session continues in another window, and the
    file holds the second tab's answers. After the session is finished, the stale tab's click
    changes nothing and its link shows the end screen."""
    url, data = voila
    costs = np.asarray(load_npz(data / "03_simulated_users/costs.npz")["costs"])
    choice = load_choice_model(data / "03_simulated_users")
    space = preference_space_of_smoke()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        first = browser.new_page(viewport={"width": 1366, "height": 768})
        first.goto(url + "?config=configs/smoke.yaml", timeout=120_000)
        session_id = wait_for_step(first, "consent")["session"]
        first.get_by_role("button", name="I agree, start").click()
        wait_for_step(first, "instructions")
        first.get_by_role("button", name="Start the questions").click()
        for number in range(1, 4):
            state = wait_for_step(first, "query", number)
            time.sleep(0.4)
            first.get_by_role("button", name=answer_for(costs, choice.tau, int(state["left"]), int(state["right"])), exact=True).click()
        wait_for_step(first, "query", 4)
        second = browser.new_page(viewport={"width": 1366, "height": 768})
        second.goto(url + f"?config=configs/smoke.yaml&session={session_id}", timeout=120_000)
        for number in range(4, 11):
            state = wait_for_step(second, "query", number)
            time.sleep(0.4)
            second.get_by_role("button", name="No preference", exact=True).click()
        wait_for_step(second, "state")
        first.get_by_role("button", name="I prefer A", exact=True).click()  # the stale tab
        wait_for_step(first, "elsewhere")
        assert "continues in another window" in first.inner_text("body")
        record = saved(data, session_id)
        assert len(record["answers"]) == 10 and [a["answer"] for a in record["answers"][3:]] == ["none"] * 7
        state_my_preference(second, space)
        second.get_by_role("button", name="Save my answers").click()
        wait_for_step(second, "reveal")
        second.get_by_role("button", name="Finish").click()
        wait_for_step(second, "finished")
        before = (data / "sessions" / f"{session_id}.json").read_bytes()
        stale = browser.new_page(viewport={"width": 1366, "height": 768})
        stale.goto(url + f"?config=configs/smoke.yaml&session={session_id}", timeout=120_000)
        wait_for_step(stale, "finished")
        assert (data / "sessions" / f"{session_id}.json").read_bytes() == before  # a complete session is never rewritten
        browser.close()


def preference_space_of_smoke():
    from prefstudy.planning.preferences import preference_space

    return preference_space(load_config(ROOT / "configs/smoke.yaml"))


def test_five_participants_at_once_on_a_busy_machine_see_every_screen_right(voila):
    """Five participants answer at once, clicking 0.3 s after each question appears, while busy
    loops keep both cores loaded. Every screen is checked: each storyboard is byte for byte
    the SVG drawn alone (so its viewBox and size too), no picture of another screen is left
    behind, no text output, and every next question comes within NEXT_QUESTION_S. Question 1
    of each is saved as a screenshot in runs/test-artifacts/."""
    from tests.participant_driver import (
        NEXT_QUESTION_S,
        Participant,
        cpu_hogs,
        expected_storyboards,
        run_participants,
        study_of,
    )

    url, data = voila
    study = study_of(data, load_config(ROOT / "configs/smoke.yaml"))
    expected = expected_storyboards(study[2])
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    participants = [Participant(study, preference, expected, gap_s=0.3, screenshot=ARTIFACTS / f"load_question1_{k}.png")
                    for k, preference in enumerate((0, 7, 13, 20, 26))]
    with cpu_hogs() as hogs:
        visits = run_participants(url + "?config=configs/smoke.yaml", participants, CHROMIUM)
    assert hogs >= 2
    problems = [f"participant {k}: {problem}" for k, visit in enumerate(visits) for problem in visit.problems]
    assert not problems, "\n".join(problems)
    for visit in visits:
        record = saved(data, visit.session)
        assert record["complete"] and record["finished_at"] and len(record["answers"]) == 10 and record["revealed_preference"] is not None
        assert max(visit.clicks_s) < NEXT_QUESTION_S


def test_a_participant_answers_ten_queries_chosen_on_the_learned_posterior(voila_learned):
    """The page with ``strategy: learned_information_gain``: each query is the one information gain
    picks on the compositional model's posterior (stage 07's learned likelihood, read without torch)
    given the answers before it, not the exact posterior's pick, and the session records the strategy."""
    from prefstudy.data.posterior import entropy, sequence_log_posterior
    from prefstudy.evaluation.active import (
        LEARNED_LIKELIHOOD,
        first_best,
        load_learned_likelihood,
        scores,
        test_query_pool,
    )
    from prefstudy.session.files import ANSWER_CODES, read_session
    from tests.participant_driver import Participant, expected_storyboards, run_participants, study_of

    url, data = voila_learned
    study = study_of(data, load_config(ROOT / "configs/smoke.yaml"))
    (visit,) = run_participants(url + "?config=configs/smoke.yaml", [Participant(study, 7, expected_storyboards(study[2]))], CHROMIUM)
    assert not visit.problems, visit.problems
    record = read_session(data / "sessions" / f"{visit.session}.json")
    assert record.strategy == "learned_information_gain" and record.assumed_beta == 1.0 and len(record.answers) == 10
    costs, choice, pool, _ = study
    candidates = test_query_pool(pool.episode_index, costs, load_config(ROOT / "configs/smoke.yaml"))
    members = np.flatnonzero(candidates.episode == record.episode)
    learned = load_learned_likelihood(data / "07_active_queries" / LEARNED_LIKELIHOOD, candidates, "1")[members]
    exact = candidates.likelihood(choice, 1.0)[members]
    pairs = [tuple(p) for p in candidates.pairs[members]]
    asked, codes, differs = [], [], 0
    for answer in record.answers:
        def pick(likelihood):
            log_post = sequence_log_posterior(likelihood[asked], np.array(codes, dtype=np.int64))
            post = np.exp(log_post - log_post.max())
            score = scores("information_gain", (post / post.sum())[None, :], likelihood, entropy(likelihood))[0]
            score[asked] = -np.inf
            return int(first_best(score))
        chosen = pairs.index(tuple(answer["pair"]))
        assert chosen == pick(learned), f"query {answer['query']}: not the learned posterior's information-gain pick"
        differs += chosen != pick(exact)
        asked.append(chosen)
        codes.append(ANSWER_CODES[answer["answer"]])
    assert differs > 0  # the learned posterior chose otherwise than the exact one would have, at least once


def test_a_pre_started_kernel_waits_for_its_visitor_and_reads_the_url(voila_preheated):
    """With ``make session``'s pool (``--preheat_kernel``) the kernel runs the page's imports before anyone
    comes, then waits in ``page_settings`` for the request: the visitor's ``?config=`` is the one the session
    records (the notebook's own default, configs/default.yaml, has no artifacts here), and every screen of
    the whole session is right."""
    from tests.participant_driver import Participant, expected_storyboards, run_participants, study_of

    url, data = voila_preheated
    time.sleep(20)  # the pool's kernel starts and imports while nobody visits
    study = study_of(data, load_config(ROOT / "configs/smoke.yaml"))
    (visit,) = run_participants(url + "?config=configs/smoke.yaml", [Participant(study, 13, expected_storyboards(study[2]))],
                                CHROMIUM)
    assert not visit.problems, visit.problems
    record = saved(data, visit.session)
    assert record["config"] == "smoke" and record["mode"] == "participant" and record["complete"]


def _outside(url: str) -> bool:
    """Whether a request leaves this machine's 127.0.0.1 (a blob: or data: URL of the page does not)."""
    from urllib.parse import urlparse

    if url.startswith("data:"):
        return False
    return (urlparse(url.removeprefix("blob:")).hostname or "") != "127.0.0.1"


# In the page from its start: the first moment (browser clock) each question's two storyboards were
# loaded and visible, looked at every animation frame.
SEEN = """
window.bothSeen = {};
const look = () => {
  const s = document.querySelector('span.page-state');
  const shown = [...document.querySelectorAll('img.query-storyboard')].filter(i => i.offsetParent !== null && i.complete && i.naturalWidth > 0);
  if (s && s.dataset.step === 'query' && shown.length === 2 && !(s.dataset.query in window.bothSeen)) window.bothSeen[s.dataset.query] = Date.now();
  requestAnimationFrame(look);
};
requestAnimationFrame(look);
"""


def test_browser_times_fixed_buttons_no_focus_carried_over_and_no_request_leaves_the_machine(voila):
    """A participant's ten questions in Chromium at 1366x768: each answer's ``shown_at`` lies
    between the moment the test's watcher in the page saw both storyboards loaded and visible
    and the click, and ``clicked_at`` at the click; all from the browser's clock. The answer
    buttons sit at one place on every question, no answer button keeps the focus into the next
    question, and no request of any page (consent to the reveal, a bad link, the experimenter's
    view) leaves 127.0.0.1."""
    from datetime import datetime

    url, data = voila
    outside: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.on("request", lambda request: outside.append(request.url) if _outside(request.url) else None)
        page.add_init_script(SEEN)
        page.goto(url + "?config=smoke", timeout=120_000)
        session_id = wait_for_step(page, "consent")["session"]
        page.get_by_role("button", name="I agree, start").click()
        wait_for_step(page, "instructions")
        page.get_by_role("button", name="Start the questions").click()
        moments, tops, focused = [], [], []
        for number in range(1, 11):
            wait_for_step(page, "query", number)
            both_seen = page.wait_for_function(f"() => window.bothSeen[{number}]", timeout=60_000).json_value()
            focused.append(page.evaluate("() => document.activeElement.classList.contains('answer-button')"))
            tops.append(tuple(round(page.get_by_role("button", name=n, exact=True).bounding_box()["y"]) for n in ("I prefer A", "No preference")))
            time.sleep(LOOK_S)
            before_click = page.evaluate("() => Date.now()")
            page.get_by_role("button", name=("I prefer A", "I prefer B", "No preference")[number % 3], exact=True).click()
            after_click = page.evaluate("() => Date.now()")
            moments.append((both_seen, before_click, after_click))
        wait_for_step(page, "state")
        page.goto(url + "?config=smoke&session=not-a-session!", timeout=120_000)
        wait_for_step(page, "refused")
        page.goto(url + f"?config=smoke&session={session_id}&experimenter=1", timeout=120_000)
        wait_for_step(page, "state")
        browser.close()
    answers = saved(data, session_id)["answers"]

    def ms(text):
        return datetime.fromisoformat(text).timestamp() * 1000

    for answer, (both_seen, before_click, after_click) in zip(answers, moments):
        assert answer["shown_at"] is not None and answer["clicked_at"] is not None, answer
        # the clock reports two frames after it saw both pictures decoded; the watcher looks every frame
        assert both_seen - 20 <= ms(answer["shown_at"]) <= before_click, (answer, both_seen, before_click)
        assert before_click - 1 <= ms(answer["clicked_at"]) <= after_click + 1, (answer, before_click, after_click)
    assert len(set(tops)) == 1, tops  # the buttons at one place on every question
    assert not any(focused), focused  # no answer button keeps the focus into the next question
    assert outside == [], outside


def reveal_sessions(data: Path, config, count: int) -> list[str]:
    """One saved session at the reveal step for every preference (0 .. count - 1), the odd ones
    doubtful with three alternatives (the reveal's longest text): the page's own QuerySession,
    answered, stated and revealed, its reveal then set to that preference."""
    from prefstudy.evaluation.active import test_query_pool
    from prefstudy.session.files import save_session
    from prefstudy.session.query import QuerySession
    from tests.participant_driver import study_of

    costs, choice, pool, _ = study_of(data, config)
    candidates = test_query_pool(pool.episode_index, costs, config)
    ids = []
    for preference in range(count):
        session = QuerySession(config, candidates, choice, 0.5, "information_gain", 0, config.dataset.queries, data / "sessions",
                               np.random.default_rng(preference))
        session.consent()
        for query in range(1, config.dataset.queries + 1):
            session.answer(query, "none")
        session.state(0)
        record = session.session
        record.revealed_preference, record.revealed_at, record.revealed_probability = preference, record.stated_at, 0.3
        record.revealed_doubtful = bool(preference % 2)
        record.revealed_alternatives = [[preference, 0.3], [(preference + 1) % count, 0.2], [(preference + 2) % count, 0.1]]
        save_session(data / "sessions", record)
        ids.append(record.session_id)
    return ids


def test_every_reveal_keeps_its_choices_and_finish_in_view_at_1366x768(voila):
    """The real page in Chromium reopens a session at its reveal for each of the 27 preferences
    (the odd ones doubtful, listing three alternatives): the heading, Yes, Partly, No and Finish
    are inside the 1366x768 window every time, and a doubtful one says it could not tell."""
    from prefstudy.planning.preferences import preference_space

    url, data = voila
    config = load_config(ROOT / "configs/smoke.yaml")
    ids = reveal_sessions(data, config, preference_space(config).size)
    misplaced = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        for preference, session_id in enumerate(ids):
            page.goto(url + f"?config=smoke&session={session_id}", timeout=120_000)
            state = wait_for_step(page, "reveal")
            assert int(state["preference"]) == preference and state["doubtful"] == ("true" if preference % 2 else "false")
            page.wait_for_function("() => [...document.querySelectorAll('img')].some(i => i.offsetParent !== null && i.complete "
                                   "&& i.naturalWidth > 0)", timeout=60_000)
            if preference % 2:
                assert "I could not tell your preference from your answers" in page.inner_text("body")
            for name in ("Yes", "Partly", "No"):
                box = page.get_by_label(name, exact=True).bounding_box()
                if box is None or box["y"] < 0 or box["y"] + box["height"] > 768:
                    misplaced.append((preference, name, box))
            if not inside_viewport(page, "Finish"):
                misplaced.append((preference, "Finish", page.get_by_role("button", name="Finish").bounding_box()))
            if preference in (0, 1):
                page.screenshot(path=str(ARTIFACTS / f"reveal_{'doubtful' if preference else 'confident'}.png"))
        browser.close()
    assert misplaced == [], misplaced
