"""The study's sessions as an analyst reads them: one CSV row per answer, every column named in
:data:`COLUMNS` (its meaning, unit and source; docs/study_with_people.md prints the same
dictionary), and every session left out named with its reason, on the terminal and in a
companion CSV beside the export (:data:`SKIPPED_COLUMNS`).

The session file stores each answer in trajectory terms (``answer`` "A" is the test pair's first
trajectory, whichever side it was shown on); the export adds what the participant saw: the
``button`` pressed ("A" is the left button, "I prefer A") and the ``preferred`` trajectory.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import pandas as pd

from ..core.artifacts import atomic_write_text
from ..core.errors import ArtifactError
from .files import Session


@dataclass(frozen=True)
class Column:
    """One column of the export: its name, what it means, its unit, and where it comes from."""

    name: str
    meaning: str
    unit: str
    source: str


_FILE = "session file"
COLUMNS: tuple[Column, ...] = (
    Column("session", "the session's id (its file is `<session>.json`)", "text", f"{_FILE}: `session_id`"),
    Column("mode", "`participant`, or `experimenter` for a page opened with `?experimenter=1`", "text", f"{_FILE}: `mode`"),
    Column("complete", "every query answered and the participant's own preference stated (a scored session)", "true/false",
           f"{_FILE}: `complete` and `stated_preference`"),
    Column("query", "the question's number in the session, from 1", "count", f"{_FILE}: `answers[].query`"),
    Column("A", "the test pair's first trajectory", "trajectory id", f"{_FILE}: `answers[].pair[0]`"),
    Column("B", "the test pair's second trajectory", "trajectory id", f"{_FILE}: `answers[].pair[1]`"),
    Column("left", "the trajectory shown on the left, under the title \"A\"", "trajectory id",
           f"{_FILE}: `answers[].left` (empty in files written before it was recorded)"),
    Column("right", "the trajectory shown on the right, under the title \"B\"", "trajectory id", "the pair without `left`"),
    Column("button", "the button pressed, as the participant saw it: `A` (\"I prefer A\", the left plan), `B` (the right "
           "plan) or `none` (\"No preference\")", "A / B / none", "`answer` and `left`"),
    Column("answer", "the answer in trajectory terms: `A` prefers the pair's first trajectory, `B` its second, whichever "
           "side each was shown on; differs from `button` when B was shown on the left", "A / B / none",
           f"{_FILE}: `answers[].answer`"),
    Column("preferred", "the trajectory preferred (empty for `none`)", "trajectory id", "`answer` and the pair"),
    Column("shown_at", "when the question's storyboards were rendered in the participant's browser", "ISO 8601 UTC, browser clock",
           f"{_FILE}: `answers[].shown_at` (empty in older files)"),
    Column("clicked_at", "when the participant pressed the button, in the browser", "ISO 8601 UTC, browser clock",
           f"{_FILE}: `answers[].clicked_at` (empty in older files)"),
    Column("decision_s", "decision time: `clicked_at` − `shown_at`, both from the browser's clock", "seconds",
           "computed; empty when either is missing"),
    Column("asked_at", "when the page's kernel built the question (before the browser shows it: not a decision-time start)",
           "ISO 8601 UTC, server clock", f"{_FILE}: `answers[].asked_at`"),
    Column("answered_at", "when the kernel recorded the answer", "ISO 8601 UTC, server clock", f"{_FILE}: `answers[].answered_at`"),
    Column("robot_map", "the robot's guess after this answer (never shown): the exact posterior's MAP at `assumed_beta`",
           "preference id", f"{_FILE}: `answers[].robot_map.exact_posterior_map`"),
    Column("robot_model", "the learned model beside it (empty: none ran)", "text", f"{_FILE}: `answers[].robot_map.model`"),
    Column("robot_model_map", "the learned model's guess after this answer", "preference id",
           f"{_FILE}: `answers[].robot_map.model_map`"),
    Column("stated_preference", "the participant's own preference, asked before the reveal", "preference id",
           f"{_FILE}: `stated_preference`"),
    Column("revealed_preference", "the guess the page revealed (the rule stage 06 scores)", "preference id",
           f"{_FILE}: `revealed_preference`"),
    Column("reveal_answer", "the answer to \"Is this how you would want it done?\" (optional)", "yes / partly / no",
           f"{_FILE}: `reveal_answer`"),
    Column("started_at", "when the session was opened", "ISO 8601 UTC, server clock", f"{_FILE}: `started_at`"),
    Column("consented_at", "when the participant agreed on the consent screen", "ISO 8601 UTC, server clock",
           f"{_FILE}: `consented_at`"),
    Column("stated_at", "when the own preference was saved", "ISO 8601 UTC, server clock", f"{_FILE}: `stated_at`"),
    Column("revealed_at", "when the reveal was shown", "ISO 8601 UTC, server clock", f"{_FILE}: `revealed_at`"),
    Column("finished_at", "when the participant pressed Finish", "ISO 8601 UTC, server clock", f"{_FILE}: `finished_at`"),
    Column("assumed_beta", "the β the page's posterior assumed (empty: noise-free)", "1/cost", f"{_FILE}: `assumed_beta`"),
    Column("strategy", "what chose each query", "text", f"{_FILE}: `strategy`"),
    Column("episode", "the kitchen episode the plans are of", "episode id", f"{_FILE}: `episode`"),
    Column("page_version", "the package's version and a hash of the page's code", "text", f"{_FILE}: `page_version`"),
    Column("consent_sha256", "SHA-256 of the consent text the participant agreed to", "hex", f"{_FILE}: `consent_sha256`"),
    Column("config", "the study's config name", "text", f"{_FILE}: `config`"),
    Column("study_sha256", "the study's identity (what defines its data)", "hex", f"{_FILE}: `config_sha256`"),
)
EXPORT_COLUMNS = [c.name for c in COLUMNS]
SKIPPED_COLUMNS = ["file", "session", "reason", "detail"]  # the companion CSV: one row per session left out


def parse_time(value) -> datetime | None:
    """A time of the session file as a datetime: an ISO 8601 string (``Date.toISOString()``, the
    kernel's UTC stamps) or Unix epoch milliseconds (``Date.now()``); None for null.

    Raises:
        ValueError: for anything else (the caller names the key).
    """
    if value is None:
        return None
    if isinstance(value, bool):
        raise ValueError(value)
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            raise ValueError(value)
        return datetime.fromtimestamp(value / 1000.0).astimezone()
    moment = datetime.fromisoformat(str(value).replace("Z", "+00:00"))
    if moment.tzinfo is None:  # a time without its zone cannot be compared with another clock's
        raise ValueError(value)
    return moment


def browser_times(answer: dict, where: str, notes: list[str]) -> tuple[str | None, str | None, float | None]:
    """(``shown_at``, ``clicked_at``, ``clicked_at`` − ``shown_at`` in seconds) of one answer
    record, the times as ISO 8601 UTC whichever form the file has them in; None for what is
    missing. A time that cannot be read is kept as the file has it, with no decision time, and
    one line naming ``where`` and the key goes to ``notes``."""
    moments: dict[str, datetime | None] = {}
    written: dict[str, str | None] = {}
    for key in ("shown_at", "clicked_at"):
        raw = answer.get(key)
        try:
            moments[key] = parse_time(raw)
        except (ValueError, TypeError, OverflowError):
            notes.append(f"{where}.{key}': {raw!r} is not a time (ISO 8601 with its zone, or epoch "
                         "milliseconds); decision_s left empty")
            moments[key], written[key] = None, str(raw)
            continue
        moment = moments[key]
        written[key] = None if moment is None else moment.astimezone(timezone.utc).isoformat(timespec="milliseconds")
    shown, clicked = moments["shown_at"], moments["clicked_at"]
    decision = None if shown is None or clicked is None else (clicked - shown).total_seconds()
    return written["shown_at"], written["clicked_at"], decision


def answer_row(session: Session, k: int, path: Path, notes: list[str]) -> dict:
    """The CSV row of ``session``'s answer ``k`` (0-based): see :data:`COLUMNS`."""
    answer = session.answers[k]
    a, b = answer["pair"]
    left = answer.get("left")
    preferred = {"A": a, "B": b}.get(answer["answer"])
    button = "none" if preferred is None else None if left is None else "A" if preferred == left else "B"
    robot = answer.get("robot_map") or {}
    shown, clicked, decision = browser_times(answer, f"{path}: key 'answers[{k}]", notes)
    return {"session": session.session_id, "mode": session.mode,
            "complete": session.complete and session.stated_preference is not None,
            "query": answer.get("query", k + 1), "A": a, "B": b, "left": left,
            "right": None if left is None else (b if left == a else a), "button": button, "answer": answer["answer"],
            "preferred": preferred, "shown_at": shown, "clicked_at": clicked, "decision_s": decision,
            "asked_at": answer.get("asked_at"), "answered_at": answer.get("answered_at"),
            "robot_map": robot.get("exact_posterior_map"), "robot_model": robot.get("model"),
            "robot_model_map": robot.get("model_map"), "stated_preference": session.stated_preference,
            "revealed_preference": session.revealed_preference, "reveal_answer": session.reveal_answer,
            "started_at": session.started_at, "consented_at": session.consented_at, "stated_at": session.stated_at,
            "revealed_at": session.revealed_at, "finished_at": session.finished_at, "assumed_beta": session.assumed_beta,
            "strategy": session.strategy, "episode": session.episode, "page_version": session.page_version,
            "consent_sha256": session.consent_sha256, "config": session.config, "study_sha256": session.config_sha256}


def export_table(sessions: list[tuple[Session, Path]]) -> tuple[pd.DataFrame, list[str]]:
    """The rows of ``sessions`` (each with its file), sorted by session and query: a frame with
    the columns :data:`EXPORT_COLUMNS`, and one line per unreadable browser time."""
    notes: list[str] = []
    rows = [answer_row(s, k, path, notes) for s, path in sorted(sessions, key=lambda sp: sp[0].session_id)
            for k in range(len(s.answers))]
    table = pd.DataFrame(rows, columns=EXPORT_COLUMNS)
    for name in ("left", "right", "preferred", "robot_map", "robot_model_map", "stated_preference", "revealed_preference"):
        table[name] = table[name].astype("Int64")  # ids stay integers beside empty cells
    return table, notes


def write_csv(path: Path, table: pd.DataFrame, what: str) -> None:
    """``table`` to ``path`` atomically; a path that cannot be written is one line naming it."""
    try:
        atomic_write_text(path, table.to_csv(index=False))
    except OSError as error:
        raise ArtifactError(f"{path}: the {what} cannot be written ({error.strerror or error}); "
                            "give a writable file with --out") from None


def skipped_path(out: Path) -> Path:
    """The companion CSV of the export ``out``: ``<out stem>.skipped.csv`` beside it."""
    return out.with_name(f"{out.stem}.skipped.csv")


def say_skipped(rows: list[dict], stream=None) -> None:
    """One line per skipped session on ``stream`` (default stderr): the file and the reason."""
    for row in rows:
        print(f"skipped {row['file']}: {row['reason']}: {row['detail']}", file=stream or sys.stderr)
