"""The experimenter's panel (``?experimenter=1``), under the participant's page so that the
storyboards keep the size a participant sees: the session, what chose the query, the posterior's
marginals (the learned model's beside them), and the answers so far with their times. It names
no file and no path of the machine: the session id is what finds its file.
"""

from __future__ import annotations

import html

from ..data.users import beta_label
from ..evaluation.active import LEARNED_MODEL, LEARNED_PREFIX
from .drawings import marginal_svg


def chooser_words(strategy: str, assumed_beta: float | None) -> str:
    """What chose the queries, in words: ``information gain on the exact posterior (β = 10)``."""
    beta = "noise-free" if assumed_beta is None else f"β = {assumed_beta:g}"
    if strategy == "random":
        return "random"
    if strategy.startswith(LEARNED_PREFIX):
        return (f"{strategy.removeprefix(LEARNED_PREFIX).replace('_', ' ')} on the learned posterior "
                f"({LEARNED_MODEL.format(beta_label(assumed_beta))})")
    return f"{strategy.replace('_', ' ')} on the exact posterior ({beta})"


def panel_text(session) -> str:
    """The panel's first block (HTML): the session, its chooser, the pair and side shown, and
    the learned model's last failure, if any."""
    record = session.session
    pair = "" if session.done else "<br>A: trajectory {} · B: trajectory {} · left: {}".format(*session.current_pair(),
                                                                                             session.current_sides()[0])
    model_problem = "" if not session.model_error else (
        f"<br><span class='model-error' style='color:#b03a2e'>learned model: {html.escape(session.model_error)}</span>")
    return (f"<div style='line-height:1.35'><h4 style='margin:0 0 4px 0'>Experimenter</h4><div class='experimenter' "
            f"style='overflow-wrap:anywhere'>session {record.session_id} ({record.mode})<br>"
            f"query chosen by: {chooser_words(session.strategy, session.assumed_beta)}{pair}{model_problem}</div></div>")


def answers_table(answers: list[dict]) -> str:
    """The answers so far (HTML), with the kernel's time of each and the browser's decision time."""
    def decision(answer: dict) -> str:
        from datetime import datetime

        if not answer.get("shown_at") or not answer.get("clicked_at"):
            return "–"
        seconds = (datetime.fromisoformat(answer["clicked_at"]) - datetime.fromisoformat(answer["shown_at"])).total_seconds()
        return f"{seconds:.1f} s"

    rows = "".join(f"<tr><td>{a['query']}</td><td>{a['pair'][0]}/{a['pair'][1]}</td><td>{a['answer']}</td>"
                   f"<td>{html.escape(a['answered_at'][11:19])}</td><td>{decision(a)}</td></tr>" for a in answers)
    return (f"<table class='answers' style='line-height:1.3'><tr><th>#</th><th>A/B</th><th>answer</th>"
            f"<th>at (UTC)</th><th>decided in</th></tr>{rows}</table>")


class ExperimenterPanel:
    """The panel's widget (:attr:`box`, hidden unless ``shown``), drawn again by :meth:`render`."""

    def __init__(self, space, drawings, shown: bool) -> None:
        import ipywidgets as w

        self.space, self.drawings, self.shown = space, drawings, shown
        self.box = w.HBox(layout={"display": "flex" if shown else "none", "margin": "16px 0 0 0", "padding": "8px",
                                  "border": "1px solid #bbb", "align_items": "flex-start"})

    @property
    def children(self):
        return self.box.children

    def render(self, session) -> None:
        """Show ``session`` as it stands (nothing when the panel is not shown)."""
        if not self.shown:
            return
        import ipywidgets as w

        from ..data.posterior import marginals

        heads = [h[0] for h in marginals(session.posterior[None, :], self.space.value_indices, self.space.head_sizes)]
        chart = self.drawings.figure(lambda: marginal_svg(heads, self.space, session.model_marginals))
        self.box.children = (w.HTML(panel_text(session), layout={"width": "30%"}),
                             w.Image(value=chart, format="svg+xml", layout={"width": "36%"}),
                             w.HTML(answers_table(session.session.answers), layout={"width": "32%", "margin": "0 0 0 2%"}))
