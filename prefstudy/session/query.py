"""The logic of a query session with a person: which pair next, on which side, the posterior,
saving after every answer. It never draws (:mod:`prefstudy.session.page` does).

The URL's query string selects, it never names a file: ``?session=<id>`` resumes a saved
session (its answers are kept; the next query is the first unanswered one), no ``session``
starts a new one, ``?config=X`` reads another run's artifacts (``X`` the name of a config of
this repository, ``configs/X.yaml``, which may also be written so; its stages 02, 03 and 05
must have run), ``?experimenter=1`` shows the experimenter's panel and marks a new session
``mode: experimenter`` (excluded from scoring and export). A visit the page cannot serve (a
link that selects nothing here, a session that cannot be read or continued) is a
:class:`PageRefusal`: one sentence for the visitor, one line for the experimenter's terminal.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs

import numpy as np

from ..core.artifacts import PROJECT_ROOT
from ..core.errors import ArtifactError, PrefstudyError
from ..data.posterior import entropy, posterior_from_log, sequence_log_posterior, session_map
from ..data.users import ChoiceModel
from ..evaluation.active import LEARNED_PREFIX, SESSION_STRATEGIES, QueryPool, best_available, scores
from .files import (
    ANSWER_CODES,
    Session,
    SessionElsewhere,
    new_session_id,
    now,
    read_session,
    save_session,
    session_path,
)
from .model_process import one_line
from .study import study_sha256

SIDES = ("left", "right", "none")  # what a participant clicks: "I prefer A" (left), "I prefer B" (right), "No preference"


LINK_NOT_VALID = "This link is not valid: please ask the experimenter for a new one."
CANNOT_CONTINUE = "This session cannot continue: {}. Please tell the experimenter."


@dataclass(frozen=True)
class PageRefusal:
    """A visit the page does not serve.

    Attributes:
        visitor: the one sentence the visitor reads (no path, no id, no traceback).
        terminal: the one line for the experimenter's terminal: the URL's key or the file, and the fix.
    """

    visitor: str
    terminal: str


def config_names(root: Path = PROJECT_ROOT) -> tuple[str, ...]:
    """The studies a URL may select with ``?config=``: the names of ``configs/*.yaml`` under ``root``."""
    return tuple(sorted(path.stem for path in (Path(root) / "configs").glob("*.yaml")))


def url_config(value: str, default: str, root: Path = PROJECT_ROOT) -> str | None:
    """The config file that a URL's ``?config=`` value selects, or None when it selects none.

    Args:
        value: a config's name (``smoke``), or ``configs/<name>.yaml``; nothing else.
        default: the notebook's own config (relative to ``root``), returned as it is when
            ``value`` selects that file (its page material is read ahead under that key).
        root: the project's root, whose ``configs/`` holds the configs.
    """
    name = value.removeprefix("configs/").removesuffix(".yaml")
    if name not in config_names(root) or value not in (name, f"configs/{name}.yaml"):
        return None
    path = Path(root) / "configs" / f"{name}.yaml"
    return default if (Path(root) / default).resolve() == path.resolve() else str(path)


def url_selection(query: dict[str, list[str]], config: str) -> tuple[str, PageRefusal | None]:
    """The config file that the URL's parsed ``query`` selects (``config``, the notebook's own,
    when it names none), and why the URL selects nothing this page serves, or None."""
    chosen = config
    if "config" in query:
        value = query["config"][0]
        chosen = url_config(value, config)
        if chosen is None:
            examples = ", ".join(n for n in ("default", "smoke") if n in config_names()) or "default"
            return config, PageRefusal(LINK_NOT_VALID, f"page URL: key 'config': {value[:80]!r} is not a config name; give a "
                                                       f"name of configs/ (e.g. {examples}), or leave config out for the page's own")
    if query.get("session", [""])[0]:  # ?session= with no id starts a new session, as no key does
        try:
            session_path(Path("."), query["session"][0])
        except ArtifactError as error:
            return chosen, PageRefusal(LINK_NOT_VALID, f"page URL: key 'session': {str(error)[:200]}; give the id of a saved session")
    if chosen != config:  # another study than the notebook's: it must have run here
        from .material import page_inputs

        try:
            page_inputs(chosen)
        except PrefstudyError as error:
            return chosen, PageRefusal(LINK_NOT_VALID, f"page URL: key 'config': {error}")
    return chosen, None


def page_settings(config: str, session: str) -> dict:
    """The notebook's parameters, overridden by the served page's URL query string (Voilà puts
    it in the kernel's ``QUERY_STRING``): ``config`` (the study's config file), ``session``,
    ``experimenter``, and ``refusal``: None, or the :class:`PageRefusal` of a URL that selects
    nothing the page serves (a config that is not a name of ``configs/`` or has not run, a
    session id that is not one), with ``config`` then the notebook's own and no session.

    In a kernel Voilà pre-started (``--preheat_kernel``, ``make session``'s pool), this is where it
    waits for its visitor: everything before (the interpreter, the imports, notebook 09's
    :func:`~prefstudy.session.material.page_material`) is done ahead."""
    try:
        from voila.utils import wait_for_request
    except ImportError:  # outside Voilà's environment (a test, a terminal)
        pass
    else:
        wait_for_request()  # returns at once unless the kernel was pre-started
    query = parse_qs(os.environ.get("QUERY_STRING", ""), keep_blank_values=True)
    chosen, refusal = url_selection(query, config)
    return {"config": chosen if refusal is None else config, "session": "" if refusal else query.get("session", [session])[0],
            "experimenter": query.get("experimenter", [""])[0] in ("1", "true", "yes"), "refusal": refusal}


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


class QuerySession:
    """One participant's session over the test split's pairs of one episode.

    Args:
        candidates: the test split's pairs (:func:`prefstudy.evaluation.active.test_query_pool`).
        choice: the choice model whose likelihood the posterior uses, at ``assumed_beta``.
        predict: optionally ``f(queries (1, l, 2), choices (1, l)) -> (name, marginals, preference id)``,
            a learned model's prediction shown beside the exact posterior (:func:`~prefstudy.session.model_process.model_predictor`).
        learned: ``f(assumed beta) -> (Q, |P|, 3)``, the learned posterior's answer probabilities
            of every candidate (:func:`learned_selection`): needed by a ``learned_`` strategy,
            which chooses the next query on the learned posterior; called only for one.
        resume: a saved session to continue, or None for a new one.
        mode: ``participant`` or ``experimenter``, recorded in a new session.
        consent_sha256: SHA-256 of the consent text shown, recorded in a new session.
    """

    def __init__(self, config, candidates: QueryPool, choice: ChoiceModel, assumed_beta: float | None, strategy: str,
                 episode: int, queries: int, folder: Path, rng: np.random.Generator, predict=None,
                 resume: Session | None = None, mode: str = "participant", consent_sha256: str | None = None,
                 learned: Callable[[float | None], np.ndarray] | None = None) -> None:
        from .. import __version__

        self.folder, self.rng, self.predict = Path(folder), rng, predict
        where = session_path(self.folder, resume.session_id) if resume is not None else None
        strategy = strategy if resume is None else resume.strategy  # a resumed session keeps its own settings
        if strategy not in SESSION_STRATEGIES:
            raise PrefstudyError(f"{where or 'notebook 09'}: key 'strategy': {strategy!r}; use one of {', '.join(SESSION_STRATEGIES)}")
        if strategy.startswith(LEARNED_PREFIX) and learned is None:
            raise PrefstudyError(f"{where or 'notebook 09'}: key 'strategy': {strategy!r} needs the learned posterior, "
                                 "and this study has none (notebook 07's learned_likelihood.npz)")
        self.strategy = strategy
        self.assumed_beta = assumed_beta if resume is None else resume.assumed_beta
        episode = episode if resume is None else resume.episode
        self.pair_ids = np.flatnonzero(candidates.episode == episode)
        if not len(self.pair_ids):
            raise PrefstudyError(f"{where or 'notebook 09'}: key 'episode': {episode} has no test pairs in this study")
        total = queries if resume is None else resume.queries_total
        if len(self.pair_ids) < total:  # a pair is never asked twice
            raise PrefstudyError(f"{where or 'notebook 09'}: key 'queries_total': episode {episode} has "
                                 f"{len(self.pair_ids)} test pairs, fewer than {total} queries")
        self.pairs = candidates.pairs[self.pair_ids]
        self.likelihood = candidates.likelihood(choice, self.assumed_beta)[self.pair_ids]  # (C, |P|, 3)
        # what chooses the next query: the exact posterior's likelihood, or the learned one's
        self.selection = learned(self.assumed_beta)[self.pair_ids] if strategy.startswith(LEARNED_PREFIX) else self.likelihood
        self.selection_entropy = entropy(self.selection)  # (C, |P|), for information gain
        self.session = resume or Session(new_session_id(rng), config.name, study_sha256(config), __version__,
                                         assumed_beta, strategy, int(episode), queries, now(), mode=mode,
                                         page_version=page_version(), consent_sha256=consent_sha256)
        self.asked: list[int] = [self._index_of(k, answer["pair"]) for k, answer in enumerate(self.session.answers)]
        self.error: str | None = None
        self.elsewhere = False  # another window saved this session since this one read it
        self.model_marginals: list[np.ndarray] | None = None
        self.model_error: str | None = None  # the model's last failure: its MAP is not recorded, the answer is
        self.current = None if self.done else self._next()
        self.asked_at: str | None = None

    @property
    def done(self) -> bool:
        return len(self.session.answers) >= self.session.queries_total

    @property
    def log_posterior(self) -> np.ndarray:
        """Shape (|P|,): log P(V | answers) + const at the assumed beta, as stage 06 recomputes it."""
        return sequence_log_posterior(self.likelihood[self.asked], self.choices())

    @property
    def posterior(self) -> np.ndarray:
        """Shape (|P|,): the exact posterior (uniform prior) at the assumed beta."""
        return posterior_from_log(self.log_posterior)

    def map_preference(self) -> int:
        """The robot's guess (:func:`prefstudy.data.posterior.session_map`: the rule stage 06 scores)."""
        return session_map(self.log_posterior, self.session.session_id)

    def current_pair(self) -> tuple[int, int]:
        """The current query's pair (A, B) as the test pool holds it."""
        a, b = self.pairs[self.current]
        return int(a), int(b)

    def left_is_a(self, query: int) -> bool:
        """Whether query ``query`` (1-based) shows A on the left. Within a session, A is on the left
        in half of the queries (one more when their number is odd), in an order shuffled by a
        generator seeded from the session id: counterbalanced within and across participants,
        and the same when a session resumes."""
        total = self.session.queries_total
        seed = int.from_bytes(hashlib.sha256(self.session.session_id.encode()).digest()[:8], "big")
        order = np.random.default_rng(seed).permutation(np.arange(total) < (total + 1) // 2)
        return bool(order[query - 1])

    def current_sides(self) -> tuple[int, int]:
        """(left, right): the trajectories shown on each side for the current query."""
        a, b = self.current_pair()
        return (a, b) if self.left_is_a(len(self.session.answers) + 1) else (b, a)

    def mark_shown(self) -> None:
        """The current question is on the participant's screen now: its ``asked_at``."""
        self.asked_at = now()

    def answer_side(self, query: int, side: str) -> bool:
        """Record a click ("left", "right" or "none") on query ``query`` in trajectory terms (see
        :meth:`answer`)."""
        if side == "none":
            return self.answer(query, "none")
        left_is_a = self.left_is_a(query)
        return self.answer(query, "A" if (side == "left") == left_is_a else "B")

    def _index_of(self, k: int, pair) -> int:
        hits = np.flatnonzero((self.pairs[:, 0] == pair[0]) & (self.pairs[:, 1] == pair[1]))
        if not len(hits):
            raise ArtifactError(f"{session_path(self.folder, self.session.session_id)}: key 'answers[{k}].pair': {pair} "
                                f"is not a test pair of episode {self.session.episode}")
        return int(hits[0])

    def _next(self) -> int:
        available = np.ones(len(self.pairs), bool)
        available[self.asked] = False
        if self.strategy == "random":
            score = self.rng.random(len(self.pairs))
        else:
            post = posterior_from_log(sequence_log_posterior(self.selection[self.asked], self.choices()))
            score = scores(self.strategy.removeprefix(LEARNED_PREFIX), post[None, :], self.selection, self.selection_entropy)[0]
        return best_available(score, available)

    def answer(self, query: int, answer: str) -> bool:
        """Record ``answer`` to query number ``query`` (1-based) and save; False, recording
        nothing, when that query was already answered (a double click), the session is over, or
        it continues in another window. A failed save keeps the answer in memory and sets
        :attr:`error`."""
        if self.done or self.elsewhere or query != len(self.session.answers) + 1:
            return False
        a, b = self.current_pair()
        self.asked.append(self.current)
        self.session.answers.append({"query": query, "pair": [a, b], "left": a if self.left_is_a(query) else b, "answer": answer,
                                     "asked_at": self.asked_at or now(), "answered_at": now()})
        robot_map = {"exact_posterior_map": self.map_preference(), "model": None, "model_map": None}
        if self.predict is not None:
            try:
                name, self.model_marginals, predicted = self.predict(self.pairs[self.asked][None, :, :], self.choices()[None, :])
                robot_map.update(model=name, model_map=int(predicted))
                self.model_error = None
            except Exception as error:  # noqa: BLE001 - whatever the model does, the participant's answer counts
                self.model_marginals = None
                self.model_error = str(error) if isinstance(error, ArtifactError) else one_line(error)
        self.session.answers[-1]["robot_map"] = robot_map
        self.session.complete = self.done
        if not self.save():
            self.asked.pop()
            self.session.answers.pop()
            self.session.complete = False
            return False
        if not self.done:
            self.current = self._next()
            self.asked_at = None
        return True

    def choices(self) -> np.ndarray:
        return np.array([ANSWER_CODES[a["answer"]] for a in self.session.answers], dtype=np.int64)

    def save(self) -> bool:
        """Save; False when another window has taken the session over (nothing written, and
        :attr:`elsewhere` set). A failed write keeps everything in memory and sets :attr:`error`."""
        try:
            save_session(self.folder, self.session)
            self.error = None
        except SessionElsewhere:
            self.elsewhere = True
            return False
        except ArtifactError as error:
            self.error = str(error)
        return True

    def state(self, preference: int) -> None:
        """Record the participant's own preference (asked before the reveal) and save."""
        self.session.stated_preference = int(preference)
        self.session.stated_at = now()
        if not self.save():
            self.session.stated_preference = self.session.stated_at = None

    def reveal(self) -> int:
        """The guess the page reveals now, recorded (once) with its time; returns it."""
        if self.session.revealed_preference is None:
            self.session.revealed_preference, self.session.revealed_at = self.map_preference(), now()
            if not self.save():
                self.session.revealed_preference = self.session.revealed_at = None
        return self.session.revealed_preference if self.session.revealed_preference is not None else self.map_preference()

    def consent(self) -> None:
        self.session.consented_at = now()
        if not self.save():
            self.session.consented_at = None

    def finish(self, answer: str | None) -> None:
        """The end screen's Finish: the optional answer to "Is this how you would want it done?",
        and the session is closed (no page writes it again)."""
        self.session.reveal_answer, self.session.finished_at = answer, now()
        if not self.save():
            self.session.reveal_answer = self.session.finished_at = None

    @property
    def step(self) -> str:
        """Where the session stands: ``consent``, ``queries``, ``state`` (its own preference),
        ``reveal``, ``finished``."""
        if self.session.finished_at is not None:
            return "finished"
        if self.session.consented_at is None and not self.session.answers:
            return "consent"
        if not self.done:
            return "queries"
        return "state" if self.session.stated_preference is None else "reveal"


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
