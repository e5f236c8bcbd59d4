"""Scripted participants of the query page, for the browser tests and ``bench_session.py``:
N participants at once in Debian's Chromium (Playwright's async API, one browser, a context
each), each answering every question like a noise-free person with one preference, every
screen checked against what the page must show.

Also: CPU hogs (busy loops in child processes) that keep the machine's cores busy, as a
machine doing ordinary work is.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

NEXT_QUESTION_S = 45.0  # a question that does not follow a click within this long is a hang
FIRST_SCREEN_S = float(os.environ.get("PREFSTUDY_FIRST_SCREEN_S", 180.0))  # the kernel's start on a loaded machine


def _spin(stop) -> None:
    while not stop.is_set():
        sum(range(10_000))


@contextmanager
def cpu_hogs(count: int | None = None):
    """``count`` busy loops (default one per core) in child processes, for the block's duration."""
    stop = multiprocessing.get_context("fork").Event()
    hogs = [multiprocessing.get_context("fork").Process(target=_spin, args=(stop,), daemon=True)
            for _ in range(count or os.cpu_count() or 2)]
    for hog in hogs:
        hog.start()
    try:
        yield len(hogs)
    finally:
        stop.set()
        for hog in hogs:
            hog.join(timeout=5)
            if hog.is_alive():
                hog.kill()


@dataclass
class Visit:
    """What one participant met: the session id, the seconds from the URL to the consent screen
    and to question 1, from each click to the next question, and every problem seen; and the
    pictures each screen showed (where, the query's pair or None, the pictures), compared with
    the stand-alone drawings once every visit has ended (drawing them during the visits would
    stall every participant's browser driver, and so their timings)."""

    session: str = ""
    to_consent_s: float = float("nan")
    to_first_query_s: float = float("nan")
    clicks_s: list[float] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    pictures: list[tuple[str, tuple[int, int] | None, list[bytes]]] = field(default_factory=list)


class Participant:
    """A noise-free participant with ``preference``, answering ``gap_s`` after each question appears.

    Args:
        study: (costs (T, |P|), choice model, trajectory pool, preference space).
        expected_svg: ``f((left, right)) -> [svg_left, svg_right]``, the stand-alone drawings.
        gap_s: seconds from a question's appearance to the click: a number, or (low, high) for a
            time drawn uniformly per question from ``rng`` (a person reading two plans).
        screenshot: where to save question 1 as seen (None: nowhere).
        rng: the generator of the reading times (needed for a (low, high) ``gap_s``).
    """

    def __init__(self, study, preference: int, expected_svg, gap_s: float | tuple[float, float] = 0.3,
                 screenshot: Path | None = None, rng: np.random.Generator | None = None) -> None:
        self.costs, self.choice, self.pool, self.space = study
        self.preference, self.expected_svg, self.gap_s, self.screenshot, self.rng = preference, expected_svg, gap_s, screenshot, rng

    def reading_time(self) -> float:
        """Seconds this participant looks at a question before answering it."""
        return float(self.gap_s) if np.isscalar(self.gap_s) else float(self.rng.uniform(*self.gap_s))

    def button(self, left: int, right: int) -> str:
        from prefstudy.data.users import noise_free_choices

        code = noise_free_choices(self.costs[[left], self.preference], self.costs[[right], self.preference], self.choice.tau)[0]
        return ("I prefer A", "I prefer B", "No preference")[int(code)]

    async def _state(self, page, step: str, query: int | None = None, timeout_s: float = NEXT_QUESTION_S) -> dict:
        selector = f"span.page-state[data-step='{step}']" + (f"[data-query='{query}']" if query is not None else "")
        await page.wait_for_selector(selector, state="attached", timeout=timeout_s * 1000)
        return await page.evaluate("() => ({...document.querySelector('span.page-state').dataset})")

    async def _check_screen(self, page, visit: Visit, where: str, pair: tuple[int, int] | None = None) -> None:
        """No text output is on the page; the visible pictures are kept for :meth:`check_pictures`
        (exactly the pair's stand-alone drawings, or none when ``pair`` is None)."""
        shown = await page.evaluate("""async () => {
            const visible = [...document.querySelectorAll('img')].filter(i => i.offsetParent !== null && i.getBoundingClientRect().width > 0);
            return await Promise.all(visible.map(async i => await (await fetch(i.src)).text()));
        }""")
        visit.pictures.append((where, pair, [s.encode() for s in shown]))
        outputs = await page.evaluate("""() => [...document.querySelectorAll('.jp-OutputArea-output pre, .jp-RenderedText')]
            .filter(e => e.offsetParent !== null).map(e => e.innerText)""")
        body = await page.inner_text("body")
        if outputs or "<Figure" in body:
            visit.problems.append(f"{where}: text output on the page: {(outputs or [body[:200]])[0][:200]!r}")

    async def visit(self, browser, url: str) -> Visit:
        """One whole session: consent, instructions, every question, the own preference, the reveal, Finish."""
        visit = Visit()
        context = await browser.new_context(viewport={"width": 1366, "height": 768})
        page = await context.new_page()
        try:
            start = time.perf_counter()
            await page.goto(url, timeout=FIRST_SCREEN_S * 1000)
            visit.session = (await self._state(page, "consent", timeout_s=FIRST_SCREEN_S))["session"]
            visit.to_consent_s = time.perf_counter() - start
            await self._check_screen(page, visit, "consent")
            opened = time.perf_counter()
            await page.get_by_role("button", name="I agree, start").click()
            await self._state(page, "instructions")
            await page.get_by_role("button", name="Start the questions").click()
            state = await self._state(page, "query", 1)
            visit.to_first_query_s = visit.to_consent_s + time.perf_counter() - opened
            total = int(await page.evaluate("() => document.body.innerText.match(/Question \\d+ of (\\d+)/)[1]"))
            number = 1
            while True:
                left, right = int(state["left"]), int(state["right"])
                await self._check_screen(page, visit, f"question {number}", (left, right))
                if number == 1 and self.screenshot is not None:
                    await page.screenshot(path=str(self.screenshot))
                await asyncio.sleep(self.reading_time())
                clicked = time.perf_counter()
                await page.get_by_role("button", name=self.button(left, right), exact=True).click()
                if number == total:
                    await self._state(page, "state")
                    visit.clicks_s.append(time.perf_counter() - clicked)
                    break
                state = await self._state(page, "query", number + 1)
                visit.clicks_s.append(time.perf_counter() - clicked)
                number += 1
            await self._check_screen(page, visit, "own preference")
            await self._state_preference(page)
            await page.get_by_role("button", name="Save my answers").click()
            await self._state(page, "reveal")
            await page.get_by_label("Yes", exact=True).check()
            await page.get_by_role("button", name="Finish").click()
            await self._state(page, "finished")
        except Exception as error:  # noqa: BLE001 - a hang or a missing screen is a finding, reported
            visit.problems.append(f"{type(error).__name__}: {str(error).splitlines()[0][:300]}")
        finally:
            await context.close()
        return visit

    def check_pictures(self, visit: Visit) -> None:
        """Each screen showed exactly the pictures drawn alone for it (a problem per one that did not)."""
        for where, pair, shown in visit.pictures:
            images = [] if pair is None else self.expected_svg(pair)
            if shown != images:
                visit.problems.append(f"{where}: {len(shown)} pictures shown, not the {len(images)} drawn alone "
                                      f"(viewBoxes {[s[s.find(b'viewBox'):s.find(b'viewBox') + 40] for s in shown]})")

    async def _state_preference(self, page) -> None:
        from prefstudy.session.page_text import question

        for k, (sub, value) in enumerate(zip(self.space.sub_preferences, self.space.value_indices[self.preference])):
            words = dict((i, w) for w, i in question(sub)[1])[int(value)]
            await page.locator(".widget-radio-box").nth(k).get_by_label(words, exact=True).check()
        await page.wait_for_function("() => [...document.querySelectorAll('button')].some(b => "
                                     "b.textContent.includes('Save my answers') && !b.disabled)", timeout=NEXT_QUESTION_S * 1000)


def run_participants(url: str, participants: list[Participant], chromium: str, stagger_s: float = 0.0) -> list[Visit]:
    """Every participant's visit at once (each ``stagger_s`` after the previous), in one browser;
    then each visit's pictures checked (:meth:`Participant.check_pictures`)."""
    from playwright.async_api import async_playwright

    async def main() -> list[Visit]:
        async with async_playwright() as p:
            browser = await p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])

            async def one(k: int, participant: Participant) -> Visit:
                await asyncio.sleep(k * stagger_s)
                return await participant.visit(browser, url)

            visits = await asyncio.gather(*(one(k, p) for k, p in enumerate(participants)))
            await browser.close()
            return list(visits)

    visits = asyncio.run(main())
    for participant, visit in zip(participants, visits):
        participant.check_pictures(visit)
    return visits


def study_of(data: Path, config) -> tuple:
    """(costs, choice model, pool, preference space) of a run's artifacts under ``data``."""
    from prefstudy.core.artifacts import load_npz
    from prefstudy.data.dataset import load_choice_model
    from prefstudy.planning.pool import load_pool
    from prefstudy.planning.preferences import preference_space

    costs = np.asarray(load_npz(data / "03_simulated_users/costs.npz")["costs"])
    return (costs, load_choice_model(data / "03_simulated_users"),
            load_pool(data / "02_trajectory_pool/trajectory_pool.json"), preference_space(config))


def expected_storyboards(pool):
    """``f((left, right)) -> [svg, svg]``: a query's storyboards drawn alone, as the page draws them."""
    from functools import cache

    from prefstudy.session.drawings import storyboards_svg

    @cache
    def draw(ids: tuple[int, int]) -> tuple[bytes, ...]:
        return tuple(storyboards_svg(pool, ids, ("A", "B")))

    return lambda ids: list(draw(tuple(ids)))
