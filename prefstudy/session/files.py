"""The session file of a query session with a person: its format, its checks, and one writer.

A session is saved atomically to ``data/<config>/sessions/<session-id>.json`` after every
answer, so a closed or crashed page keeps every answer given. :mod:`prefstudy.session.study`
reads a folder of them as a study's data.

File format (``"format": 2``; format 1 files still read, see :func:`read_session`)::

    {"format": 2, "session_id": "...", "revision": 7, "mode": "participant" | "experimenter",
     "config": "default", "config_sha256": "...", "package_version": "...",
     "page_version": "...", "consent_sha256": "...",
     "assumed_beta": 10.0 | null, "strategy": "information_gain", "episode": 0,
     "queries_total": 10, "started_at": "ISO 8601", "consented_at": "..." | null,
     "complete": false, "stated_preference": null | int, "stated_at": "..." | null,
     "revealed_preference": null | int, "revealed_at": "..." | null,
     "revealed_probability": null | float, "revealed_doubtful": null | bool,
     "revealed_alternatives": null | [[p, probability], ...],
     "reveal_answer": null | "yes" | "partly" | "no", "finished_at": "..." | null,
     "answers": [{"query": 1, "pair": [a, b], "left": a | b, "answer": "A" | "B" | "none",
                  "asked_at": "...", "shown_at": "..." | null, "clicked_at": "..." | null,
                  "answered_at": "...",
                  "robot_map": {"exact_posterior_map": p, "model": "..." | null, "model_map": p | null}}]}

Every time is ISO 8601 in UTC to the millisecond, as :func:`now` writes it
(``2026-12-13T09:02:17.123+00:00``), whichever clock it comes from.

- The answers are in trajectory terms: ``pair`` is the test pool's pair (its first trajectory
  is "A"), ``left`` the one shown on the left, so an analysis never needs the side.
- The times of an answer come from two clocks. The kernel's: ``asked_at``, when the kernel
  built the question (before the browser has it: on a busy server seconds before it is on
  screen), and ``answered_at``, when the kernel saved the answer. The participant's browser's:
  ``shown_at``, when both storyboards of the question had been drawn on the participant's
  screen, and ``clicked_at``, when the answer button was clicked
  (:mod:`prefstudy.session.browser_clock`). The decision time is ``clicked_at − shown_at``, one
  clock; either is null when the browser did not report it (the answer is saved all the same).
  Files written before the browser reported have neither key (read as null).
- ``robot_map`` is what the robot would guess after that answer (never shown to the
  participant); ``revealed_preference`` is the guess the page revealed at the end, by
  :func:`prefstudy.data.posterior.session_map`, the rule stage 06 scores, with its posterior
  probability ``revealed_probability``; ``revealed_doubtful`` is true when that probability
  was below :data:`prefstudy.session.guess.DOUBT_BELOW` and the reveal said "I could not tell your
  preference from your answers", listing ``revealed_alternatives`` (the most probable
  preferences, the MAP first). Files of older pages have none of the three (read as null).
- ``complete`` is true once every query is answered; ``stated_preference`` is asked before
  the reveal; ``finished_at`` is set by the end screen's Finish, after which no page writes the
  file again.
- ``revision`` counts the saves. A page saves only over the revision it read or wrote last:
  a second window on the same session, once the other has saved, is refused
  (:class:`SessionElsewhere`), so one session has one writer.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import math
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..core.artifacts import atomic_write_text
from ..core.errors import ArtifactError
from ..data.users import NONE, A, B
from ..evaluation.active import SESSION_STRATEGIES

SESSION_FORMAT = 2
ANSWER_CODES = {"A": A, "B": B, "none": NONE}
REVEAL_ANSWERS = ("yes", "partly", "no")  # "Is this how you would want it done?"
MODES = ("participant", "experimenter")


def now() -> str:
    """The kernel's time now, in the file's one style (ISO 8601, UTC, milliseconds)."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def browser_time(epoch_ms: float) -> str:
    """A time the participant's browser reported (``Date.now()``: ms since the epoch, its own
    clock) in the file's one style, as :func:`now` writes."""
    return datetime.fromtimestamp(float(epoch_ms) / 1000, timezone.utc).isoformat(timespec="milliseconds")


def _is_time(value) -> bool:
    try:
        return isinstance(value, str) and datetime.fromisoformat(value).tzinfo is not None
    except ValueError:
        return False


class SessionElsewhere(ArtifactError):
    """The session file moved on since this window read it (another window saved), or the
    session is finished: this window must not write it."""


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
    revision: int = 0
    mode: str = "participant"
    page_version: str | None = None
    consent_sha256: str | None = None
    revealed_preference: int | None = None
    revealed_at: str | None = None
    finished_at: str | None = None
    revealed_probability: float | None = None
    revealed_doubtful: bool | None = None
    revealed_alternatives: list | None = None

    def to_json(self) -> str:
        return json.dumps({"format": SESSION_FORMAT, **dataclasses.asdict(self)}, indent=1)


OPTIONAL_KEYS = frozenset(f.name for f in dataclasses.fields(Session) if f.default is not dataclasses.MISSING
                          or f.default_factory is not dataclasses.MISSING)


def new_session_id(rng: np.random.Generator) -> str:
    """A sortable, unique name: the UTC start time and 8 random hex digits."""
    return datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S") + f"-{int(rng.integers(0, 2**32)):08x}"


def session_path(folder: Path, session_id: str) -> Path:
    if not session_id or any(c not in "0123456789abcdefABCDEFT-" for c in session_id):
        raise ArtifactError(f"session id {session_id!r}: not a session id (digits, T, - and hex letters only)")
    return Path(folder) / f"{session_id}.json"


@contextmanager
def _folder_lock(folder: Path):
    """An exclusive lock on the sessions folder (``flock`` on the folder itself, so no lock file
    enters the folder): a save's check of the revision and its write are one step."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _on_disk(path: Path) -> tuple[int, str | None]:
    """(revision, finished_at) of the saved file; (0, None) when there is none."""
    if not path.is_file():
        return 0, None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        raise ArtifactError(f"{path}: not a readable session file; this window does not write over it") from None
    return int(data.get("revision", 0)), data.get("finished_at")


def save_session(folder: Path, session: Session) -> Path:
    """Write the session atomically over the revision it was read at, and count the save.

    Raises:
        SessionElsewhere: when the file is at another revision than ``session.revision`` (another
            window saved it since) or is finished; nothing is written.
        ArtifactError: when the folder cannot be written, naming the file.
    """
    path = session_path(folder, session.session_id)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with _folder_lock(path.parent):
            revision, finished = _on_disk(path)
            if finished is not None:
                raise SessionElsewhere(f"{path}: key 'finished_at': the session was finished at {finished}; it is not written again")
            if revision != session.revision:
                raise SessionElsewhere(f"{path}: key 'revision': the file is at revision {revision}, this window read "
                                       f"{session.revision}; the session continues in another window")
            session.revision += 1
            try:
                atomic_write_text(path, session.to_json() + "\n")
            except BaseException:
                session.revision -= 1
                raise
    except OSError as error:
        raise ArtifactError(f"{path}: the session cannot be saved ({error.strerror or error}); "
                            "check that the folder exists and is writable") from None
    return path


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _upgrade(data: dict) -> dict:
    """A format 1 file as format 2: ``shown`` was what ``robot_map`` now names."""
    answers = data.get("answers", [])
    if isinstance(answers, list):
        answers = [{("robot_map" if k == "shown" else k): v for k, v in a.items()} if isinstance(a, dict) else a for a in answers]
    return {**data, "format": SESSION_FORMAT, "answers": answers}


def session_from_bytes(path: Path, content: bytes) -> Session:
    """Parse and check one session file's bytes (see :func:`read_session`)."""
    try:
        data = json.loads(content)
    except ValueError as error:
        raise ArtifactError(f"{path}: not a readable session file ({type(error).__name__}); delete or restore it") from None
    if not isinstance(data, dict) or data.get("format") not in (1, SESSION_FORMAT):
        raise ArtifactError(f"{path}: key 'format': expected {SESSION_FORMAT} (or 1, read as {SESSION_FORMAT})")
    data = _upgrade(data)
    names = {f.name for f in dataclasses.fields(Session)}
    missing = sorted(names - set(data) - OPTIONAL_KEYS)
    if missing:
        raise ArtifactError(f"{path}: missing key '{missing[0]}'")
    problem = _field_problem(data) or _answers_problem(data)
    if problem:
        raise ArtifactError(f"{path}: {problem}")
    if data["session_id"] != Path(path).stem:
        raise ArtifactError(f"{path}: key 'session_id': {data['session_id']!r} is not the file's name; "
                            "a session file is named by its id")
    return Session(**{k: v for k, v in data.items() if k in names})


def read_session(path: Path) -> Session:
    """Read one session file and check every field's type and form, and what the page would
    have written: answers numbered 1, 2, ..., no pair twice, ``complete`` exactly when every
    query is answered, a finite positive ``assumed_beta``.

    Raises:
        ArtifactError: naming the file and the key that is missing or wrong.
    """
    path = Path(path)
    try:
        content = path.read_bytes()
    except OSError as error:
        raise ArtifactError(f"{path}: not a readable session file ({error.strerror or error}); delete or restore it") from None
    return session_from_bytes(path, content)


def _field_problem(data: dict) -> str | None:
    for key in ("episode", "queries_total", "revision"):
        value = data.get(key, 0)
        low = 1 if key == "queries_total" else 0
        if not _is_int(value) or value < low:
            return f"key '{key}': {value!r} is not an integer >= {low}"
    beta = data["assumed_beta"]
    if beta is not None and (isinstance(beta, bool) or not isinstance(beta, (int, float)) or not math.isfinite(beta) or beta <= 0):
        return f"key 'assumed_beta': {beta!r} must be a finite number > 0 or null (noise-free)"
    if data["strategy"] not in SESSION_STRATEGIES:
        return f"key 'strategy': {data['strategy']!r} is not one of {', '.join(SESSION_STRATEGIES)}"
    if data.get("mode", "participant") not in MODES:
        return f"key 'mode': {data['mode']!r} is not one of {', '.join(MODES)}"
    if not isinstance(data.get("complete", False), bool):
        return f"key 'complete': {data['complete']!r} is not true or false"
    for key in ("stated_preference", "revealed_preference"):
        value = data.get(key)
        if value is not None and (not _is_int(value) or value < 0):
            return f"key '{key}': {value!r} is not a preference id"
    probability = data.get("revealed_probability")
    if probability is not None and (isinstance(probability, bool) or not isinstance(probability, (int, float))
                                    or not 0 <= probability <= 1):
        return f"key 'revealed_probability': {probability!r} is not a probability in [0, 1] or null"
    if data.get("revealed_doubtful") not in (None, True, False):
        return f"key 'revealed_doubtful': {data['revealed_doubtful']!r} is not true, false or null"
    alternatives = data.get("revealed_alternatives")
    if alternatives is not None and not (isinstance(alternatives, list) and all(
            isinstance(a, list) and len(a) == 2 and _is_int(a[0]) and a[0] >= 0 and isinstance(a[1], (int, float)) for a in alternatives)):
        return "key 'revealed_alternatives': expected a list of [preference id, probability] or null"
    if data.get("reveal_answer") not in (None, *REVEAL_ANSWERS):
        return f"key 'reveal_answer': {data['reveal_answer']!r} is not one of {', '.join(REVEAL_ANSWERS)} or null"
    return None


def _answers_problem(data: dict) -> str | None:
    answers = data.get("answers", [])
    if not isinstance(answers, list):
        return "key 'answers': expected a list of {'pair': [a, b], 'answer': A, B or none}"
    seen = set()
    for k, answer in enumerate(answers):
        pair = answer.get("pair") if isinstance(answer, dict) else None
        if not isinstance(pair, list) or len(pair) != 2 or not all(_is_int(t) and t >= 0 for t in pair) \
                or answer.get("answer") not in ANSWER_CODES:
            return f"key 'answers[{k}]': needs 'pair' [a, b] of trajectory ids (integers >= 0) and 'answer' A, B or none"
        if "left" in answer and answer["left"] not in pair:
            return f"key 'answers[{k}].left': {answer['left']!r} is not one of the pair {pair}"
        for key in ("shown_at", "clicked_at"):
            if answer.get(key) is not None and not _is_time(answer[key]):
                return f"key 'answers[{k}].{key}': {answer[key]!r} is not an ISO 8601 time with its zone, nor null"
        if "query" in answer and answer["query"] != k + 1:
            return f"key 'answers[{k}].query': {answer['query']!r}, but it is answer {k + 1}"
        if tuple(sorted(pair)) in seen:
            return f"key 'answers[{k}].pair': {pair} was asked before; the page never asks a pair twice"
        seen.add(tuple(sorted(pair)))
    total = data["queries_total"]
    if len(answers) > total:
        return f"key 'answers': {len(answers)} answers for 'queries_total' {total}"
    if data.get("complete", False) != (len(answers) == total):
        return (f"key 'complete': {data.get('complete', False)} with {len(answers)} of {total} answers; "
                "the page marks a session complete exactly when every query is answered")
    return None
