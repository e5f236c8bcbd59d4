"""A session's file as the page keeps it: every step saved at once, and one writer per session.

:class:`SessionRecord` is what :class:`~prefstudy.session.query.QuerySession` saves through:
consent, the stated preference, the reveal and Finish, each stamped with the kernel's time; a
failed write keeps everything in memory and says why (:attr:`SessionRecord.error`), and a
session another window has saved since is left to it (:attr:`SessionRecord.elsewhere`).
"""

from __future__ import annotations

from pathlib import Path

from ..core.errors import ArtifactError
from .files import Session, SessionElsewhere, now, save_session
from .guess import RevealGuess


class SessionRecord:
    """The saving half of a query session: ``session`` (the file's content, grown in place)
    saved in ``folder``."""

    def __init__(self, session: Session, folder: Path) -> None:
        self.session, self.folder = session, Path(folder)
        self.error: str | None = None
        self.elsewhere = False  # another window saved this session since this one read it

    @property
    def done(self) -> bool:
        return len(self.session.answers) >= self.session.queries_total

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

    def _set(self, **fields) -> None:  # set and save; put back when another window has the session
        before = {name: getattr(self.session, name) for name in fields}
        for name, value in fields.items():
            setattr(self.session, name, value)
        if not self.save():
            for name, value in before.items():
                setattr(self.session, name, value)

    def consent(self) -> None:
        self._set(consented_at=now())

    def state(self, preference: int) -> None:  # the participant's own preference, asked before the reveal
        self._set(stated_preference=int(preference), stated_at=now())

    def record_reveal(self, guess: RevealGuess) -> None:
        """Record the guess the page reveals now (once), with its time, its probability, whether
        the page said it could not tell, and the alternatives it listed."""
        if self.session.revealed_preference is None:
            self._set(revealed_preference=guess.preference, revealed_at=now(), revealed_probability=guess.probability,
                      revealed_doubtful=guess.doubtful, revealed_alternatives=[[p, q] for p, q in guess.alternatives])

    def finish(self, answer: str | None) -> None:
        """The end screen's Finish: the optional answer to "Is this how you would want it done?",
        and the session is closed (no page writes it again)."""
        self._set(reveal_answer=answer, finished_at=now())

    @property
    def step(self) -> str:
        """Where the session stands (:func:`session_step`)."""
        return session_step(self.session)


def session_step(session: Session) -> str:
    """Where ``session`` stands: ``consent``, ``queries``, ``state`` (its own preference),
    ``reveal``, ``finished``."""
    if session.finished_at is not None:
        return "finished"
    if session.consented_at is None and not session.answers:
        return "consent"
    if len(session.answers) < session.queries_total:
        return "queries"
    return "state" if session.stated_preference is None else "reveal"
