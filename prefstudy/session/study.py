"""Sessions with people as a study's data: which study a session belongs to, which sessions
can be scored, their scores, and their export.

Every session file of a folder is exactly one of:

- **scored**: every query answered and the participant's own preference stated;
- **incomplete**: the participant stopped before that (kept, never scored);
- **experimenter**: a session opened with ``?experimenter=1`` (excluded unless asked for);
- **refused**: a file the page could not have written for this study, with one line naming
  the file and the key.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.artifacts import atomic_write_text, folder_snapshot_hash
from ..core.errors import ArtifactError
from ..data.posterior import sequence_log_posterior, session_map
from .files import ANSWER_CODES, Session, session_from_bytes

# What defines a study's data: the kitchen and its episodes, the preferences, the planner's
# pool, the users' model and the split (which decides the test pairs a page asks). Not the
# training section (models, sizes, scheduling) and not the planner's worker count.
STUDY_SECTIONS = ("seed", "episodes", "preferences", "planner", "users", "dataset")
NOT_STUDY_KEYS = {"planner": ("workers",)}


def study_sha256(config) -> str:
    """The identity of the study a session belongs to: a hash of what defines its data
    (:data:`STUDY_SECTIONS`), so that retraining, rescheduling or another list of models keeps
    its sessions, and a change of the users' model or the split does not."""
    parts = {}
    for name in STUDY_SECTIONS:
        section = config.section(name) if name != "seed" else config.seed
        for key in NOT_STUDY_KEYS.get(name, ()):
            section.pop(key, None)
        parts[name] = section
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def legacy_config_sha256(config) -> str:
    """Format 1's study hash (of the whole config's repr), to recognise its sessions."""
    return hashlib.sha256(repr(config).encode()).hexdigest()


@dataclass(frozen=True)
class StudyPairs:
    """What a session of this study may contain.

    Attributes:
        test_pairs: per episode, the set of test pairs (a, b) the page asks from.
        preferences: |P|. queries: the number of queries a scored session answers.
        trajectories: T.
    """

    test_pairs: dict[int, set[tuple[int, int]]]
    preferences: int
    queries: int
    trajectories: int


def study_pairs(config, pool_episode_index: np.ndarray, costs: np.ndarray, preferences: int) -> StudyPairs:
    from ..evaluation.active import test_query_pool

    candidates = test_query_pool(pool_episode_index, costs, config)
    test_pairs: dict[int, set[tuple[int, int]]] = {int(e): set() for e in np.unique(pool_episode_index)}
    for (a, b), e in zip(candidates.pairs.tolist(), candidates.episode.tolist()):
        test_pairs[int(e)].add((a, b))
    return StudyPairs(test_pairs, preferences, config.dataset.queries, costs.shape[0])


def session_problem(session: Session, path: Path, config, allowed: StudyPairs) -> str | None:
    """Why a well-formed session cannot belong to this study, in one line naming the file and
    the key; None when it can."""
    if session.config_sha256 not in (study_sha256(config), legacy_config_sha256(config)):
        return (f"{path}: key 'config_sha256': the session belongs to another study ({session.config}, "
                f"hash {session.config_sha256[:12]}…), not to this config")
    if session.episode not in allowed.test_pairs:
        return f"{path}: key 'episode': {session.episode} is not an episode of this study ({', '.join(map(str, sorted(allowed.test_pairs)))})"
    if session.queries_total != allowed.queries:
        return (f"{path}: key 'queries_total': {session.queries_total}, but this study scores sessions of "
                f"dataset.queries = {allowed.queries} queries")
    for k, answer in enumerate(session.answers):
        if tuple(answer["pair"]) not in allowed.test_pairs[session.episode]:
            return (f"{path}: key 'answers[{k}].pair': {answer['pair']} is not a test pair of episode {session.episode}; "
                    "the page asks test pairs only")
    for key in ("stated_preference", "revealed_preference"):
        value = getattr(session, key)
        if value is not None and value >= allowed.preferences:
            return f"{path}: key '{key}': {value} is not a preference id (0 to {allowed.preferences - 1})"
    return None


@dataclass(frozen=True)
class SessionSet:
    """A folder of sessions, as one stage read it.

    Attributes:
        scored, incomplete, experimenter: the sessions of each kind (see the module's docstring).
        refused: one line per refused file, naming the file and the key.
        snapshot: the identity of exactly the files read
            (:func:`prefstudy.core.artifacts.folder_snapshot_hash`).
    """

    scored: tuple[Session, ...]
    incomplete: tuple[Session, ...]
    experimenter: tuple[Session, ...]
    refused: tuple[str, ...]
    snapshot: str

    @property
    def counts(self) -> dict[str, int]:
        return {"scored": len(self.scored), "incomplete": len(self.incomplete), "experimenter": len(self.experimenter),
                "refused": len(self.refused)}


def load_sessions(folder: Path, problem=lambda session, path: None, include_experimenter: bool = False) -> SessionSet:
    """Every ``*.json`` of ``folder``, each read once and sorted into scored, incomplete,
    experimenter or refused (``problem(session, path) -> line or None`` adds the study's checks)."""
    paths = sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []
    kinds: dict[str, list] = {"scored": [], "incomplete": [], "experimenter": [], "refused": []}
    hashes = {}
    for path in paths:
        try:
            content = path.read_bytes()
        except OSError as error:
            kinds["refused"].append(f"{path}: not readable ({error.strerror or error})")
            continue
        hashes[path.name] = hashlib.sha256(content).hexdigest()
        try:
            session = session_from_bytes(path, content)
        except ArtifactError as error:
            kinds["refused"].append(str(error))
            continue
        why = problem(session, path)
        if why is not None:
            kinds["refused"].append(why)
        elif session.mode == "experimenter" and not include_experimenter:
            kinds["experimenter"].append(session)
        elif session.complete and session.stated_preference is not None:
            kinds["scored"].append(session)
        else:
            kinds["incomplete"].append(session)
    return SessionSet(*(tuple(kinds[k]) for k in ("scored", "incomplete", "experimenter", "refused")),
                      folder_snapshot_hash(hashes))


def session_guess(session: Session, costs: np.ndarray, choice) -> int:
    """The exact posterior's MAP for a session's answers at its assumed beta, by the page's rule
    (:func:`prefstudy.data.posterior.session_map`)."""
    pairs = np.array([a["pair"] for a in session.answers], dtype=np.int64).reshape(-1, 2)
    codes = np.array([ANSWER_CODES[a["answer"]] for a in session.answers], dtype=np.int64)
    likelihood = choice.probabilities(costs[pairs[:, 0]], costs[pairs[:, 1]], session.assumed_beta)  # (L, |P|, 3)
    return session_map(sequence_log_posterior(likelihood, codes), session.session_id)


def _study_checks(config, stage_folders: tuple[Path, Path]):
    """(costs, choice model, problem function) for the study's sessions."""
    from ..core.artifacts import load_npz
    from ..data.dataset import load_choice_model
    from ..planning.pool import load_pool
    from ..planning.preferences import preference_space

    pool_folder, users_folder = stage_folders
    costs = np.asarray(load_npz(Path(users_folder) / "costs.npz")["costs"])
    choice = load_choice_model(users_folder)
    pool = load_pool(Path(pool_folder) / "trajectory_pool.json")
    allowed = study_pairs(config, pool.episode_index, costs, preference_space(config).size)

    def problem(session: Session, path: Path) -> str | None:
        why = session_problem(session, path, config, allowed)
        if why is None and session.revealed_preference is not None:
            guess = session_guess(session, costs, choice)
            if guess != session.revealed_preference:
                why = (f"{path}: key 'revealed_preference': {session.revealed_preference}, but its answers give {guess} "
                       "under this study's costs and choice model")
        return why

    return costs, choice, problem


def stage_folders(config) -> tuple[Path, Path]:
    from ..core.artifacts import stage_dir

    return stage_dir(config.name, "02_trajectory_pool"), stage_dir(config.name, "03_simulated_users")


@dataclass(frozen=True)
class SessionScores:
    """Stage 06's reading of the sessions: ``found`` (what was read), ``rows`` (TPR and AOR as
    notebook 04's evaluation rows, None when no session is scored)."""

    found: SessionSet
    rows: pd.DataFrame | None


def evaluate_sessions(config, folder: Path, draws: int = 1000, include_experimenter: bool = False) -> SessionScores:
    """TPR and AOR of the page's guess (the exact posterior's MAP at each session's assumed beta,
    :func:`session_guess`) against each scored session's stated preference; each session is
    scored alone. Refused sessions are printed, one line each."""
    from ..data.dataset import DatasetSplit
    from ..data.targets import answer_codes
    from ..measures.scoring import TestContext, evaluate
    from ..planning.preferences import preference_space

    space = preference_space(config)
    costs, choice, problem = _study_checks(config, stage_folders(config))
    found = load_sessions(folder, problem, include_experimenter)
    for line in found.refused:
        print(f"refused: {line}")
    if not found.scored:
        return SessionScores(found, None)
    queries = np.array([[a["pair"] for a in s.answers] for s in found.scored], dtype=np.int64)
    choices = np.array([[ANSWER_CODES[a["answer"]] for a in s.answers] for s in found.scored], dtype=np.int8)
    stated = np.array([s.stated_preference for s in found.scored], dtype=np.int64)
    predicted = np.array([session_guess(s, costs, choice) for s in found.scored], dtype=np.int64)
    split = DatasetSplit("sessions", {"preferences": np.unique(stated), "queries": queries,
                                      "example_sequence": np.arange(len(stated)), "example_preference": stated,
                                      "choices_none": choices})
    context = TestContext(split, costs, answer_codes(queries, costs, choice.tau), np.zeros(space.size, bool), space,
                          config, choice, np.zeros(0, np.int64))
    return SessionScores(found, pd.DataFrame(evaluate(context, predicted, None, "exact posterior (people)", config.seed, draws)))


EXPORT_COLUMNS = ["session", "mode", "complete", "query", "A", "B", "left", "answer", "asked_at", "answered_at",
                  "stated_preference", "revealed_preference", "reveal_answer", "assumed_beta", "strategy", "episode"]


def export_sessions(config, out: Path | None = None, include_incomplete: bool = False,
                    include_experimenter: bool = False) -> tuple[Path, dict[str, int]]:
    """The study's sessions, one row per answer, to a CSV (default ``data/<config>/sessions.csv``),
    written atomically: the scored ones, and the incomplete ones too when asked (the
    ``complete`` column tells them apart). Refused sessions are listed on stderr.

    Returns:
        (the file written, how many sessions were exported and how many skipped, by reason).
    """
    from ..core.artifacts import data_root

    _, _, problem = _study_checks(config, stage_folders(config))
    found = load_sessions(data_root() / config.name / "sessions", problem, include_experimenter)
    for line in found.refused:
        print(f"refused: {line}", file=sys.stderr)
    sessions = [*found.scored, *(found.incomplete if include_incomplete else ())]
    rows = [{"session": s.session_id, "mode": s.mode, "complete": s.complete and s.stated_preference is not None,
             "query": a["query"], "A": a["pair"][0], "B": a["pair"][1], "left": a.get("left"), "answer": a["answer"],
             "asked_at": a["asked_at"], "answered_at": a["answered_at"], "stated_preference": s.stated_preference,
             "revealed_preference": s.revealed_preference, "reveal_answer": s.reveal_answer,
             "assumed_beta": s.assumed_beta, "strategy": s.strategy, "episode": s.episode}
            for s in sorted(sessions, key=lambda s: s.session_id) for a in s.answers]
    out = Path(out) if out is not None else data_root() / config.name / "sessions.csv"
    try:
        atomic_write_text(out, pd.DataFrame(rows, columns=EXPORT_COLUMNS).to_csv(index=False))
    except OSError as error:
        raise ArtifactError(f"{out}: the export cannot be written ({error.strerror or error}); "
                            "give a writable file with --out") from None
    counts = {"exported": len(sessions), "skipped incomplete": 0 if include_incomplete else len(found.incomplete),
              "skipped experimenter": len(found.experimenter), "skipped refused": len(found.refused)}
    return out, counts
