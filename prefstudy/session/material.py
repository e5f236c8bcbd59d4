"""What the participants' page reads before its visitor arrives: the study, its pool and costs,
the test pairs, the choice model, the consent text, the experimenter's model (started in its
own process) and the storyboard drawer (matplotlib imported, the instructions' example drawn).

A kernel that Voilà pre-started (``make session``'s pool) builds this while it waits for its
visitor (notebook 09 calls :func:`page_material` before :func:`~prefstudy.session.query.page_settings`),
so what is left when they arrive is their own session and its widgets. The material is one
per (config, assumed β, episode) in a kernel: a URL that names another config than the
notebook's builds that config's instead.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.artifacts import data_root, load_npz, stage_dir
from ..core.config import StudyConfig, load_config
from ..core.errors import ArtifactError, PrefstudyError
from ..data.dataset import load_choice_model
from ..data.users import ChoiceModel, beta_label, parse_beta
from ..evaluation.active import (
    LEARNED_LIKELIHOOD,
    LEARNED_MODEL,
    LEARNED_STAGE,
    QueryPool,
    read_learned_likelihoods,
    test_query_pool,
)
from ..planning.pool import TrajectoryPool, load_pool
from ..planning.preferences import PreferenceSpace, preference_space
from .chooser import example_pair
from .drawings import Drawings, StoryboardCache
from .model_process import ModelProcess, model_predictor
from .model_server import SharedModel
from .page_text import EXAMPLE_TITLES, consent_html
from .query import learned_selection


@dataclass(frozen=True)
class PageMaterial:
    """Everything of a page that does not depend on its visitor.

    Attributes:
        study: the run's config. space: its preference space. pool: its trajectory pool.
        candidates: the test split's pairs. choice: the users' choice model.
        assumed_beta: the β the page's exact posterior assumes (None: noise-free).
        consent: the consent screen's HTML. sessions: the folder of session files.
        predict: the experimenter's model (the page server's shared process, or a child of this
            kernel), or None when it was not trained.
        learned: the learned posterior's answer probabilities, for a ``learned_`` strategy.
        drawings: the storyboard drawer, the instructions' example already drawn.
    """

    study: StudyConfig
    space: PreferenceSpace
    pool: TrajectoryPool
    candidates: QueryPool
    choice: ChoiceModel
    assumed_beta: float | None
    consent: str
    sessions: Path
    predict: ModelProcess | SharedModel | None
    learned: Any
    drawings: Drawings

    def session_arguments(self) -> dict:
        """The keyword arguments of :func:`~prefstudy.session.query.open_session` it supplies."""
        return {"consent": self.consent, "candidates": self.candidates, "choice": self.choice,
                "assumed_beta": self.assumed_beta, "predict": self.predict, "learned": self.learned}


def page_inputs(config: str) -> tuple[StudyConfig, TrajectoryPool, QueryPool]:
    """The study of ``config``, its trajectory pool and its test pairs (the page's queries), once
    what else the page reads of the study is checked (:func:`learned_problem`): the page server
    and every kernel refuse a study whose files are not what they claim to be before any visitor.

    Raises:
        ArtifactError: one line naming the file: stage 02's or 03's missing (with the command that
            makes them), or stage 07's learned answer probabilities not those that stage wrote.
    """
    study = load_config(config)
    pool_file = stage_dir(study.name, "02_trajectory_pool") / "trajectory_pool.json"
    costs_file = stage_dir(study.name, "03_simulated_users") / "costs.npz"
    for file in (pool_file, costs_file):
        if not file.is_file():
            raise ArtifactError(f"{file}: missing; the page reads stages 02 and 03 of {config}: "
                                f"python -m prefstudy run --config {config} --to 03")
    pool = load_pool(pool_file)
    costs = np.asarray(load_npz(costs_file)["costs"])
    candidates = test_query_pool(pool.episode_index, costs, study)
    problem = learned_problem(study, candidates)
    if problem is not None:
        raise ArtifactError(problem)
    return study, pool, candidates


def learned_problem(study: StudyConfig, candidates: QueryPool) -> str | None:
    """Why stage 07's learned answer probabilities of ``study`` (the learned strategies' likelihood)
    cannot be used, in one line naming the file (:func:`~prefstudy.evaluation.active.read_learned_likelihoods`);
    None when they can, or when stage 07 wrote none (a learned strategy then refuses when a session opens)."""
    path = stage_dir(study.name, LEARNED_STAGE) / LEARNED_LIKELIHOOD
    if not path.is_file():
        return None
    try:
        read_learned_likelihoods(path, candidates)
    except ArtifactError as error:
        return str(error)
    return None


@functools.cache
def page_material(config: str, assumed_beta: str, episode: int) -> PageMaterial:
    """The page's material for ``config`` (a path under the project root, as the URL's
    ``?config=`` gives it), built once per kernel.

    Args:
        config: the run's config file. assumed_beta: the β label (``"10"``, ``"none"``).
        episode: the episode whose example pair the instructions show.
    """
    study, pool, candidates = page_inputs(config)
    space = preference_space(study)
    users = stage_dir(study.name, "03_simulated_users")
    beta = parse_beta(assumed_beta)
    drawings = Drawings(pool, storyboard_cache(study))
    pair = example_pair(candidates, episode)
    if pair is not None:
        drawings.prepare(pair, EXAMPLE_TITLES)  # on the drawing thread, which imports matplotlib first
    return PageMaterial(
        study=study, space=space, pool=pool, candidates=candidates, choice=load_choice_model(users), assumed_beta=beta,
        consent=consent_html(config), sessions=data_root() / study.name / "sessions",
        predict=model_predictor(study, space, pool, stage_dir(study.name, "05_train_model"), LEARNED_MODEL.format(beta_label(beta))),
        learned=learned_selection(study, candidates), drawings=drawings)


def storyboard_cache(study: StudyConfig) -> StoryboardCache:
    """The study's storyboards on disk, shared by every kernel of its page server."""
    return StoryboardCache(data_root() / study.name / "storyboards")


def page_material_ahead(config: str, assumed_beta: str, episode: int) -> PageMaterial | None:
    """:func:`page_material` of the notebook's own config, before the visitor arrives; None
    when it cannot be read (the visitor's URL may name another config, and the error, if it is
    theirs, is raised when their material is read)."""
    try:
        return page_material(config, assumed_beta, episode)
    except PrefstudyError:
        return None
