"""The participants' page (ipywidgets, served by Voilà): the study's flow as an HRI study runs it.

1. a welcome and consent screen;
2. instructions, with an example pair and its legend;
3. the queries, with no feedback: two storyboards side by side, the buttons "I prefer A",
   "I prefer B" and "No preference" right under them, and "Loading the next question…" while
   the next one is chosen;
4. the participant's own preference, in plain questions, each with "I don't mind", none chosen
   in advance, Save enabled only when every question is answered;
5. only then the reveal: the inferred preference in words, the robot's plan for it, and one
   optional question ("Is this how you would want it done?").

A participant never sees the posterior, an id or a file path; ``?experimenter=1`` adds a panel
with the posterior's marginals, the session id, the pair shown and the session file's path.
The page's state is mirrored in a hidden ``<span class='page-state'>`` for the browser tests.
"""

from __future__ import annotations

import html
import io
import json
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..core.errors import ConfigError
from .files import REVEAL_ANSWERS, session_path
from .query import QuerySession

REPEAT_CLICK_S = 0.6  # a click handled this soon after a new query was drawn repeats the previous one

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


def _svg(fig) -> bytes:
    """A figure as SVG (text as paths): crisp at any size and pixel ratio, the same in every
    browser, and about twice as fast to write as a sharp PNG."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="svg", metadata={"Date": None})
    plt.close(fig)
    return buffer.getvalue()


class Drawings:
    """The page's drawings, made on one worker thread: matplotlib is imported and used there
    only (it is not thread-safe), so the page's first screen does not wait for it, and the
    page can ask for the next screen's storyboards while the participant reads this one.

    Args:
        pool: the trajectory pool the storyboards show.
    """

    def __init__(self, pool) -> None:
        self._pool = pool
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="drawings")
        self._ahead: dict[tuple, Future] = {}

    def _storyboards(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> list[bytes]:
        from ..evaluation.storyboard import storyboard_figure, storyboard_height

        shown = [self._pool.trajectories[i] for i in ids]
        height = storyboard_height(shown)  # the taller plan sets one height and scale for all
        return [_svg(storyboard_figure([t], [title], height)) for t, title in zip(shown, titles)]

    def prepare(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> tuple:
        """Start drawing these storyboards (one SVG per trajectory) for a later :meth:`storyboards`;
        returns the drawing's key."""
        key = (tuple(int(i) for i in ids), tuple(titles))
        if key not in self._ahead:
            self._ahead[key] = self._worker.submit(self._storyboards, *key)
        return key

    def storyboards(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> list[bytes]:
        """Storyboards at one height and scale (the taller plan sets it), one SVG each; waits for
        them if :meth:`prepare` started them, and re-raises a drawing's error."""
        return self._ahead.pop(self.prepare(ids, titles)).result()

    def figure(self, make: Callable) -> bytes:
        """The figure ``make()`` returns, drawn on the worker thread, as SVG."""
        return self._worker.submit(lambda: _svg(make())).result()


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


def marginal_figure(session: QuerySession, space, model_marginals: list[np.ndarray] | None = None):
    """Bar charts of each sub-preference's posterior marginal (and a model's, if given): for the
    experimenter's panel only."""
    import matplotlib.pyplot as plt

    from ..data.posterior import marginals

    heads = marginals(session.posterior[None, :], space.value_indices, space.head_sizes)
    fig, axes = plt.subplots(1, len(space.sub_preferences), figsize=(3.2 * len(space.sub_preferences), 2.2))
    for n, (ax, sub) in enumerate(zip(np.atleast_1d(axes), space.sub_preferences)):
        ax.barh(range(len(sub.values)), heads[n][0], color="#2e86c1", label="exact posterior")
        if model_marginals is not None:
            ax.scatter(model_marginals[n], range(len(sub.values)), color="k", marker="D", zorder=3, label="learned model")
        if n == 0:
            ax.legend(fontsize=8, loc="lower right")
        ax.set_yticks(range(len(sub.values)), [v.replace("_", " ") for v in sub.values])
        ax.set_xlim(0, 1)
        ax.set_title(sub.name.replace("_", " "), fontsize=10)
    fig.tight_layout()
    return fig


def session_widgets(session: QuerySession, pool, space, experimenter: bool = False, consent: str = CONSENT):
    """The page for ``session`` (see the module's docstring); ``consent`` is the consent
    screen's HTML (:func:`consent_html`)."""
    import ipywidgets as w

    drawings = Drawings(pool)
    storyboards = drawings.storyboards
    example_pair = tuple(int(t) for t in session.pairs[-1])  # an example pair of the participant's episode
    box = w.VBox()
    state = w.HTML()  # hidden: the page's state for tests
    message = w.HTML()
    panel = w.VBox(layout={"display": "flex" if experimenter else "none"})
    picture = {"layout": {"width": "49.5%", "height": "auto"}}
    left, right = w.Image(format="svg+xml", **picture), w.Image(format="svg+xml", **picture)
    header = w.HTML()
    status = w.HTML()
    buttons = {side: w.Button(description=label, layout={"width": "32%", "height": "46px"})
               for side, label in zip(("left", "right", "none"), ("I prefer A", "I prefer B", "No preference"))}
    for side, button in buttons.items():
        button.style.button_color = {"left": "#d6eaf8", "right": "#fdebd0", "none": "#eeeeee"}[side]
        button.style.font_weight = "bold"
    shown_at = [0.0]

    def mirror(step: str, **extra) -> None:
        attributes = " ".join(f"data-{k}='{html.escape(str(v))}'" for k, v in {"step": step, **extra}.items())
        state.value = f"<span class='page-state' hidden {attributes}></span>"

    def render_message() -> None:
        message.value = "" if not session.error else (
            f"<p class='save-error' style='color:#b03a2e;font-weight:bold'>Your answer could not be saved: "
            f"{html.escape(session.error)}. Please tell the experimenter.</p>")

    def render_panel() -> None:
        if not experimenter:
            return
        figure = w.Image(value=drawings.figure(lambda: marginal_figure(session, space, session.model_marginals)),
                         format="svg+xml", layout={"width": "90%"})
        pair = "" if session.done else " · A: trajectory {} · B: trajectory {} · left: trajectory {}".format(
            *session.current_pair(), session.current_sides()[0])
        path = session_path(session.folder, session.session.session_id)
        panel.children = (w.HTML(f"<h4>Experimenter</h4><p class='experimenter'>session {session.session.session_id}{pair}"
                                 f"<br>file: {html.escape(str(path))}</p>"), figure)

    def show_consent() -> None:
        agree = w.Button(description="I agree, start", layout={"width": "220px", "height": "46px"})

        def on_agree(_button) -> None:
            session.consent()
            render_message()
            show_instructions()

        agree.on_click(on_agree)
        box.children = (w.HTML(consent), agree)
        mirror("consent", session=session.session.session_id)
        drawings.prepare(example_pair, ("Example A", "Example B"))  # drawn while the participant reads
        drawings.prepare(session.current_sides(), ("A", "B"))

    def show_instructions() -> None:
        example_left, example_right = storyboards(example_pair, ("Example A", "Example B"))
        start = w.Button(description="Start the questions", layout={"width": "220px", "height": "46px"})
        start.on_click(lambda _button: show_query())
        box.children = (w.HTML(INSTRUCTIONS), start,
                        w.HBox([w.Image(value=example_left, format="svg+xml", **picture),
                                w.Image(value=example_right, format="svg+xml", **picture)]))
        mirror("instructions", session=session.session.session_id)

    def show_query() -> None:
        number = len(session.session.answers) + 1
        first, second = session.current_sides()
        left.value, right.value = storyboards((first, second), ("A", "B"))
        header.value = (f"<div style='display:flex;justify-content:space-between;align-items:baseline'>"
                        f"<b style='font-size:1.2em'>Which way of setting the table do you prefer?</b>"
                        f"<span>Question {number} of {session.session.queries_total}</span></div>")
        status.value = ""
        for button in buttons.values():
            button.disabled = False
        box.children = (header, w.HBox([left, right], layout={"justify_content": "space-between"}),
                        w.HBox(list(buttons.values()), layout={"justify_content": "space-between"}), status)
        render_panel()
        mirror("query", query=number, left=first, right=second, session=session.session.session_id)
        shown_at[0] = time.monotonic()

    def click(side: str):
        def handler(_button) -> None:
            # The kernel handles clicks one after another: a double click's second click arrives
            # right after the first one's new query is drawn, before anyone could have seen it.
            if time.monotonic() - shown_at[0] < REPEAT_CLICK_S:
                return
            for button in buttons.values():
                button.disabled = True
            status.value = "<p class='waiting' style='font-size:1.1em'><i>Loading the next question…</i></p>"
            session.answer_side(len(session.session.answers) + 1, side)
            render_message()
            show_query() if not session.done else show_state()
        return handler

    for side, button in buttons.items():
        button.on_click(click(side))

    def show_state() -> None:
        radios = []
        rows = [w.HTML("<h2>Now, what do <i>you</i> prefer?</h2><p>Please answer every question; then save. "
                       "After that, the robot will tell you what it inferred from your answers.</p>")]
        for sub in space.sub_preferences:
            text, options = question(sub)
            radio = w.RadioButtons(options=options, value=None, layout={"width": "auto"})
            radios.append(radio)
            rows += [w.HTML(f"<p style='margin-bottom:0'><b>{html.escape(text)}</b></p>"), radio]
        save = w.Button(description="Save my answers", disabled=True, layout={"width": "220px", "height": "46px"})

        def on_change(_change) -> None:
            save.disabled = any(r.value is None for r in radios)

        for radio in radios:
            radio.observe(on_change, names="value")

        def on_save(_button) -> None:
            if any(r.value is None for r in radios):
                return
            session.state(int(space.index_of(np.array([[r.value for r in radios]]))[0]))
            render_message()
            if session.error is None:
                show_reveal()

        save.on_click(on_save)
        box.children = (*rows, save)
        render_panel()
        mirror("state", session=session.session.session_id)
        drawings.prepare((pool.optimal[session.session.episode][session.map_preference()],), ("The robot's plan for you",))

    def show_reveal() -> None:
        best = session.map_preference()
        plan = storyboards((pool.optimal[session.session.episode][best],), ("The robot's plan for you",))[0]
        verdict = w.RadioButtons(options=[("Yes", "yes"), ("Partly", "partly"), ("No", "no")], value=None)
        finish = w.Button(description="Finish", layout={"width": "220px", "height": "46px"})
        thanks = w.HTML()

        def on_finish(_button) -> None:
            if verdict.value in REVEAL_ANSWERS:
                session.reveal_answer(verdict.value)
            render_message()
            thanks.value = "<h3 class='finished'>Thank you! You can close this page now.</h3>"
            finish.disabled = True

        finish.on_click(on_finish)
        box.children = (w.HTML(f"<h2>What the robot inferred from your answers</h2><p data-preference='{best}'>"
                               f"{preference_words(space, best)}</p>"),
                        w.Image(value=plan, format="svg+xml", layout={"width": "60%"}),
                        w.HTML("<p><b>Is this how you would want it done?</b> (optional)</p>"), verdict, finish, thanks)
        render_panel()
        mirror("reveal", session=session.session.session_id, preference=best)

    {"consent": show_consent, "queries": show_query, "state": show_state, "reveal": show_reveal}[session.step]()
    page = w.VBox([box, message, state, panel], layout={"max_width": "1400px"})
    return page


def write_participant_notebook(source: Path, target: Path) -> Path:
    """The notebook Voilà serves: ``source`` without its cells tagged ``reader`` (notebook 09's
    note to the reader, which participants must not see; Voilà itself cannot leave a
    markdown cell out), written atomically."""
    from ..core.artifacts import atomic_write_text

    notebook = json.loads(Path(source).read_text())
    notebook["cells"] = [c for c in notebook["cells"] if "reader" not in c.get("metadata", {}).get("tags", [])]
    atomic_write_text(Path(target), json.dumps(notebook, indent=1, ensure_ascii=False) + "\n")
    return Path(target)
