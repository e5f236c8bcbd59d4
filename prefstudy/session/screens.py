"""The participants' page's screens, each built once (ipywidgets) and filled when shown: consent,
instructions, a question, the participant's own preference, the reveal. The page
(:class:`~prefstudy.session.page.QueryPage`) shows one at a time by its CSS ``display``.

Where things sit, and why:
- a question's two storyboards sit in a row of one fixed height (the window's, less the header
  and the buttons), each picture scaled to fit it: the answer buttons are at the same place on
  every question, and in view, whichever plans are compared;
- the instructions' example comes before "Start the questions", so it is not skipped;
- the reveal puts its plan beside its words, the plan scaled to the window's height, so that the
  optional question and Finish are in view at 1366x768 for every preference.
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable

from .page_text import INSTRUCTIONS, question, reveal_html

REPEAT_CLICK_S = 0.25  # a click handled this soon after a new query was drawn repeats the previous one (a double click)
BIG_BUTTON = {"width": "220px", "height": "46px"}
# the row of a question's storyboards: the window less the header (~95 px with Voilà's margins) and the buttons (~110 px)
STORYBOARD_ROW = {"height": "max(340px, calc(100vh - 205px))", "justify_content": "space-between", "align_items": "flex-start"}
STORYBOARD = {"width": "49.5%", "height": "100%", "object_fit": "contain", "object_position": "top"}
EXAMPLE = {"width": "49.5%", "height": "auto"}
REVEAL_PLAN = {"width": "50%", "height": "max(400px, calc(100vh - 40px))", "object_fit": "contain", "object_position": "top left"}
ANSWER_COLOURS = {"left": "#d6eaf8", "right": "#fdebd0", "none": "#eeeeee"}


def _hidden_box(children) -> object:
    import ipywidgets as w

    return w.VBox(children, layout={"display": "none"})


class ConsentScreen:
    """Welcome and consent; ``agree()`` on "I agree, start"."""

    def __init__(self, consent: str, agree: Callable[[], None]) -> None:
        import ipywidgets as w

        button = w.Button(description="I agree, start", layout=BIG_BUTTON)
        button.on_click(lambda _button: agree())
        self.box = _hidden_box([w.HTML(consent), button])


class InstructionsScreen:
    """How to read a plan, the example pair, then "Start the questions" (``start()``)."""

    def __init__(self, start: Callable[[], None]) -> None:
        import ipywidgets as w

        self.example = (w.Image(format="svg+xml", layout=EXAMPLE), w.Image(format="svg+xml", layout=EXAMPLE))
        button = w.Button(description="Start the questions", layout=BIG_BUTTON)
        button.on_click(lambda _button: start())
        self.box = _hidden_box([w.HTML(INSTRUCTIONS), w.HBox(list(self.example), layout={"justify_content": "space-between"}),
                                w.HTML("<p>When you have read the example, start the questions.</p>"), button])

    def show(self, svgs: list[bytes]) -> None:
        self.example[0].value, self.example[1].value = svgs


class QueryScreen:
    """One question: the header, storyboards A and B, and the three answer buttons
    (``click(side)``, side ``left``, ``right`` or ``none``)."""

    def __init__(self, click: Callable[[str], None]) -> None:
        import ipywidgets as w

        self.left, self.right = w.Image(format="svg+xml", layout=STORYBOARD), w.Image(format="svg+xml", layout=STORYBOARD)
        for picture in (self.left, self.right):
            picture.add_class("query-storyboard")  # what the browser clock waits for
        self.header, self.status = w.HTML(), w.HTML()
        self.buttons = {side: w.Button(description=label, layout={"width": "32%", "height": "46px"})
                        for side, label in zip(("left", "right", "none"), ("I prefer A", "I prefer B", "No preference"))}
        for side, button in self.buttons.items():
            button.style.button_color, button.style.font_weight = ANSWER_COLOURS[side], "bold"
            button.add_class("answer-button")
            button.on_click(lambda _button, side=side: click(side))
        self.drawn_at = 0.0  # time.monotonic() when the kernel drew the question
        self.box = _hidden_box([self.header, w.HBox([self.left, self.right], layout=STORYBOARD_ROW),
                                w.HBox(list(self.buttons.values()), layout={"justify_content": "space-between"}), self.status])

    def show(self, svgs: list[bytes], number: int, total: int) -> None:
        """Question ``number`` of ``total`` with its two storyboards (left, right), buttons enabled."""
        self.left.value, self.right.value = svgs
        self.header.value = (f"<div style='display:flex;justify-content:space-between;align-items:baseline'>"
                             f"<b style='font-size:1.2em'>Which way of setting the table do you prefer?</b>"
                             f"<span>Question {number} of {total}</span></div>")
        self.status.value = ""
        for button in self.buttons.values():
            button.disabled = False
        self.drawn_at = time.monotonic()

    def is_repeat(self) -> bool:
        """Whether a click now is a double click's second half (the kernel handles clicks in turn:
        that one arrives right after the first one's new question is drawn, before anyone saw it)."""
        return time.monotonic() - self.drawn_at < REPEAT_CLICK_S

    def wait(self) -> None:
        """The buttons off and "Loading the next question…" while the answer is saved."""
        for button in self.buttons.values():
            button.disabled = True
        self.status.value = "<p class='waiting' style='font-size:1.1em'><i>Loading the next question…</i></p>"


class OwnPreferenceScreen:
    """The participant's own preference: one plain question per sub-preference, none chosen, and
    Save (``save(values)``) enabled only when every one is answered."""

    def __init__(self, space, save: Callable[[list[int | None]], None]) -> None:
        import ipywidgets as w

        rows = [w.HTML("<h2>Now, what do <i>you</i> prefer?</h2><p>Please answer every question; then save. "
                       "After that, the robot will tell you what it inferred from your answers.</p>")]
        self.radios = []
        for sub in space.sub_preferences:
            text, options = question(sub)
            radio = w.RadioButtons(options=options, value=None, layout={"width": "auto"})
            radio.observe(lambda _change: self._enable_save(), names="value")
            self.radios.append(radio)
            rows += [w.HTML(f"<p style='margin-bottom:0'><b>{html.escape(text)}</b></p>"), radio]
        self.save_button = w.Button(description="Save my answers", disabled=True, layout=BIG_BUTTON)
        self.save_button.on_click(lambda _button: save([r.value for r in self.radios]))
        self.box = _hidden_box([*rows, self.save_button])

    def _enable_save(self) -> None:
        self.save_button.disabled = any(r.value is None for r in self.radios)


class RevealScreen:
    """The robot's guess beside its plan, "Is this how you would want it done?" and Finish
    (``finish(answer)``, answer ``yes``, ``partly``, ``no`` or None)."""

    def __init__(self, finish: Callable[[str | None], None]) -> None:
        import ipywidgets as w

        self.inferred = w.HTML()
        self.plan = w.Image(format="svg+xml", layout=REVEAL_PLAN)
        self.verdict = w.RadioButtons(options=[("Yes", "yes"), ("Partly", "partly"), ("No", "no")], value=None)
        self.finish_button = w.Button(description="Finish", layout=BIG_BUTTON)
        self.finish_button.on_click(lambda _button: finish(self.verdict.value))
        words = w.VBox([self.inferred, w.HTML("<p><b>Is this how you would want it done?</b> (optional)</p>"), self.verdict,
                        self.finish_button], layout={"width": "48%", "margin": "0 0 0 2%"})
        self.box = _hidden_box([w.HBox([self.plan, words], layout={"align_items": "flex-start"})])

    def show(self, space, guess, plan_svg: bytes) -> None:
        self.plan.value = plan_svg
        self.inferred.value = reveal_html(space, guess)
