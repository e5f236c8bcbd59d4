"""The logic of a query session with a person: which pair next, on which side, the posterior,
the guess, saving after every answer. It never draws (:mod:`prefstudy.session.page` does).

A :class:`QuerySession` is its file (:class:`~prefstudy.session.record.SessionRecord`) and its
decisions (:class:`~prefstudy.session.chooser.QueryChooser`); what the visit's URL selects is
:mod:`prefstudy.session.links`'s.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.errors import ArtifactError, PrefstudyError
from ..data.posterior import posterior_from_log, session_map
from ..data.users import ChoiceModel
from ..evaluation.active import QueryPool
from .chooser import QueryChooser, left_is_a
from .files import ANSWER_CODES, Session, browser_time, new_session_id, now, read_session, session_path
from .guess import RevealGuess, reveal_guess
from .links import CANNOT_CONTINUE, LINK_NOT_VALID, PageRefusal
from .model_process import one_line
from .record import SessionRecord
from .study import study_sha256

SIDES = ("left", "right", "none")  # what a participant clicks: "I prefer A" (left), "I prefer B" (right), "No preference"


@functools.cache
def page_version() -> str:
    """The package's version and a hash of the page's own code (this package's ``session``
    modules and the storyboard drawing, :func:`~prefstudy.session.drawings.drawing_sources`):
    what a participant saw, to the byte."""
    from .. import __version__
    from .drawings import drawing_sources

    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted({*here.glob("*.py"), *drawing_sources()}):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return f"{__version__}+{digest.hexdigest()[:12]}"


class SessionQuestions(SessionRecord):
    """The questions of a session: those asked, the current one, its sides and its times.

    Args:
        session: the session file's content. folder: its sessions folder.
        chooser: what chooses the pairs (:class:`~prefstudy.session.chooser.QueryChooser`).
        rng: draws the ``random`` strategy's pairs.
    """

    def __init__(self, session: Session, folder: Path, chooser: QueryChooser, rng: np.random.Generator) -> None:
        super().__init__(session, folder)
        self.chooser, self.rng, self.pairs = chooser, rng, chooser.pairs
        self.asked: list[int] = [self._index_of(k, a["pair"]) for k, a in enumerate(session.answers)]
        self.current = None if self.done else chooser.next(self.asked, self.choices(), rng)
        self.asked_at: str | None = None  # when the kernel built the current question
        self.browser: dict[str, str] = {}  # the browser's shown_at / clicked_at of the current question

    def _index_of(self, k: int, pair) -> int:
        index = self.chooser.index_of(pair)
        if index is None:
            raise ArtifactError(f"{session_path(self.folder, self.session.session_id)}: key 'answers[{k}].pair': {pair} "
                                f"is not a test pair of episode {self.session.episode}")
        return index

    def choices(self) -> np.ndarray:
        """Shape (answers,): the answers' codes (:data:`~prefstudy.session.files.ANSWER_CODES`)."""
        return np.array([ANSWER_CODES[a["answer"]] for a in self.session.answers], dtype=np.int64)

    def current_pair(self) -> tuple[int, int]:
        """The current query's pair (A, B) as the test pool holds it."""
        a, b = self.pairs[self.current]
        return int(a), int(b)

    def left_is_a(self, query: int) -> bool:
        """Whether query ``query`` (1-based) shows A on the left (:func:`~prefstudy.session.chooser.left_is_a`)."""
        return left_is_a(self.session.session_id, self.session.queries_total, query)

    def current_sides(self) -> tuple[int, int]:
        """(left, right): the trajectories shown on each side for the current query."""
        a, b = self.current_pair()
        return (a, b) if self.left_is_a(len(self.session.answers) + 1) else (b, a)

    def mark_asked(self) -> None:
        """The kernel has built the current question: its ``asked_at`` (the kernel's clock)."""
        self.asked_at, self.browser = now(), {}

    def browser_reported(self, query: int, event: str, epoch_ms: float) -> None:
        """The participant's browser says the current question was ``shown`` (both storyboards
        drawn) or ``clicked``, at ``epoch_ms`` on its clock; a report on another query is dropped."""
        if event in ("shown", "clicked") and query == len(self.session.answers) + 1 and not self.done:
            self.browser[f"{event}_at"] = browser_time(epoch_ms)

    def question_times(self) -> dict:
        """The current question's times for its answer record (see :mod:`prefstudy.session.files`)."""
        return {"asked_at": self.asked_at or now(), "shown_at": self.browser.get("shown_at"),
                "clicked_at": self.browser.get("clicked_at"), "answered_at": now()}


class SessionInference(SessionQuestions):
    """What a session's answers say: the exact posterior at the assumed β, and the guess."""

    @property
    def log_posterior(self) -> np.ndarray:
        """Shape (|P|,): log P(V | answers) + const at the assumed beta, as stage 06 recomputes it."""
        return self.chooser.log_posterior(self.asked, self.choices())

    @property
    def posterior(self) -> np.ndarray:
        """Shape (|P|,): the exact posterior (uniform prior) at the assumed beta."""
        return posterior_from_log(self.log_posterior)

    def map_preference(self) -> int:
        """The robot's guess (:func:`prefstudy.data.posterior.session_map`: the rule stage 06 scores)."""
        return session_map(self.log_posterior, self.session.session_id)

    def reveal(self) -> RevealGuess:
        """The guess the page reveals (:func:`~prefstudy.session.guess.reveal_guess`: a pure
        function of the answers and the session id), recorded once with its time; a session that
        recorded its reveal shows that one again."""
        record = self.session
        if record.revealed_preference is not None and record.revealed_probability is not None:
            return RevealGuess(record.revealed_preference, record.revealed_probability, bool(record.revealed_doubtful),
                               tuple((int(p), float(q)) for p, q in record.revealed_alternatives or ()))
        guess = reveal_guess(self.log_posterior, record.session_id)
        self.record_reveal(guess)
        return guess


class QuerySession(SessionInference):
    """One participant's session over the test split's pairs of one episode.

    Args:
        config: the study. candidates, choice, assumed_beta, strategy, episode, queries, learned:
            what chooses the pairs (:class:`~prefstudy.session.chooser.QueryChooser`); a resumed
            session keeps its own strategy, β, episode and number of queries.
        folder: the sessions folder. rng: draws the session id and the ``random`` strategy's pairs.
        predict: optionally ``f(queries (1, l, 2), choices (1, l)) -> (name, marginals, preference id)``,
            a learned model's prediction recorded beside the exact posterior's (:func:`robot_map_after`).
        resume: a saved session to continue, or None for a new one. mode, consent_sha256: ``participant`` or ``experimenter``, and the consent text's SHA-256 (a new session's).
    """

    def __init__(self, config, candidates: QueryPool, choice: ChoiceModel, assumed_beta: float | None, strategy: str,
                 episode: int, queries: int, folder: Path, rng: np.random.Generator, predict=None,
                 resume: Session | None = None, mode: str = "participant", consent_sha256: str | None = None,
                 learned: Callable[[float | None], np.ndarray] | None = None) -> None:
        from .. import __version__

        r = resume  # a resumed session keeps its own settings
        where = str(session_path(Path(folder), r.session_id)) if r is not None else "notebook 09"
        chooser = QueryChooser(candidates, choice, assumed_beta if r is None else r.assumed_beta, strategy if r is None else r.strategy,
                               episode if r is None else r.episode, queries if r is None else r.queries_total, learned, where)
        self.strategy, self.assumed_beta, self.predict = chooser.strategy, assumed_beta if r is None else r.assumed_beta, predict
        # the model's last marginals, or its last failure (its MAP is then not recorded; the answer is)
        self.model_marginals, self.model_error = None, None
        super().__init__(r or Session(new_session_id(rng), config.name, study_sha256(config), __version__, assumed_beta,
                                      strategy, int(episode), queries, now(), mode=mode, page_version=page_version(),
                                      consent_sha256=consent_sha256), folder, chooser, rng)

    def answer_side(self, query: int, side: str) -> bool:
        """Record a click ("left", "right" or "none") on query ``query`` in trajectory terms (see :meth:`answer`)."""
        if side == "none":
            return self.answer(query, "none")
        return self.answer(query, "A" if (side == "left") == self.left_is_a(query) else "B")

    def answer(self, query: int, answer: str) -> bool:
        """Record ``answer`` to query number ``query`` (1-based) and save; False, recording
        nothing, when that query was already answered (a double click), the session is over, or
        it continues in another window. A failed save keeps the answer in memory and sets :attr:`error`."""
        if self.done or self.elsewhere or query != len(self.session.answers) + 1:
            return False
        a, b = self.current_pair()
        self.asked.append(self.current)
        self.session.answers.append({"query": query, "pair": [a, b], "left": a if self.left_is_a(query) else b, "answer": answer,
                                     **self.question_times()})
        robot_map, self.model_marginals, self.model_error = robot_map_after(self.predict, self.pairs[self.asked], self.choices(),
                                                                            self.map_preference())
        self.session.answers[-1]["robot_map"] = robot_map
        self.session.complete = self.done
        if not self.save():
            self.asked.pop()
            self.session.answers.pop()
            self.session.complete = False
            return False
        if not self.done:
            self.current = self.chooser.next(self.asked, self.choices(), self.rng)
            self.asked_at, self.browser = None, {}
        return True


def robot_map_after(predict, queries: np.ndarray, codes: np.ndarray, exact_map: int) -> tuple[dict, list | None, str | None]:
    """What the robot would guess after an answer (the session file's ``robot_map``), the learned
    model's marginals for the experimenter's panel, and why the model gave none.

    Args:
        predict: the learned model (``f(queries (1, l, 2), choices (1, l))``), or None.
        queries: shape (l, 2), the pairs asked. codes: shape (l,), their answers.
        exact_map: the exact posterior's MAP.

    Whatever the model raises, the answer counts: its MAP is left out and the reason kept (one line).
    """
    robot_map = {"exact_posterior_map": int(exact_map), "model": None, "model_map": None}
    if predict is None:
        return robot_map, None, None
    try:
        name, marginals, predicted = predict(queries[None, :, :], codes[None, :])
    except Exception as error:  # noqa: BLE001 - whatever the model does, the participant's answer counts
        return robot_map, None, str(error) if isinstance(error, ArtifactError) else one_line(error)
    return {**robot_map, "model": name, "model_map": int(predicted)}, marginals, None


def open_session(config, settings: dict, folder: Path, consent: str | None = None, **kwargs) -> QuerySession | PageRefusal:
    """A new session, or the saved one the URL names (``?session=<id>``); ``consent`` is the
    consent screen's text, whose SHA-256 a new session records. A visit it cannot serve is a
    :class:`PageRefusal` (the page shows its sentence, :func:`~prefstudy.session.page.session_widgets`):
    the URL's (``settings["refusal"]``), a session that is not there or cannot be read, or one
    this page cannot continue (its strategy, episode or number of queries)."""
    if settings.get("refusal") is not None:
        return settings["refusal"]
    resume = None
    if settings.get("session"):
        try:
            path = session_path(folder, settings["session"])
        except ArtifactError as error:
            return PageRefusal(LINK_NOT_VALID, f"page URL: key 'session': {str(error)[:200]}; give the id of a saved session")
        if not path.is_file():
            return PageRefusal(LINK_NOT_VALID, f"{path}: no such session; check the link's session id (the file's name)")
        try:
            resume = read_session(path)
        except ArtifactError as error:
            return PageRefusal(CANNOT_CONTINUE.format("its saved answers cannot be read"), str(error))
    try:
        return QuerySession(config, folder=folder, resume=resume, mode="experimenter" if settings.get("experimenter") else "participant",
                            consent_sha256=None if consent is None else hashlib.sha256(consent.encode()).hexdigest(), **kwargs)
    except PrefstudyError as error:
        return PageRefusal(CANNOT_CONTINUE.format("the page is not set up for it"), str(error))


def learned_selection(config, candidates: QueryPool) -> Callable[[float | None], np.ndarray]:
    """The learned posterior's answer probabilities for a ``learned_`` strategy, read (with numpy
    only) from stage 07's :data:`~prefstudy.evaluation.active.LEARNED_LIKELIHOOD` at the
    session's assumed beta."""
    from ..core.artifacts import stage_dir
    from ..data.users import beta_label
    from ..evaluation.active import LEARNED_LIKELIHOOD, load_learned_likelihood

    path = stage_dir(config.name, "07_active_queries") / LEARNED_LIKELIHOOD
    return lambda beta: load_learned_likelihood(path, candidates, beta_label(beta))
