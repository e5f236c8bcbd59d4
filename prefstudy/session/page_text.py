"""What the participants' page says, as functions of the study: the consent and the
instructions, the plain questions for the participant's own preference, a preference in words,
the reveal (confident, or saying it could not tell), and the end screens. Pure text: no widget.
"""

from __future__ import annotations

import html
from pathlib import Path

from ..core.errors import ConfigError
from .guess import RevealGuess, chance_words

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


def reveal_html(space, guess: RevealGuess) -> str:
    """The reveal's words for ``guess``: the inferred preference, or, for a doubtful guess, that
    the robot could not tell, with the most probable preferences and their chances in words."""
    best = guess.preference
    if not guess.doubtful:
        return (f"<h2>What the robot inferred from your answers</h2><p data-preference='{best}' data-doubtful='false'>"
                f"{preference_words(space, best)}</p><p>The robot's plan for it is on the left.</p>")
    rows = "".join(f"<li style='margin-bottom:6px'>{preference_words(space, p)}<br><i>{html.escape(chance_words(q))}</i></li>"
                   for p, q in guess.alternatives)
    return (f"<h2>What the robot inferred from your answers</h2><p class='doubt' data-preference='{best}' data-doubtful='true'>"
            "<b>“I could not tell your preference from your answers.”</b> They fit several ways of setting the table "
            f"about as well. The ones that fit best, and how likely each is from your answers:</p>"
            f"<ol class='alternatives' style='margin-top:0'>{rows}</ol><p>The robot's plan for the first of these is on the left.</p>")


EXAMPLE_TITLES = ("Example A", "Example B")
REVEAL_TITLE = "The robot's plan for you"
PAGE_FAILED = "This page cannot be shown right now. Please tell the experimenter."
