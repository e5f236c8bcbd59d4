"""The participants' page (ipywidgets, served by Voilà): the study's flow as an HRI study runs it.

1. a welcome and consent screen;
2. instructions, with an example pair and its legend, then "Start the questions";
3. the queries, with no feedback: two storyboards side by side, the buttons "I prefer A",
   "I prefer B" and "No preference" under them at one fixed place, and "Loading the next
   question…" while the next one is chosen;
4. the participant's own preference, in plain questions, each with "I don't mind", none chosen
   in advance, Save enabled only when every question is answered;
5. only then the reveal: the inferred preference in words beside the robot's plan for it (or,
   when the posterior does not single one out, "I could not tell your preference from your
   answers" and the likeliest ones with their chances), and one optional question ("Is this how
   you would want it done?");
6. the end screen, also shown for a finished session's ``?session=`` link.

The screens are :mod:`prefstudy.session.screens`, their words :mod:`prefstudy.session.page_text`.
A second window on the same session, once the other has saved, shows "this session continues
in another window" and writes nothing. A participant never sees the posterior, an id or a file
path; ``?experimenter=1`` adds the experimenter's panel under the page
(:mod:`prefstudy.session.panel`). The browser reports when each question's storyboards were on
screen and when an answer was clicked (:mod:`prefstudy.session.browser_clock`). The page's state
is mirrored in a hidden ``<span class='page-state'>`` for the browser tests.

Every screen is built once and shown by its ``display``: the page's children never change, so a
browser that renders a screen late (a busy machine) cannot leave it behind another. Whatever
fails in the page shows the participant one sentence, and the terminal one line.
"""

from __future__ import annotations

import functools
import html
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.errors import ConfigError, PrefstudyError
from ..data.users import beta_label
from .browser_clock import browser_clock, watch
from .drawings import Drawings
from .files import REVEAL_ANSWERS
from .links import CANNOT_CONTINUE, PageRefusal
from .model_process import one_line
from .page_text import CONSENT, ELSEWHERE, EXAMPLE_TITLES, FINISHED, PAGE_FAILED, REVEAL_TITLE
from .panel import ExperimenterPanel
from .query import QuerySession
from .screens import ConsentScreen, InstructionsScreen, OwnPreferenceScreen, QueryScreen, RevealScreen


def guarded(action: Callable, page) -> Callable:
    """``action`` as a button of ``page`` calls it: whatever it raises, the participant reads one
    sentence (:data:`~prefstudy.session.page_text.PAGE_FAILED`) and the terminal gets one line."""
    @functools.wraps(action)
    def run(*args) -> None:
        try:
            action(*args)
        except Exception as error:  # noqa: BLE001 - a participant never reads a traceback
            page.failed = True
            session_id = page.session.session.session_id
            tell_terminal(f"query page failed (session {session_id}, {action.__name__}): {one_line(error)}")
            page.view.display("none", session_id, "failed")
            page.view.message.value = f"<h3 class='page-failed'>{html.escape(PAGE_FAILED)}</h3>"
    return run


class PageScreens:
    """The page's widgets: every screen built once, the experimenter's panel, the browser clock.
    ``actions`` is what the buttons call (the :class:`QueryPage`), each through :func:`guarded`."""

    def __init__(self, session: QuerySession, space, experimenter: bool, consent: str, drawings, actions) -> None:
        import ipywidgets as w

        self.state, self.message = w.HTML(), w.HTML()  # state: hidden, the page's state for tests
        self.clock = browser_clock(lambda event, query, at: session.browser_reported(query, event, at))
        self.consent = ConsentScreen(consent, guarded(actions.agree, actions))
        self.instructions = InstructionsScreen(guarded(actions.start, actions))
        self.query = QueryScreen(guarded(actions.click, actions))
        self.own = OwnPreferenceScreen(space, guarded(actions.save_state, actions))
        self.reveal = RevealScreen(guarded(actions.finish, actions))
        self.screens = {"consent": self.consent.box, "instructions": self.instructions.box, "query": self.query.box,
                        "state": self.own.box, "reveal": self.reveal.box, "finished": w.VBox([w.HTML(FINISHED)]),
                        "elsewhere": w.VBox([w.HTML(ELSEWHERE)])}
        self.panel = ExperimenterPanel(space, drawings, experimenter)
        main = w.VBox([*self.screens.values(), self.message, self.state, self.clock], layout={"max_width": "1400px"})
        self.widget = w.VBox([main, self.panel.box])

    def display(self, screen: str, session_id: str, step: str, **extra) -> None:
        """Show ``screen`` alone, and mirror the page's state (``step``, ``extra``) for the tests."""
        for name, box in self.screens.items():
            box.layout.display = "flex" if name == screen else "none"
        attributes = " ".join(f"data-{k}='{html.escape(str(v))}'" for k, v in {"step": step, "session": session_id, **extra}.items())
        self.state.value = f"<span class='page-state' hidden {attributes}></span>"

    def show_message(self, error: str | None) -> None:
        """The save error under the screen (nothing when there is none)."""
        self.message.value = "" if not error else (
            f"<p class='save-error' style='color:#b03a2e;font-weight:bold'>Your answer could not be saved: "
            f"{html.escape(error)}. Please tell the experimenter.</p>")


class PageFlow:
    """Which screen the page shows, and with what (one method per step); :class:`QueryPage`
    builds it and adds what a participant does."""

    def show(self, step: str) -> None:
        """Show the screen of ``step`` (a :attr:`QuerySession.step`, or ``elsewhere``)."""
        step = "elsewhere" if self.session.elsewhere else step
        getattr(self, f"_show_{step}")()
        self.view.show_message(self.session.error)
        self.view.panel.render(self.session)

    def _display(self, screen: str, step: str | None = None, **extra) -> None:
        self.view.display(screen, self.session.session.session_id, step or screen, **extra)

    def _show_consent(self) -> None:
        self._display("consent")
        self.drawings.prepare(self.example_pair, EXAMPLE_TITLES)  # drawn while the participant reads (or already)
        self.drawings.prepare(self.session.current_sides(), ("A", "B"))

    def _show_instructions(self) -> None:
        self.view.instructions.show(self.drawings.storyboards(self.example_pair, EXAMPLE_TITLES))
        self._display("instructions")

    def _show_queries(self) -> None:
        session, number = self.session, len(self.session.session.answers) + 1
        first, second = session.current_sides()
        self.view.query.show(self.drawings.storyboards((first, second), ("A", "B")), number, session.session.queries_total)
        self._display("query", query=number, left=first, right=second)
        session.mark_asked()
        watch(self.view.clock, number)

    def _show_state(self) -> None:
        self._display("state")
        self.drawings.prepare((self.pool.optimal[self.session.session.episode][self.session.map_preference()],), (REVEAL_TITLE,))

    def _show_reveal(self) -> None:
        guess = self.session.reveal()
        if self.session.elsewhere:
            return self._show_elsewhere()
        plan = self.pool.optimal[self.session.session.episode][guess.preference]
        self.view.reveal.show(self.space, guess, self.drawings.storyboards((plan,), (REVEAL_TITLE,))[0])
        self._display("reveal", preference=guess.preference, doubtful=str(guess.doubtful).lower())

    def _show_finished(self) -> None:
        self._display("finished")

    def _show_elsewhere(self) -> None:  # another window saved the session since this one read it
        self._display("elsewhere")


class QueryPage(PageFlow):
    """The page for one :class:`QuerySession` (see the module's docstring): one method per screen
    and one per action, so that its flow runs without a browser.

    Args:
        session: the participant's session. pool: the trajectory pool (its storyboards).
        space: the preference space. experimenter: show the experimenter's panel.
        consent: the consent screen's HTML (:func:`~prefstudy.session.page_text.consent_html`).
        drawings: what draws the storyboards (default :class:`prefstudy.session.drawings.Drawings`).
    """

    def __init__(self, session: QuerySession, pool, space, experimenter: bool = False, consent: str = CONSENT,
                 drawings=None) -> None:
        self.session, self.pool, self.space = session, pool, space
        self.drawings = drawings if drawings is not None else Drawings(pool)
        self.example_pair = tuple(int(t) for t in session.pairs[-1])  # example_pair() of the participant's episode
        self.view = PageScreens(session, space, experimenter, consent, self.drawings, self)
        self.widget, self.failed = self.view.widget, False
        self.show(session.step)

    def agree(self) -> None:
        """"I agree, start"."""
        self.session.consent()
        self.show("instructions" if self.session.step != "finished" else "finished")

    def start(self) -> None:
        """"Start the questions"."""
        self.show("queries")

    def click(self, side: str) -> None:
        """An answer button: ``left`` ("I prefer A"), ``right`` or ``none``."""
        if self.view.query.is_repeat() or self.session.step != "queries":
            return
        self.view.query.wait()
        self.session.answer_side(len(self.session.session.answers) + 1, side)
        self.show(self.session.step)

    def save_state(self, values: list[int | None]) -> None:
        """"Save my answers": the participant's own preference, one value index per sub-preference."""
        if any(v is None for v in values) or self.session.step != "state":
            return
        self.session.state(int(self.space.index_of(np.array([values]))[0]))
        self.show(self.session.step)

    def finish(self, answer: str | None) -> None:
        """"Finish", with the optional answer to "Is this how you would want it done?"."""
        if self.session.step != "reveal":
            return
        self.session.finish(answer if answer in REVEAL_ANSWERS else None)
        self.view.reveal.finish_button.disabled = True
        self.show(self.session.step)

def session_widgets(session: QuerySession | PageRefusal, material, experimenter: bool = False):
    """The page's widget for ``session`` (:class:`QueryPage`) on a
    :class:`~prefstudy.session.material.PageMaterial`; for a visit the page does not serve (a
    :class:`~prefstudy.session.links.PageRefusal`, or a page that cannot be built), its one
    sentence, with its one line on the experimenter's terminal."""
    if isinstance(session, QuerySession):
        try:
            return QueryPage(session, material.pool, material.space, experimenter, material.consent, material.drawings).widget
        except PrefstudyError as error:
            session = PageRefusal(CANNOT_CONTINUE.format("the page cannot be shown"), str(error))
        except Exception as error:  # noqa: BLE001 - a participant never reads a traceback
            session = PageRefusal(PAGE_FAILED, f"the page could not be built: {one_line(error)}")
    tell_terminal(f"query page refused a visit: {session.terminal}")
    return refusal_widget(session)


def participants_page(config: str, session: str, assumed_beta: str, strategy: str, episode: int, seed: int):
    """Notebook 09's page, from its parameters (the experimenter's) and the visitor's URL: the
    material read ahead (a pre-started kernel has it before its visitor comes), the visitor's
    session opened, and its widget (:func:`session_widgets`). It never raises: a visit it cannot
    serve, whatever the reason, shows one sentence and writes one line on the terminal, never
    Voilà's "There was an error when executing cell".

    Args:
        config: the notebook's study (a URL's ``?config=`` may name another). session: the
            notebook's session id (a URL's ``?session=`` replaces it). assumed_beta: the β label.
        strategy: what chooses the queries. episode: the participants' episode.
        seed: the seed of the session ids (-1: fresh entropy, the page's default).
    """
    from .links import page_settings
    from .material import page_material, page_material_ahead
    from .query import open_session

    try:
        page_material_ahead(config, assumed_beta, episode)
        settings = page_settings(config, session)  # a pre-started kernel waits here for its visitor
        material = page_material(settings["config"], assumed_beta, episode)
        visit = open_session(material.study, settings, material.sessions, strategy=strategy, episode=episode,
                             queries=material.study.dataset.queries, rng=np.random.default_rng(None if seed < 0 else seed),
                             **material.session_arguments())
        return session_widgets(visit, material, experimenter=settings["experimenter"])
    except PrefstudyError as error:
        refusal = PageRefusal(CANNOT_CONTINUE.format("the page is not set up for it"), str(error))
    except Exception as error:  # noqa: BLE001 - a participant never reads a traceback
        refusal = PageRefusal(PAGE_FAILED, f"the page failed: {one_line(error)}")
    tell_terminal(f"query page refused a visit: {refusal.terminal}")
    return refusal_widget(refusal)


def refusal_widget(refusal: PageRefusal):
    """What the visitor of a refused visit sees: its one sentence (and the page's hidden state,
    step ``refused``, for the tests)."""
    import ipywidgets as w

    return w.HTML(f"<h3 class='page-refused'>{html.escape(refusal.visitor)}</h3>"
                  "<span class='page-state' hidden data-step='refused'></span>")


def tell_terminal(line: str) -> None:
    """Write ``line`` on the terminal of the process (in a kernel: Voilà's terminal, never the
    page; ipykernel's stderr hands its file descriptor to the terminal's copy)."""
    text = " ".join(line.split()) + "\n"
    try:
        os.write(sys.stderr.fileno(), text.encode(errors="replace"))
    except (OSError, ValueError, AttributeError):  # no file descriptor behind stderr (a captured test)
        print(text, end="", file=sys.__stderr__ or sys.stderr)


def write_participant_notebook(source: Path, target: Path, strategy: str | None = None, assumed_beta: str | None = None,
                               config: str | None = None) -> Path:
    """The notebook Voilà serves: ``source`` without its cells tagged ``reader`` (notebook 09's
    note to the reader, which participants must not see; Voilà itself cannot leave a
    markdown cell out), written atomically; ``strategy``, ``assumed_beta`` and ``config`` (the
    study a URL without ``?config=`` gets) replace the parameters cell's defaults (the
    experimenter's choice, never the URL's)."""
    from ..core.artifacts import atomic_write_text
    from ..data.users import parse_beta
    from ..evaluation.active import SESSION_STRATEGIES

    notebook = json.loads(Path(source).read_text())
    notebook["cells"] = [c for c in notebook["cells"] if "reader" not in c.get("metadata", {}).get("tags", [])]
    if strategy is not None and strategy not in SESSION_STRATEGIES:
        raise ConfigError(f"sessions page: --strategy {strategy!r}; use one of {', '.join(SESSION_STRATEGIES)}")
    if assumed_beta is not None:
        assumed_beta = beta_label(parse_beta(assumed_beta))  # "1.0" is "1"; a β the page cannot read fails here
    overrides = {name: value for name, value in (("strategy", strategy), ("assumed_beta", assumed_beta), ("config", config))
                 if value is not None}
    cell = next((c for c in notebook["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])), None)
    if cell is None:
        raise ConfigError(f"{source}: no cell tagged 'parameters'; the page's settings live there")
    lines = "".join(cell["source"]).splitlines(keepends=True)
    cell["source"] = [next((f'{name}: str = "{value}"\n' for name, value in overrides.items() if line.startswith(f"{name}:")), line)
                      for line in lines]
    atomic_write_text(Path(target), json.dumps(notebook, indent=1, ensure_ascii=False) + "\n")
    return Path(target)
