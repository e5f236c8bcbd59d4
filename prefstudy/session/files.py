"""The session file of a query session with a person, and sessions as a dataset split.

A session is saved atomically to ``data/<config>/sessions/<session-id>.json`` after every
answer, so a closed or crashed page keeps every answer given; a session without all its
queries answered is marked incomplete. :func:`load_sessions` turns a folder of them into a
:class:`prefstudy.data.dataset.DatasetSplit`, so TPR, AOR and the posterior run on real answers
with the code that evaluates simulated ones.

File format (``"format": 1``)::

    {"format": 1, "session_id": "...", "config": "default", "config_sha256": "...",
     "package_version": "...", "assumed_beta": 10.0 | null, "strategy": "random",
     "episode": 0, "queries_total": 10, "started_at": "ISO 8601", "complete": false,
     "consented_at": "..." | null, "stated_preference": null | int, "stated_at": "..." | null,
     "reveal_answer": null | "yes" | "partly" | "no",
     "answers": [{"query": 1, "pair": [a, b], "left": a | b, "answer": "A" | "B" | "none",
                  "asked_at": "...", "answered_at": "...",
                  "shown": {"exact_posterior_map": p, "model": "..." | null, "model_map": p | null}}]}

The answers are in trajectory terms: ``pair`` is the test pool's pair (its first trajectory is
"A"), ``left`` the one shown on the left (A is on the left in half of a session's queries, in
an order seeded by the session id: counterbalanced, and the same when a session resumes), so an analysis never needs
the side. ``stated_preference`` is asked before the robot shows what it inferred.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.artifacts import atomic_write_text
from ..core.errors import ArtifactError
from ..data.users import NONE, A, B

SESSION_FORMAT = 1
ANSWER_CODES = {"A": A, "B": B, "none": NONE}
REVEAL_ANSWERS = ("yes", "partly", "no")  # "Is this how you would want it done?"


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


@dataclass
class Session:
    """One participant's session (mutable: it grows by one answer per query)."""

    session_id: str
    config: str
    config_sha256: str
    package_version: str
    assumed_beta: float | None
    strategy: str
    episode: int
    queries_total: int
    started_at: str
    answers: list[dict] = field(default_factory=list)
    complete: bool = False
    stated_preference: int | None = None
    consented_at: str | None = None
    stated_at: str | None = None
    reveal_answer: str | None = None

    def to_json(self) -> str:
        return json.dumps({"format": SESSION_FORMAT, **dataclasses.asdict(self)}, indent=1)


def new_session_id(rng: np.random.Generator) -> str:
    """A sortable, unique name: the UTC start time and 8 random hex digits."""
    return datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S") + f"-{int(rng.integers(0, 2**32)):08x}"


def session_path(folder: Path, session_id: str) -> Path:
    if not session_id or any(c not in "0123456789abcdefABCDEFT-" for c in session_id):
        raise ArtifactError(f"session id {session_id!r}: not a session id (digits, T, - and hex letters only)")
    return Path(folder) / f"{session_id}.json"


def save_session(folder: Path, session: Session) -> Path:
    """Write the session atomically; a failure is an :class:`ArtifactError` naming the file."""
    path = session_path(folder, session.session_id)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, session.to_json() + "\n")
    except OSError as error:
        raise ArtifactError(f"{path}: the session cannot be saved ({error.strerror or error}); "
                            "check that the folder exists and is writable") from None
    return path


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def read_session(path: Path) -> Session:
    """Read one session file and check each field's type and form.

    Raises:
        ArtifactError: naming the file and the key that is missing or wrong.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ArtifactError(f"{path}: not a readable session file ({type(error).__name__}); delete or restore it") from None
    if not isinstance(data, dict) or data.get("format") != SESSION_FORMAT:
        raise ArtifactError(f"{path}: key 'format': expected {SESSION_FORMAT}")
    names = {f.name for f in dataclasses.fields(Session)}
    missing = sorted(names - set(data) - {"answers", "complete", "stated_preference", "consented_at", "stated_at", "reveal_answer"})
    if missing:
        raise ArtifactError(f"{path}: missing key '{missing[0]}'")
    answers = data.get("answers", [])
    if not isinstance(answers, list):
        raise ArtifactError(f"{path}: key 'answers': expected a list of {{'pair': [a, b], 'answer': A, B or none}}")
    for k, answer in enumerate(answers):
        pair = answer.get("pair") if isinstance(answer, dict) else None
        if not isinstance(pair, list) or len(pair) != 2 or not all(_is_int(t) and t >= 0 for t in pair) \
                or answer.get("answer") not in ANSWER_CODES:
            raise ArtifactError(f"{path}: key 'answers[{k}]': needs 'pair' [a, b] of trajectory ids (integers >= 0) "
                                "and 'answer' A, B or none")
        if "left" in answer and answer["left"] not in pair:
            raise ArtifactError(f"{path}: key 'answers[{k}].left': {answer['left']!r} is not one of the pair {pair}")
    for key in ("episode", "queries_total"):
        if not _is_int(data[key]) or data[key] < (0 if key == "episode" else 1):
            raise ArtifactError(f"{path}: key '{key}': {data[key]!r} is not an integer >= {0 if key == 'episode' else 1}")
    beta = data["assumed_beta"]
    if beta is not None and (isinstance(beta, bool) or not isinstance(beta, (int, float)) or not beta > 0):
        raise ArtifactError(f"{path}: key 'assumed_beta': {beta!r} must be a number > 0 or null (noise-free)")
    stated = data.get("stated_preference")
    if stated is not None and (not _is_int(stated) or stated < 0):
        raise ArtifactError(f"{path}: key 'stated_preference': {stated!r} is not a preference id")
    if len(answers) > data["queries_total"]:
        raise ArtifactError(f"{path}: key 'answers': {len(answers)} answers for 'queries_total' {data['queries_total']}")
    if data.get("reveal_answer") not in (None, *REVEAL_ANSWERS):
        raise ArtifactError(f"{path}: key 'reveal_answer': {data['reveal_answer']!r} is not one of {', '.join(REVEAL_ANSWERS)} or null")
    return Session(**{k: v for k, v in data.items() if k in names})


def config_sha256(config) -> str:
    """The study a session belongs to: a hash of its whole config."""
    return hashlib.sha256(repr(config).encode()).hexdigest()


def session_problem(session: Session, path: Path, config, trajectories: int, preferences: int) -> str | None:
    """Why a well-formed session cannot be scored in this study, in one line naming the file
    and the field; None when it can."""
    if session.config_sha256 != config_sha256(config):
        return (f"{path}: key 'config_sha256': the session belongs to another study ({session.config}, "
                f"hash {session.config_sha256[:12]}…), not to this config")
    if session.episode >= config.episodes.count:
        return f"{path}: key 'episode': {session.episode} is not an episode of this study (0 to {config.episodes.count - 1})"
    for k, answer in enumerate(session.answers):
        if max(answer["pair"]) >= trajectories:
            return f"{path}: key 'answers[{k}].pair': {answer['pair']} names a trajectory the pool does not have (0 to {trajectories - 1})"
    if session.stated_preference is not None and session.stated_preference >= preferences:
        return f"{path}: key 'stated_preference': {session.stated_preference} is not a preference id (0 to {preferences - 1})"
    return None


@dataclass(frozen=True)
class SessionSet:
    """A folder of sessions.

    Attributes:
        split: the complete sessions as a dataset split: ``queries`` (S, L, 2), one example per
            session, the answers as ``choices_none`` (real answers take the noise-free slot),
            ``example_preference`` the stated preference or -1.
        sessions: every session read, complete or not.
        complete: the sessions of the split, in its order.
        incomplete: ids of the sessions that stopped before their last query.
        refused: one line per session file that was not read: the file and the field.
    """

    split: object
    sessions: tuple[Session, ...]
    complete: tuple[Session, ...]
    incomplete: tuple[str, ...]
    refused: tuple[str, ...] = ()


def load_sessions(folder: Path, queries: int, problem=lambda session, path: None) -> SessionSet:
    """Every ``*.json`` session of ``folder`` that reads and that ``problem`` (a session and
    its path -> one line or None) accepts; the complete ones with ``queries`` answers form the
    split. The others are listed in :attr:`SessionSet.refused`, never scored."""
    from ..data.dataset import DatasetSplit

    paths = sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []
    accepted, refused = [], []
    for path in paths:
        try:
            session = read_session(path)
        except ArtifactError as error:
            refused.append(str(error))
            continue
        why = problem(session, path)
        if why is None:
            accepted.append(session)
        else:
            refused.append(why)
    sessions = tuple(accepted)
    complete = [s for s in sessions if s.complete and len(s.answers) == queries]
    pairs = np.array([[a["pair"] for a in s.answers] for s in complete], dtype=np.int64).reshape(len(complete), queries, 2)
    choices = np.array([[ANSWER_CODES[a["answer"]] for a in s.answers] for s in complete], dtype=np.int8).reshape(len(complete), queries)
    stated = np.array([-1 if s.stated_preference is None else s.stated_preference for s in complete], dtype=np.int64)
    arrays = {"preferences": np.unique(stated[stated >= 0]), "queries": pairs, "example_sequence": np.arange(len(complete)),
              "example_preference": stated, "choices_none": choices}
    return SessionSet(DatasetSplit("sessions", arrays), sessions, tuple(complete),
                      tuple(s.session_id for s in sessions if not s.complete), tuple(refused))


def evaluate_sessions(config, dataset_folder: Path, folder: Path, draws: int = 1000):
    """TPR and AOR of the exact posterior's MAP (at each session's assumed beta) on the saved
    sessions with a stated preference, and the counts of sessions.

    Returns:
        (counts, rows): a dict of how many sessions there are, complete, incomplete and with a
        stated preference; evaluation rows as notebook 04's (None when no session can be scored).
    """
    from ..core.artifacts import load_npz
    from ..data.dataset import DatasetSplit, load_choice_model
    from ..data.posterior import exact_posterior, map_preference
    from ..data.targets import answer_codes
    from ..evaluation.scoring import TestContext, evaluate
    from ..planning.preferences import preference_space

    space = preference_space(config)
    costs = np.asarray(load_npz(Path(dataset_folder) / "costs.npz")["costs"])
    found = load_sessions(folder, config.dataset.queries,
                          lambda session, path: session_problem(session, path, config, costs.shape[0], space.size))
    split = found.split
    stated = np.asarray(split.example_preference) >= 0
    counts = {"sessions": len(found.sessions), "complete": len(split), "incomplete": len(found.incomplete),
              "with a stated preference": int(stated.sum()), "refused": len(found.refused)}
    for line in found.refused:  # skipped, and said
        print(f"refused: {line}")
    if not stated.any():
        return counts, None
    choice = load_choice_model(dataset_folder)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 10]))
    predicted = np.array([map_preference(exact_posterior(np.asarray(split.queries)[[k]], np.zeros(1, np.int64),
                                                         np.asarray(split.choices(None))[[k]], costs, s.assumed_beta, choice), rng)[0]
                          for k, s in enumerate(found.complete)])
    scored = DatasetSplit("sessions", {**split.arrays, "example_sequence": np.flatnonzero(stated),
                                       "example_preference": np.asarray(split.example_preference)[stated],
                                       "choices_none": np.asarray(split.choices(None))[stated]})
    context = TestContext(scored, costs, answer_codes(np.asarray(split.queries), costs, choice.tau),
                          np.zeros(space.size, bool), space, config, choice, np.zeros(0, np.int64))
    return counts, pd.DataFrame(evaluate(context, predicted[stated], None, "exact posterior (people)", config.seed, draws))


def export_sessions(config, out: Path | None = None) -> Path:
    """Every complete session of the study that passes the checks of :func:`session_problem`,
    one row per answer, to a CSV (default ``data/<config>/sessions.csv``), written atomically;
    refused sessions are listed on stderr."""
    import sys

    from ..core.artifacts import data_root, load_npz, stage_dir
    from ..planning.preferences import preference_space

    costs = np.asarray(load_npz(stage_dir(config.name, "03_simulated_users") / "costs.npz")["costs"])
    size = preference_space(config).size
    found = load_sessions(data_root() / config.name / "sessions", config.dataset.queries,
                          lambda session, path: session_problem(session, path, config, costs.shape[0], size))
    for line in found.refused:
        print(f"refused: {line}", file=sys.stderr)
    rows = [{"session": s.session_id, "query": a["query"], "A": a["pair"][0], "B": a["pair"][1], "left": a.get("left"),
             "answer": a["answer"], "asked_at": a["asked_at"], "answered_at": a["answered_at"],
             "stated_preference": s.stated_preference, "reveal_answer": s.reveal_answer, "assumed_beta": s.assumed_beta,
             "strategy": s.strategy, "episode": s.episode} for s in found.complete for a in s.answers]
    out = Path(out) if out is not None else data_root() / config.name / "sessions.csv"
    columns = ["session", "query", "A", "B", "left", "answer", "asked_at", "answered_at", "stated_preference",
               "reveal_answer", "assumed_beta", "strategy", "episode"]
    atomic_write_text(out, pd.DataFrame(rows, columns=columns).to_csv(index=False))
    return out
