"""Notebook 09's query session: a person answers pairwise queries in a served page.

:class:`QuerySession` holds the logic (which pair next, the posterior, saving after every
answer) and never draws; :func:`session_widgets` lays it out with ipywidgets: two storyboards
side by side, buttons "A", "B" and "no preference", a progress line, and bar charts of each
sub-preference's posterior marginal after every answer. At the end the page shows the
inferred preference in words and the robot's plan for it in the participant's episode.

Served with Voilà (``make session``), a participant sees no code. The URL's query string picks
the session: ``?session=<id>`` resumes a saved one (its answers are kept; the next query is
the first unanswered one), no ``session`` starts a new one, ``?config=configs/X.yaml`` reads
another run's artifacts.
"""

from __future__ import annotations

import io
import os
import time
from pathlib import Path
from urllib.parse import parse_qs

import numpy as np

from ..core.errors import ArtifactError, PrefstudyError
from ..evaluation.active import STRATEGIES, QueryPool, _entropy, first_best, scores
from .sessions import (
    ANSWER_CODES,
    Session,
    config_sha256,
    new_session_id,
    now,
    read_session,
    save_session,
    session_path,
)
from .users import ChoiceModel

ANSWER_LABELS = {"A": "A", "B": "B", "none": "no preference"}
REPEAT_CLICK_S = 0.6  # a click handled this soon after a new query was drawn repeats the previous one


def page_settings(config: str, session: str) -> dict[str, str]:
    """The notebook's parameters, overridden by the served page's URL query string (Voilà puts
    it in the kernel's ``QUERY_STRING``): ``config`` and ``session``."""
    query = parse_qs(os.environ.get("QUERY_STRING", ""))
    return {"config": query.get("config", [config])[0], "session": query.get("session", [session])[0]}


class QuerySession:
    """One participant's session over the test split's pairs of one episode.

    Args:
        candidates: the test split's pairs (:func:`prefstudy.evaluation.active.test_query_pool`).
        choice: the choice model whose likelihood the posterior uses, at ``assumed_beta``.
        predict: optionally ``f(queries (1, l, 2), choices (1, l)) -> (name, marginals, preference id)``,
            a learned model's prediction shown beside the exact posterior (:func:`model_predictor`).
        resume: a saved session to continue, or None for a new one.
    """

    def __init__(self, config, candidates: QueryPool, choice: ChoiceModel, assumed_beta: float | None, strategy: str,
                 episode: int, queries: int, folder: Path, rng: np.random.Generator, predict=None,
                 resume: Session | None = None) -> None:
        from .. import __version__

        strategy = strategy if resume is None else resume.strategy  # a resumed session keeps its own settings
        if strategy not in STRATEGIES:
            raise PrefstudyError(f"strategy {strategy!r}: use one of {', '.join(STRATEGIES)}")
        self.folder, self.rng, self.predict, self.strategy = Path(folder), rng, predict, strategy
        self.assumed_beta = assumed_beta if resume is None else resume.assumed_beta
        episode = episode if resume is None else resume.episode
        self.pair_ids = np.flatnonzero(candidates.episode == episode)
        if len(self.pair_ids) < queries:
            raise PrefstudyError(f"episode {episode} has {len(self.pair_ids)} test pairs, fewer than {queries} queries")
        self.pairs = candidates.pairs[self.pair_ids]
        self.likelihood = candidates.likelihood(choice, self.assumed_beta)[self.pair_ids]  # (C, |P|, 3)
        self.log_likelihood = np.log(np.maximum(self.likelihood, 1e-300))
        self.outcome_entropy = _entropy(self.likelihood)  # (C, |P|), for information gain
        self.session = resume or Session(new_session_id(rng), config.name, config_sha256(config), __version__,
                                         assumed_beta, strategy, int(episode), queries, now())
        self.log_post = np.zeros(self.likelihood.shape[1])
        self.asked: list[int] = []
        for answer in self.session.answers:  # a resumed session: replay its answers
            index = self._index_of(answer["pair"])
            self.asked.append(index)
            self.log_post += self.log_likelihood[index, :, ANSWER_CODES[answer["answer"]]]
        self.error: str | None = None
        self.model_marginals: list[np.ndarray] | None = None
        self.current = None if self.done else self._next()
        self.asked_at = now()

    @property
    def done(self) -> bool:
        return len(self.session.answers) >= self.session.queries_total

    @property
    def posterior(self) -> np.ndarray:
        """Shape (|P|,): the exact posterior (uniform prior) at the assumed beta."""
        post = np.exp(self.log_post - self.log_post.max())
        return post / post.sum()

    def map_preference(self) -> int:
        return int(np.argmax(self.posterior))

    def current_pair(self) -> tuple[int, int]:
        a, b = self.pairs[self.current]
        return int(a), int(b)

    def _index_of(self, pair) -> int:
        hits = np.flatnonzero((self.pairs[:, 0] == pair[0]) & (self.pairs[:, 1] == pair[1]))
        if not len(hits):
            raise ArtifactError(f"session {self.session.session_id}: pair {pair} is not a test pair of its episode")
        return int(hits[0])

    def _next(self) -> int:
        available = np.ones(len(self.pairs), bool)
        available[self.asked] = False
        if self.strategy == "random":
            score = self.rng.random(len(self.pairs))
        else:
            score = scores(self.strategy, self.posterior[None, :], self.likelihood, self.outcome_entropy)[0]
        return int(first_best(np.where(available, score, -np.inf)))

    def answer(self, query: int, answer: str) -> bool:
        """Record ``answer`` to query number ``query`` (1-based) and save; False, recording
        nothing, when that query was already answered (a double click) or the session is over.
        A failed save keeps the answer in memory and sets :attr:`error`."""
        if self.done or query != len(self.session.answers) + 1:
            return False
        a, b = self.current_pair()
        self.asked.append(self.current)
        self.log_post += self.log_likelihood[self.current, :, ANSWER_CODES[answer]]
        self.session.answers.append({"query": query, "pair": [a, b], "answer": answer, "asked_at": self.asked_at,
                                     "answered_at": now()})
        shown = {"exact_posterior_map": self.map_preference(), "model": None, "model_map": None}
        if self.predict is not None:
            name, self.model_marginals, predicted = self.predict(self.pairs[self.asked][None, :, :], self.choices()[None, :])
            shown.update(model=name, model_map=int(predicted))
        self.session.answers[-1]["shown"] = shown
        self.session.complete = self.done
        self.save()
        if not self.done:
            self.current = self._next()
            self.asked_at = now()
        return True

    def choices(self) -> np.ndarray:
        return np.array([ANSWER_CODES[a["answer"]] for a in self.session.answers], dtype=np.int64)

    def save(self) -> None:
        try:
            save_session(self.folder, self.session)
            self.error = None
        except ArtifactError as error:
            self.error = str(error)


def open_session(config, settings: dict[str, str], folder: Path, **kwargs) -> QuerySession:
    """A new session, or the saved one the URL names (``?session=<id>``)."""
    resume = read_session(session_path(folder, settings["session"])) if settings.get("session") else None
    return QuerySession(config, folder=folder, resume=resume, **kwargs)


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=160)  # crisp at its shown size on a 2x screen too
    plt.close(fig)
    return buffer.getvalue()


def marginal_figure(session: QuerySession, space, model_marginals: list[np.ndarray] | None = None):
    """Bar charts of each sub-preference's posterior marginal (and a model's, if given)."""
    import matplotlib.pyplot as plt

    from .posterior import marginals

    heads = marginals(session.posterior[None, :], space.value_indices, space.head_sizes)
    fig, axes = plt.subplots(1, len(space.sub_preferences), figsize=(3.2 * len(space.sub_preferences), 2.2))
    for n, (ax, sub) in enumerate(zip(np.atleast_1d(axes), space.sub_preferences)):
        mass = heads[n][0]
        ax.barh(range(len(sub.values)), mass, color="#2e86c1", label="exact posterior")
        if model_marginals is not None:
            ax.scatter(model_marginals[n], range(len(sub.values)), color="k", marker="D", zorder=3, label="learned model")
        if n == 0:
            ax.legend(fontsize=7, loc="lower right")
        ax.set_yticks(range(len(sub.values)), [v.replace("_", " ") for v in sub.values])
        ax.set_xlim(0, 1)
        ax.set_title(sub.name.replace("_", " "), fontsize=10)
    fig.tight_layout()
    return fig


def session_widgets(session: QuerySession, pool, space):
    """The page: storyboards A and B, the answer buttons, progress, the posterior's marginals,
    and at the end the inferred preference in words and the storyboard of the pool's optimal
    plan for it in the session's episode."""
    import ipywidgets as w
    import matplotlib.pyplot as plt

    from ..evaluation.storyboard import PANEL_WIDTH, draw_storyboard, storyboard_height

    def storyboard(trajectory_id: int, title: str, beside: int | None = None) -> bytes:
        """One storyboard, as tall as the pair it is shown in needs (one scale for A and B)."""
        shown = [pool.trajectories[i] for i in (trajectory_id, beside) if i is not None]
        fig, ax = plt.subplots(figsize=(PANEL_WIDTH, storyboard_height(shown)))
        fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.93)
        draw_storyboard(ax, pool.trajectories[trajectory_id], title)
        return _png(fig)

    progress = w.HTML()
    left, right = w.Image(format="png", layout={"width": "49%"}), w.Image(format="png", layout={"width": "49%"})
    caption = w.HTML()
    buttons = {k: w.Button(description=label, layout={"width": "180px", "height": "44px"}) for k, label in ANSWER_LABELS.items()}
    marginals = w.Image(format="png", layout={"width": "90%"})
    message = w.HTML()
    ending = w.VBox()

    def render_message() -> None:
        message.value = "" if not session.error else (
            f"<p class='save-error' style='color:#b03a2e;font-weight:bold'>Your answer could not be saved: "
            f"{session.error}. Please tell the experimenter.</p>")

    def render() -> None:
        done = session.done
        render_message()
        marginals.value = _png(marginal_figure(session, space, session.model_marginals))
        if not done:
            a, b = session.current_pair()
            number = len(session.session.answers) + 1
            left.value, right.value = storyboard(a, "A", b), storyboard(b, "B", a)
            caption.value = f"<small data-pair='{a},{b}'>session {session.session.session_id} · A: trajectory {a} · B: trajectory {b}</small>"
            for button in buttons.values():
                button.disabled = False
            # last: the new query's number appears when its storyboards are drawn
            progress.value = f"<h3 data-query='{number}'>Query {number} of {session.session.queries_total}</h3>" \
                             "<p>Which way of setting the table do you prefer?</p>"
            return
        best = session.map_preference()
        progress.value = f"<h3 data-query='done'>Thank you: all {session.session.queries_total} queries answered</h3>"
        caption.value = f"<small>session {session.session.session_id}</small>"
        for button in buttons.values():
            button.disabled = True
        words = "; ".join(f"{s.name.replace('_', ' ')}: <b>{s.values[v].replace('_', ' ')}</b>"
                          for s, v in zip(space.sub_preferences, space.value_indices[best]))
        plan = w.Image(value=storyboard(pool.optimal[session.session.episode][best], "The robot's plan for you"), format="png", layout={"width": "60%"})
        menus = [w.Dropdown(options=[v.replace("_", " ") for v in s.values], description=s.name.replace("_", " "),
                            style={"description_width": "160px"}) for s in space.sub_preferences]
        keep = w.Button(description="Save what I prefer")

        def state(_button) -> None:
            values = np.array([[m.index for m in menus]])
            session.session.stated_preference = int(space.index_of(values)[0])
            session.save()
            keep.description = "Saved" if session.error is None else "Could not save"
            render_message()

        keep.on_click(state)
        ending.children = (w.HTML(f"<p data-preference='{best}'>Your inferred preference: {words} "
                                  f"(probability {session.posterior[best]:.2f})</p>"), plan,
                           w.HTML("<p>In your own words: what did you prefer?</p>"), *menus, keep)
        left.layout.display = right.layout.display = "none"

    shown_at = [0.0]

    def click(key: str):
        def handler(_button) -> None:
            # The kernel handles clicks one after another: a double click's second click arrives
            # right after the first one's new query is drawn, before anyone could have seen it.
            if time.monotonic() - shown_at[0] < REPEAT_CLICK_S:
                return
            for button in buttons.values():
                button.disabled = True
            session.answer(len(session.session.answers) + 1, key)
            render()
            shown_at[0] = time.monotonic()
        return handler

    for key, button in buttons.items():
        button.on_click(click(key))
    render()
    return w.VBox([progress, w.HBox([left, right]), caption, w.HBox(list(buttons.values())), message, marginals, ending])


def model_predictor(config, space, pool, models_folder: Path, name: str):
    """A trained model's marginals and MAP for :class:`QuerySession`, or None when ``name``
    was not trained. Any number of queries works for ``set`` and ``compositional`` models."""
    import torch

    from ..learning.model import pool_tensors
    from ..learning.training_stage import load_trained

    tensors = pool_tensors(pool.trajectories, config.training.with_state)
    model = load_trained(config, space, tensors, models_folder, name)
    if model is None:
        return None

    def predict(queries: np.ndarray, choices: np.ndarray):
        with torch.no_grad():
            logits = model(tensors, torch.as_tensor(queries), torch.as_tensor(choices))
        marginals = [torch.softmax(z[0], dim=0).numpy() for z in logits]
        return name, marginals, int(space.index_of(np.array([[m.argmax() for m in marginals]]))[0])

    return predict
