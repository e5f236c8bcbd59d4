"""The participants' page (ipywidgets, served by Voilà): the study's flow as an HRI study runs it.

1. a welcome and consent screen;
2. instructions, with an example pair and its legend;
3. the queries, with no feedback: two storyboards side by side, the buttons "I prefer A",
   "I prefer B" and "No preference" right under them, and "Loading the next question…" while
   the next one is chosen;
4. the participant's own preference, in plain questions, each with "I don't mind", none chosen
   in advance, Save enabled only when every question is answered;
5. only then the reveal: the inferred preference in words, the robot's plan for it, and one
   optional question ("Is this how you would want it done?");
6. the end screen, also shown for a finished session's ``?session=`` link.

A second window on the same session, once the other has saved, shows "this session continues
in another window" and writes nothing. A participant never sees the posterior, an id or a file
path; ``?experimenter=1`` adds a side panel with the posterior's marginals, what chose the
query, the answers with their times and the session file's path. The page's state is mirrored
in a hidden ``<span class='page-state'>`` for the browser tests.

Every screen is built once and shown by its ``display``: the page's children never change, so a
browser that renders a screen late (a busy machine) cannot leave it behind another.
"""

from __future__ import annotations

import html
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core.errors import ConfigError, PrefstudyError
from ..data.users import beta_label
from ..evaluation.active import LEARNED_MODEL, LEARNED_PREFIX
from .drawings import Drawings, marginal_svg
from .files import REVEAL_ANSWERS, session_path
from .query import CANNOT_CONTINUE, PageRefusal, QuerySession

REPEAT_CLICK_S = 0.25  # a click handled this soon after a new query was drawn repeats the previous one (a double click)

CONSENT = """<h2>Which way should the robot set the table?</h2>
<p>Thank you for taking part. A robot will set a table: it fetches a <b>bowl</b> from a drawer and an
<b>apple</b> from the fridge and puts both on the table. It can do this in many ways. We will show
you two ways at a time and ask which you prefer. There are no right or wrong answers, and it takes
about five minutes.</p>
<p>Your answers are saved without your name, under a random session number, and used only for
research. You can stop at any time by closing this page.</p>"""

INSTRUCTIONS = """<h2>How to read a robot's plan</h2>
<p>Each plan is shown as a map of the kitchen from above, and the same steps in words beside it.
On the map the robot's path is drawn as red arrows from its start; every action is a numbered dot
in its colour (open, close, pick up, put). Each drawer and the fridge is filled by how it is left
at the end (hatched: left open); a dashed outline means it was open before the robot started.
The legend under each plan says the same.</p>
<p>Below is an example of the two plans you will compare. Take your time with each pair, then
choose the plan you prefer, or "No preference".</p>"""


def consent_html(config: str | Path) -> str:
    """The consent screen's text: the HTML file ``<config>.consent.html`` beside the study's
    config (e.g. ``configs/default.consent.html``: the wording an ethics board approved), or
    the built-in :data:`CONSENT` when there is none."""
    path = Path(config).with_suffix(".consent.html")
    if not path.is_file():
        return CONSENT
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: the consent text cannot be read ({error.__class__.__name__}); save it as UTF-8 HTML") from None
    if not text.strip():
        raise ConfigError(f"{path}: the consent text is empty; write it, or delete the file to use the built-in text")
    return text


# Plain questions for the sub-preferences the study knows; any other is asked by its name.
QUESTIONS = {
    "receptacle_final_state": ("When the robot has finished, should the drawers and the fridge be…",
                               {"closed": "closed", "open": "left open"}),
    "receptacles_operated": ("Should the robot open and close…",
                             {"fewer": "as few drawers as it can", "more": "more drawers, if that suits it"}),
    "subtask_order": ("What should the robot put on the table first?",
                      {"bowl_first": "the bowl", "fruit_first": "the apple"}),
}
NO_PREFERENCE_VALUES = ("no_preference", "none", "either")


def question(sub) -> tuple[str, list[tuple[str, int]]]:
    """The plain question for one sub-preference and its options (words, value index), with
    "I don't mind" for the value that expresses no preference."""
    text, words = QUESTIONS.get(sub.name, (f"{sub.name.replace('_', ' ').capitalize()}: which do you prefer?", {}))
    options = [("I don't mind" if v in NO_PREFERENCE_VALUES else words.get(v, v.replace("_", " ")), i)
               for i, v in enumerate(sub.values)]
    return text, options


def preference_words(space, preference: int) -> str:
    """A preference as sentences a participant reads."""
    parts = []
    for sub, value in zip(space.sub_preferences, space.value_indices[preference]):
        text, options = question(sub)
        parts.append(f"{html.escape(text)} <b>{html.escape(dict((i, w) for w, i in options)[int(value)])}</b>")
    return "<br>".join(parts)


ELSEWHERE = ("<h2>This session continues in another window</h2><p>Your answers so far are saved. Please go on in the "
             "other window or tab where this session is open, and close this one.</p>")
FINISHED = "<h3 class='finished'>Thank you! You can close this page now.</h3>"
SCREENS = ("consent", "instructions", "query", "state", "reveal", "finished", "elsewhere")
BIG_BUTTON = {"width": "220px", "height": "46px"}
PICTURE = {"width": "49.5%", "height": "auto"}
EXAMPLE_TITLES = ("Example A", "Example B")
REVEAL_TITLE = "The robot's plan for you"


def example_pair(candidates, episode: int) -> tuple[int, int] | None:
    """The instructions' example: the last test pair of ``episode`` (None when it has none)."""
    ids = np.flatnonzero(candidates.episode == episode)
    return None if not len(ids) else (int(candidates.pairs[ids[-1]][0]), int(candidates.pairs[ids[-1]][1]))


class QueryPage:
    """The page for one :class:`QuerySession` (see the module's docstring): one method per screen
    and one per action, so that its flow runs without a browser.

    Args:
        session: the participant's session.
        pool: the trajectory pool (its storyboards). space: the preference space.
        experimenter: show the experimenter's side panel.
        consent: the consent screen's HTML (:func:`consent_html`).
        drawings: what draws the storyboards (default :class:`prefstudy.session.drawings.Drawings`).
    """

    def __init__(self, session: QuerySession, pool, space, experimenter: bool = False, consent: str = CONSENT,
                 drawings=None) -> None:
        import ipywidgets as w

        self.session, self.pool, self.space, self.experimenter = session, pool, space, experimenter
        self.drawings = drawings if drawings is not None else Drawings(pool)
        self.example_pair = tuple(int(t) for t in session.pairs[-1])  # example_pair() of the participant's episode
        self._shown_at = 0.0
        self.state = w.HTML()  # hidden: the page's state for tests
        self.message = w.HTML()
        self.screens = {name: w.VBox(layout={"display": "none"}) for name in SCREENS}
        self._build_consent(w, consent)
        self._build_instructions(w)
        self._build_query(w)
        self._build_state(w)
        self._build_reveal(w)
        self.screens["finished"].children = (w.HTML(FINISHED),)
        self.screens["elsewhere"].children = (w.HTML(ELSEWHERE),)
        self.panel = w.VBox(layout={"display": "flex" if experimenter else "none", "width": "340px",
                                    "min_width": "340px", "margin": "0 0 0 12px"})
        main = w.VBox([*self.screens.values(), self.message, self.state], layout={"flex": "1 1 auto", "max_width": "1400px"})
        self.widget = w.HBox([main, self.panel], layout={"align_items": "flex-start"})
        self.show(session.step)

    # -- building the screens (once) ------------------------------------------------------

    def _build_consent(self, w, consent: str) -> None:
        agree = w.Button(description="I agree, start", layout=BIG_BUTTON)
        agree.on_click(lambda _button: self.agree())
        self.screens["consent"].children = (w.HTML(consent), agree)

    def _build_instructions(self, w) -> None:
        self.example = (w.Image(format="svg+xml", layout=PICTURE), w.Image(format="svg+xml", layout=PICTURE))
        start = w.Button(description="Start the questions", layout=BIG_BUTTON)
        start.on_click(lambda _button: self.start())
        self.screens["instructions"].children = (w.HTML(INSTRUCTIONS), start, w.HBox(list(self.example)))

    def _build_query(self, w) -> None:
        self.left, self.right = w.Image(format="svg+xml", layout=PICTURE), w.Image(format="svg+xml", layout=PICTURE)
        self.header, self.status = w.HTML(), w.HTML()
        self.buttons = {side: w.Button(description=label, layout={"width": "32%", "height": "46px"})
                        for side, label in zip(("left", "right", "none"), ("I prefer A", "I prefer B", "No preference"))}
        for side, button in self.buttons.items():
            button.style.button_color = {"left": "#d6eaf8", "right": "#fdebd0", "none": "#eeeeee"}[side]
            button.style.font_weight = "bold"
            button.on_click(lambda _button, side=side: self.click(side))
        self.screens["query"].children = (self.header, w.HBox([self.left, self.right], layout={"justify_content": "space-between"}),
                                          w.HBox(list(self.buttons.values()), layout={"justify_content": "space-between"}),
                                          self.status)

    def _build_state(self, w) -> None:
        rows = [w.HTML("<h2>Now, what do <i>you</i> prefer?</h2><p>Please answer every question; then save. "
                       "After that, the robot will tell you what it inferred from your answers.</p>")]
        self.radios = []
        for sub in self.space.sub_preferences:
            text, options = question(sub)
            radio = w.RadioButtons(options=options, value=None, layout={"width": "auto"})
            radio.observe(lambda _change: self._enable_save(), names="value")
            self.radios.append(radio)
            rows += [w.HTML(f"<p style='margin-bottom:0'><b>{html.escape(text)}</b></p>"), radio]
        self.save_button = w.Button(description="Save my answers", disabled=True, layout=BIG_BUTTON)
        self.save_button.on_click(lambda _button: self.save_state([r.value for r in self.radios]))
        self.screens["state"].children = (*rows, self.save_button)

    def _build_reveal(self, w) -> None:
        self.inferred = w.HTML()
        self.plan = w.Image(format="svg+xml", layout={"width": "46%"})  # the optional question and Finish stay in view at 1366x768
        self.verdict = w.RadioButtons(options=[("Yes", "yes"), ("Partly", "partly"), ("No", "no")], value=None)
        self.finish_button = w.Button(description="Finish", layout=BIG_BUTTON)
        self.finish_button.on_click(lambda _button: self.finish(self.verdict.value))
        self.screens["reveal"].children = (self.inferred, self.plan, w.HTML("<p><b>Is this how you would want it done?</b> (optional)</p>"),
                                           self.verdict, self.finish_button)

    # -- showing a screen ------------------------------------------------------------------

    def show(self, step: str) -> None:
        """Show the screen of ``step`` (a :attr:`QuerySession.step`, or ``elsewhere``)."""
        step = "elsewhere" if self.session.elsewhere else step
        {"consent": self._show_consent, "instructions": self._show_instructions, "queries": self._show_query,
         "state": self._show_state, "reveal": self._show_reveal, "finished": self._show_finished,
         "elsewhere": self._show_elsewhere}[step]()
        self._render_message()
        self._render_panel()

    def _display(self, screen: str, step: str, **extra) -> None:
        for name, box in self.screens.items():
            box.layout.display = "flex" if name == screen else "none"
        attributes = " ".join(f"data-{k}='{html.escape(str(v))}'" for k, v in
                              {"step": step, "session": self.session.session.session_id, **extra}.items())
        self.state.value = f"<span class='page-state' hidden {attributes}></span>"

    def _show_consent(self) -> None:
        self._display("consent", "consent")
        self.drawings.prepare(self.example_pair, EXAMPLE_TITLES)  # drawn while the participant reads (or already)
        self.drawings.prepare(self.session.current_sides(), ("A", "B"))

    def _show_instructions(self) -> None:
        self.example[0].value, self.example[1].value = self.drawings.storyboards(self.example_pair, EXAMPLE_TITLES)
        self._display("instructions", "instructions")

    def _show_query(self) -> None:
        session = self.session
        number = len(session.session.answers) + 1
        first, second = session.current_sides()
        self.left.value, self.right.value = self.drawings.storyboards((first, second), ("A", "B"))
        self.header.value = (f"<div style='display:flex;justify-content:space-between;align-items:baseline'>"
                             f"<b style='font-size:1.2em'>Which way of setting the table do you prefer?</b>"
                             f"<span>Question {number} of {session.session.queries_total}</span></div>")
        self.status.value = ""
        for button in self.buttons.values():
            button.disabled = False
        self._display("query", "query", query=number, left=first, right=second)
        session.mark_shown()
        self._shown_at = time.monotonic()

    def _show_state(self) -> None:
        self._display("state", "state")
        best = self.session.map_preference()
        self.drawings.prepare((self.pool.optimal[self.session.session.episode][best],), (REVEAL_TITLE,))

    def _show_reveal(self) -> None:
        best = self.session.reveal()
        if self.session.elsewhere:
            return self._show_elsewhere()
        self.plan.value = self.drawings.storyboards((self.pool.optimal[self.session.session.episode][best],),
                                                    (REVEAL_TITLE,))[0]
        self.inferred.value = (f"<h2>What the robot inferred from your answers</h2><p data-preference='{best}'>"
                               f"{preference_words(self.space, best)}</p>")
        self._display("reveal", "reveal", preference=best)

    def _show_finished(self) -> None:
        self._display("finished", "finished")

    def _show_elsewhere(self) -> None:
        self._display("elsewhere", "elsewhere")

    def _render_message(self) -> None:
        error = self.session.error
        self.message.value = "" if not error else (
            f"<p class='save-error' style='color:#b03a2e;font-weight:bold'>Your answer could not be saved: "
            f"{html.escape(error)}. Please tell the experimenter.</p>")

    def _render_panel(self) -> None:
        """The experimenter's side panel: the session, what chose the query, the marginals and
        the answers so far with their times."""
        if not self.experimenter:
            return
        import ipywidgets as w

        from ..data.posterior import marginals

        session = self.session
        record = session.session
        heads = [h[0] for h in marginals(session.posterior[None, :], self.space.value_indices, self.space.head_sizes)]
        chart = self.drawings.figure(lambda: marginal_svg(heads, self.space, session.model_marginals))
        beta = "noise-free" if session.assumed_beta is None else f"β = {session.assumed_beta:g}"
        chooser = "random" if session.strategy == "random" else (
            f"{session.strategy.removeprefix(LEARNED_PREFIX).replace('_', ' ')} on the learned posterior "
            f"({LEARNED_MODEL.format(beta_label(session.assumed_beta))})" if session.strategy.startswith(LEARNED_PREFIX)
            else f"{session.strategy.replace('_', ' ')} on the exact posterior ({beta})")
        pair = "" if session.done else "<br>A: trajectory {} · B: trajectory {} · left: {}".format(*session.current_pair(),
                                                                                                  session.current_sides()[0])
        history = "".join(f"<tr><td>{a['query']}</td><td>{a['pair'][0]}/{a['pair'][1]}</td><td>{a['answer']}</td>"
                          f"<td>{html.escape(a['answered_at'][11:19])}</td></tr>" for a in record.answers)
        path = session_path(session.folder, record.session_id)
        model_problem = "" if not session.model_error else (
            f"<br><span class='model-error' style='color:#b03a2e'>learned model: {html.escape(session.model_error)}</span>")
        self.panel.children = (
            w.HTML(f"<div style='line-height:1.35'><h4 style='margin:0 0 4px 0'>Experimenter</h4><div class='experimenter' "
                   f"style='font-size:0.85em;overflow-wrap:anywhere'>session {record.session_id} ({record.mode})<br>"
                   f"query chosen by: {chooser}{pair}<br>file: {html.escape(str(path))}{model_problem}</div></div>"),
            w.Image(value=chart, format="svg+xml", layout={"width": "100%"}),
            w.HTML(f"<table class='answers' style='font-size:0.8em;line-height:1.3'><tr><th>#</th><th>A/B</th><th>answer</th>"
                   f"<th>at (UTC)</th></tr>{history}</table>"))

    # -- what a participant does -----------------------------------------------------------

    def agree(self) -> None:
        """"I agree, start"."""
        self.session.consent()
        self.show("instructions" if self.session.step != "finished" else "finished")

    def start(self) -> None:
        """"Start the questions"."""
        self.show("queries")

    def click(self, side: str) -> None:
        """An answer button: ``left`` ("I prefer A"), ``right`` or ``none``."""
        # The kernel handles clicks one after another: a double click's second click arrives
        # right after the first one's new query is drawn, before anyone could have seen it.
        if time.monotonic() - self._shown_at < REPEAT_CLICK_S or self.session.step != "queries":
            return
        for button in self.buttons.values():
            button.disabled = True
        self.status.value = "<p class='waiting' style='font-size:1.1em'><i>Loading the next question…</i></p>"
        self.session.answer_side(len(self.session.session.answers) + 1, side)
        self.show(self.session.step)

    def _enable_save(self) -> None:
        self.save_button.disabled = any(r.value is None for r in self.radios)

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
        self.finish_button.disabled = True
        self.show(self.session.step)


def session_widgets(session: QuerySession | PageRefusal, material, experimenter: bool = False):
    """The page's widget for ``session`` (:class:`QueryPage`) on a
    :class:`~prefstudy.session.material.PageMaterial`, for notebook 09; for a visit the page
    does not serve (a :class:`~prefstudy.session.query.PageRefusal`, or a page that cannot be
    built), its one sentence, with its one line on the experimenter's terminal."""
    if isinstance(session, QuerySession):
        try:
            return QueryPage(session, material.pool, material.space, experimenter, material.consent, material.drawings).widget
        except PrefstudyError as error:
            session = PageRefusal(CANNOT_CONTINUE.format("the page cannot be shown"), str(error))
    tell_terminal(f"query page refused a visit: {session.terminal}")
    return refusal_widget(session)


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
