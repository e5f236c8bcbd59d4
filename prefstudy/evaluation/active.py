"""Active query selection (notebook 07): fewer questions for the same preference.

A session is one simulated user (a true preference, an episode, a beta) answering up to L
queries. Each next query is a pair of the **test** split's trajectory pairs of the user's
episode that has not been asked yet, chosen by a strategy from the exact posterior over P at
an *assumed* beta:

* ``random`` — the paper's;
* ``information_gain`` — the mutual information between the answer and the preference,
  H(answer) - E_p[H(answer | p)] (the expected reduction in the posterior's entropy);
* ``volume_removal`` — APReL's expected removed posterior mass, sum_o P(o) (1 - P(o));
* ``disagreement`` — the answer distribution's entropy H(answer) alone (a cheap comparator).

The answer probabilities of every (pair, preference, outcome) are computed once; a selection
step for all sessions of an episode is a matrix product of their posteriors with that table,
never a Python loop over sessions (:func:`run_sessions`; :func:`run_sessions_naive` is the
per-session reference for the benchmark and tests).

The same strategies also run on the **learned posterior** (:func:`learned_likelihoods`): the
compositional model's answer probabilities take the place of the exact choice model's, both
for choosing the next query and for the posterior whose MAP is scored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import streams
from ..data.posterior import entropy, map_preference, posterior_from_log
from ..data.users import A, B, ChoiceModel, choices_from_uniforms, noise_free_choices

STRATEGIES = ("random", "information_gain", "volume_removal", "disagreement")


@dataclass(frozen=True)
class QueryPool:
    """The candidate queries.

    Attributes:
        pairs: shape (Q, 2), trajectory ids (a, b) of the test split's pairs.
        episode: shape (Q,), each pair's episode.
        costs: shape (T, |P|), every trajectory's cost under every preference.
    """

    pairs: np.ndarray
    episode: np.ndarray
    costs: np.ndarray

    def likelihood(self, choice: ChoiceModel, beta: float | None) -> np.ndarray:
        """P(outcome | pair, preference): shape (Q, |P|, 3)."""
        return choice.probabilities(self.costs[self.pairs[:, 0]], self.costs[self.pairs[:, 1]], beta)

    def clean_answers(self, tau: float) -> np.ndarray:
        """The noise-free answers of every preference to every pair, shape (Q, |P|), int8."""
        return noise_free_choices(self.costs[self.pairs[:, 0]], self.costs[self.pairs[:, 1]], tau)


@dataclass(frozen=True)
class Sessions:
    """What the sessions asked and were answered, and the posterior's MAP after each query.

    Attributes:
        true: shape (S,), the true preferences. episode: shape (S,).
        asked: shape (S, L), the pair index asked at each step (into :attr:`QueryPool.pairs`).
        answers: shape (S, L), the answers (codes of :mod:`prefstudy.data.users`).
        map_pref: shape (S, L), the posterior's MAP after l + 1 queries.
        posterior: shape (S, |P|), the final posterior.
    """

    true: np.ndarray
    episode: np.ndarray
    asked: np.ndarray
    answers: np.ndarray
    map_pref: np.ndarray
    posterior: np.ndarray


def scores(strategy: str, posterior: np.ndarray, likelihood: np.ndarray, outcome_entropy: np.ndarray) -> np.ndarray:
    """Each candidate's score for each session (higher is better).

    Args:
        posterior: shape (S, |P|). likelihood: shape (C, |P|, 3), P(o | candidate, p).
        outcome_entropy: shape (C, |P|), H(o | candidate, p).

    Returns:
        Shape (S, C).
    """
    c, p, _ = likelihood.shape
    predictive = (posterior @ likelihood.transpose(1, 0, 2).reshape(p, c * 3)).reshape(len(posterior), c, 3)
    if strategy == "information_gain":
        return entropy(predictive) - posterior @ outcome_entropy.T
    if strategy == "volume_removal":
        return (predictive * (1.0 - predictive)).sum(axis=2)
    if strategy == "disagreement":
        return entropy(predictive)
    raise ValueError(f"unknown strategy {strategy!r}; strategies: {', '.join(STRATEGIES)}")


def session_users(true_preferences: np.ndarray, episodes: np.ndarray, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` sessions: every preference of ``true_preferences`` equally often, each in a
    random episode. Returns (true (S,), episode (S,))."""
    true = np.resize(np.asarray(true_preferences), count)
    return true, rng.choice(np.asarray(episodes), size=count)


def run_sessions(pool: QueryPool, true: np.ndarray, episode: np.ndarray, strategy: str, queries: int,
                 user: np.ndarray, assumed: np.ndarray, seed: int) -> Sessions:
    """Simulate sessions, vectorised over the sessions of each episode.

    Args:
        true, episode: shape (S,), from :func:`session_users`.
        strategy: one of :data:`STRATEGIES`.
        queries: L, the number of queries per session.
        user: shape (Q, |P|, 3), the users' answer probabilities (their true beta).
        assumed: shape (Q, |P|, 3), the likelihood at the assumed beta (selection and posterior).
        seed: the sessions' random streams (answers, random selection, MAP ties).
    """
    n_pref = assumed.shape[1]
    rng = streams.rng(seed, "active_sessions", STRATEGIES.index(strategy))
    uniforms = rng.random((len(true), queries))  # the users' answer noise, drawn first from this strategy's stream
    log_lik = np.log(np.maximum(assumed, 1e-300))
    outcome_entropy = entropy(assumed)
    asked = np.zeros((len(true), queries), np.int64)
    answers = np.zeros((len(true), queries), np.int8)
    map_pref = np.zeros((len(true), queries), np.int64)
    final = np.zeros((len(true), n_pref))
    for e in np.unique(episode):
        members = np.flatnonzero(episode == e)
        candidates = np.flatnonzero(pool.episode == e)
        if len(candidates) < queries:
            raise ValueError(f"episode {e} has {len(candidates)} test pairs, fewer than the {queries} queries")
        log_post = np.zeros((len(members), n_pref))
        available = np.ones((len(members), len(candidates)), bool)
        for step in range(queries):
            if strategy == "random":
                score = rng.random((len(members), len(candidates)))
            else:
                score = scores(strategy, posterior_from_log(log_post), assumed[candidates], outcome_entropy[candidates])
            pick = first_best(np.where(available, score, -np.inf))  # never a pair already asked
            available[np.arange(len(members)), pick] = False
            pair = candidates[pick]
            answer = choices_from_uniforms(user[pair, true[members]], uniforms[members, step])
            log_post += np.take_along_axis(log_lik[pair], answer.astype(np.int64)[:, None, None], axis=2)[..., 0]
            post = posterior_from_log(np.where(np.isfinite(log_post), log_post, -1e300))
            asked[members, step] = pair
            answers[members, step] = answer
            map_pref[members, step] = map_preference(post, rng)
        final[members] = post
    return Sessions(true, episode, asked, answers, map_pref, final)


TIE_TOLERANCE = 1e-9  # scores closer than this to a row's best count as tied with it


def first_best(score: np.ndarray, tolerance: float = TIE_TOLERANCE) -> np.ndarray:
    """Argmax along the last axis with near-ties broken by a fixed rule: the first index whose
    score lies within ``tolerance`` of the row's best (scores are nats or probability mass, of
    order 1). Two pairs whose scores differ only in the last bits of a floating-point sum (which
    differ between CPU types) give the same choice on every CPU.

    Args:
        score: shape (..., K); ``-inf`` marks what cannot be chosen.

    Returns:
        Shape (...): the chosen index of each row. A NaN score (of a damaged model or file) ranks
        below every number and above ``-inf``: never chosen before a pair that may be, never
        instead of one (NaN in ``max`` made every comparison False, and argmax then took index 0,
        asked or not).
    """
    score = np.where(np.isnan(score), np.finfo(np.float64).min, score)
    best = score.max(axis=-1, keepdims=True)
    return np.argmax(score >= best - tolerance, axis=-1)


def best_available(score: np.ndarray, available: np.ndarray, tolerance: float = TIE_TOLERANCE) -> int:
    """One session's next pair: :func:`first_best` among the ``available`` pairs only, so that a
    pair asked before is never chosen again whatever the scores (NaN, ``-inf`` or ``+inf`` alike).

    Args:
        score: shape (C,), each candidate's score.
        available: shape (C,), bool: not asked yet.

    Raises:
        ValueError: when no pair is available (every pair was asked).
    """
    choosable = np.flatnonzero(available)
    if not len(choosable):
        raise ValueError("every candidate pair was asked already")
    return int(choosable[first_best(np.asarray(score, dtype=np.float64)[choosable], tolerance)])


def run_sessions_naive(pool: QueryPool, true: np.ndarray, episode: np.ndarray, strategy: str, queries: int,
                       user: np.ndarray, assumed: np.ndarray, seed: int) -> np.ndarray:
    """The same selection, one session at a time (the benchmark's baseline). Returns ``asked``
    of shape (S, L) for the sessions, with the answers drawn from the same uniforms."""
    rng = streams.rng(seed, "active_sessions", STRATEGIES.index(strategy))
    uniforms = rng.random((len(true), queries))
    log_lik = np.log(np.maximum(assumed, 1e-300))
    outcome_entropy = entropy(assumed)
    asked = np.zeros((len(true), queries), np.int64)
    for s in range(len(true)):
        candidates = list(np.flatnonzero(pool.episode == episode[s]))
        log_post = np.zeros(assumed.shape[1])
        for step in range(queries):
            score = scores(strategy, posterior_from_log(log_post[None]), assumed[candidates], outcome_entropy[candidates])[0]
            pair = candidates.pop(int(first_best(score)))
            answer = int(choices_from_uniforms(user[pair, true[s]][None], uniforms[s, step : step + 1])[0])
            log_post = log_post + log_lik[pair, :, answer]
            asked[s, step] = pair
    return asked


def step_metrics(sessions: Sessions, clean: np.ndarray) -> dict[str, np.ndarray]:
    """Per-session hits after each query.

    Args:
        clean: shape (Q, |P|), noise-free answers (:meth:`QueryPool.clean_answers`).

    Returns:
        ``TPR`` and ``AOR``, each of shape (S, L), 0/1: AOR counts the MAP accepted when its
        noise-free answers to the pairs asked so far equal the true preference's.
    """
    tpr = sessions.map_pref == sessions.true[:, None]
    mine = clean[sessions.asked[:, :, None], sessions.map_pref[:, None, :]]  # (S, L asked, L steps)
    theirs = clean[sessions.asked, sessions.true[:, None]][:, :, None]
    upto = np.tri(sessions.asked.shape[1], dtype=bool).T[None]  # query q counts at steps >= q
    aor = ((mine == theirs) | ~upto).all(axis=1)
    return {"TPR": tpr.astype(np.float64), "AOR": aor.astype(np.float64)}


def curve(hits: np.ndarray, rng: np.random.Generator, draws: int = 200) -> np.ndarray:
    """Mean over sessions after each query with a 95% bootstrap band over sessions.

    Args:
        hits: shape (S, L).

    Returns:
        Shape (L, 3): estimate, low, high.
    """
    index = rng.integers(len(hits), size=(draws, len(hits)))
    boot = np.stack([hits[i].mean(axis=0) for i in index])
    return np.stack([hits.mean(axis=0), np.quantile(boot, 0.025, axis=0), np.quantile(boot, 0.975, axis=0)], axis=1)


def queries_to_reach(curves: np.ndarray, target: float) -> int | None:
    """The first number of queries (1-based) whose estimate reaches ``target``; None if never.
    ``curves`` shape (L, 3) from :func:`curve`."""
    hit = np.flatnonzero(curves[:, 0] >= target)
    return int(hit[0]) + 1 if len(hit) else None


def model_inputs(pool: QueryPool, sessions: Sessions, steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The first ``steps`` queries of each session as a learned model's input, each pair shown
    in a random order as in the dataset (the answer's A and B swap with it).

    Returns:
        queries of shape (S, steps, 2) and choices of shape (S, steps).
    """
    pairs = pool.pairs[sessions.asked[:, :steps]]
    flip = rng.random(pairs.shape[:2]) < 0.5
    queries = np.where(flip[..., None], pairs[..., ::-1], pairs)
    answers = sessions.answers[:, :steps]
    swapped = np.where(answers == A, B, np.where(answers == B, A, answers))
    return queries, np.where(flip, swapped, answers).astype(np.int64)


# The strategies run on the learned posterior (volume removal behaves as disagreement here, notebook 07).
LEARNED_STRATEGIES = ("random", "information_gain", "disagreement")
# The learned posterior at an assumed beta: the compositional model trained at that beta.
LEARNED_MODEL = "compositional_single_{}"


def learned_likelihoods(config, space, trajectories: tuple, models_folder, pool: QueryPool, betas: tuple,
                        model: str = LEARNED_MODEL) -> dict[str, np.ndarray]:
    """The learned posterior's likelihood of every candidate query, per assumed beta.

    Returns:
        beta label -> shape (Q, |P|, 3), P(answer | pair, p) under ``model`` (a model name with
        ``{}`` for the beta label) trained at that beta
        (:meth:`~prefstudy.learning.model.CompositionalPreferenceNet.answer_probabilities`);
        betas whose model was not trained are left out.
    """
    import torch

    from ..data.users import beta_label
    from ..learning.model import pool_tensors
    from ..learning.training_stage import load_trained

    tensors = pool_tensors(trajectories, config.training.with_state)
    out = {}
    for beta in betas:
        label = beta_label(beta)
        trained = load_trained(config, space, tensors, models_folder, model.format(label))
        if trained is not None:
            with torch.no_grad():
                out[label] = trained.answer_probabilities(tensors, torch.as_tensor(pool.pairs)).double().numpy()
    return out


# What a session with a person can use: the exact posterior's strategies, and those on the learned posterior.
LEARNED_PREFIX = "learned_"
SESSION_STRATEGIES = (*STRATEGIES, *(LEARNED_PREFIX + s for s in LEARNED_STRATEGIES if s != "random"))
LEARNED_LIKELIHOOD = "learned_likelihood.npz"


def save_learned_likelihoods(path, pool: QueryPool, likelihoods: dict[str, np.ndarray]) -> None:
    """Stage 07's :data:`LEARNED_LIKELIHOOD`: the candidate pairs and, per beta label, their
    learned answer probabilities, so that the participants' page selects on the learned
    posterior without importing torch."""
    from ..core.artifacts import atomic_save_npz

    atomic_save_npz(path, pairs=pool.pairs, **{f"beta_{label}": v for label, v in likelihoods.items()})


LEARNED_STAGE = "07_active_queries"  # the stage that writes LEARNED_LIKELIHOOD
PROBABILITY_SUM_TOLERANCE = 1e-5  # the model's float32 softmax, read back as float64, sums to 1 within this


def _rerun_learned(path: Path) -> str:
    # the file lies in data/<study>/07_active_queries/
    return f"rerun it: python -m prefstudy run --config configs/{path.parent.parent.name}.yaml --from 07"


def learned_file_problem(path: Path) -> str | None:
    """Why ``path`` (an existing :data:`LEARNED_LIKELIHOOD`) is not the file stage 07 wrote, in one
    line naming it: its stage's manifest beside it is missing, damaged, another stage's, does not
    list it, or records another SHA-256. None when the manifest vouches for it."""
    import json

    from ..core.artifacts import file_sha256

    path = Path(path)
    manifest_path = path.parent / "manifest.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except OSError:
        return f"{path}: stage 07's manifest ({manifest_path}) is missing, so nothing vouches for this file; {_rerun_learned(path)}"
    except ValueError:
        return f"{path}: stage 07's manifest ({manifest_path}) is damaged (not JSON); {_rerun_learned(path)}"
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict) or manifest.get("stage") != LEARNED_STAGE or path.name not in files:
        return f"{path}: {manifest_path} is not a manifest of stage {LEARNED_STAGE} that lists this file; {_rerun_learned(path)}"
    if files[path.name] != file_sha256(path):
        return f"{path}: changed since stage 07 wrote it (SHA-256 differs from {manifest_path}); {_rerun_learned(path)}"
    return None


def learned_arrays_problem(arrays: dict[str, np.ndarray], pool: QueryPool) -> str | None:
    """Why the arrays of a :data:`LEARNED_LIKELIHOOD` are not the learned answer probabilities of
    ``pool``'s pairs, as one line after the file's name (``key 'K': ...``); None when ``pairs``
    holds ``pool``'s pairs and every ``beta_<label>`` has shape (Q, |P|, 3) of finite
    probabilities that sum to 1 over the answers."""
    if "pairs" not in arrays:
        return "key 'pairs' missing (the candidate pairs the probabilities are of)"
    if not np.array_equal(arrays["pairs"], pool.pairs):
        return "key 'pairs' holds other candidate pairs than this study's test split"
    want = (len(pool.pairs), pool.costs.shape[1], 3)
    for key in sorted(k for k in arrays if k.startswith("beta_")):
        values = np.asarray(arrays[key])
        if values.shape != want:
            return (f"key '{key}': shape {values.shape}, but this study's learned answer probabilities have shape {want} "
                    f"({want[0]} test pairs, {want[1]} preferences, 3 answers)")
        bad = ~np.isfinite(values)
        if bad.any():
            return f"key '{key}': {int(bad.sum())} of {values.size} probabilities are not finite (NaN or infinite)"
        if values.min() < 0 or values.max() > 1:
            return f"key '{key}': probabilities outside [0, 1] (from {values.min():.6g} to {values.max():.6g})"
        off = np.abs(values.sum(axis=2) - 1.0)
        if off.max() > PROBABILITY_SUM_TOLERANCE:
            q, p = np.unravel_index(int(np.argmax(off)), off.shape)
            return f"key '{key}': the answer probabilities of pair {q}, preference {p} sum to {values[q, p].sum():.6g}, not 1"
    return None


def read_learned_likelihoods(path, pool: QueryPool) -> dict[str, np.ndarray]:
    """Stage 07's :data:`LEARNED_LIKELIHOOD` at ``path``, checked: vouched for by its stage's
    manifest (:func:`learned_file_problem`) and holding answer probabilities of ``pool``'s pairs
    (:func:`learned_arrays_problem`). Returns beta label -> shape (Q, |P|, 3).

    Raises:
        ArtifactError: one line naming the file: missing, changed since stage 07 wrote it, not an
            archive, for other pairs, of another shape, or not probabilities.
    """
    from ..core.artifacts import load_npz
    from ..core.errors import ArtifactError

    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: missing; the learned strategies need notebook 07's output: "
                            f"python -m prefstudy run --config configs/{path.parent.parent.name}.yaml --to 07")
    problem = learned_file_problem(path)
    if problem is not None:
        raise ArtifactError(problem)
    arrays = load_npz(path, mmap=False)
    problem = learned_arrays_problem(arrays, pool)
    if problem is not None:
        raise ArtifactError(f"{path}: {problem}; {_rerun_learned(path)}")
    return {k.removeprefix("beta_"): np.asarray(v) for k, v in arrays.items() if k.startswith("beta_")}


def load_learned_likelihood(path, pool: QueryPool, beta_label: str) -> np.ndarray:
    """The learned answer probabilities of ``pool``'s pairs at ``beta_label`` (shape (Q, |P|, 3)),
    read by :func:`read_learned_likelihoods`.

    Raises:
        ArtifactError: one line naming the file: any of :func:`read_learned_likelihoods`'s, or
            without that beta.
    """
    from ..core.errors import ArtifactError

    learned = read_learned_likelihoods(path, pool)
    if beta_label not in learned:
        raise ArtifactError(f"{path}: no learned posterior at β = {beta_label} (trained: {', '.join(learned) or 'none'}); train "
                            f"{LEARNED_MODEL.format(beta_label)} or assume another β")
    return learned[beta_label]


def study_curves(pool: QueryPool, test_preferences: np.ndarray, choice: ChoiceModel, levels: tuple, count: int, queries: int,
                 seed: int, draws: int = 200, misspecified: tuple[tuple, ...] = (), learned: dict[str, np.ndarray] | None = None,
                 user_choice: ChoiceModel | None = None, strategies: tuple[str, ...] = STRATEGIES) -> tuple[dict, object]:
    """Every strategy at every noise level (assumed beta = the users' beta), and the
    ``misspecified`` (users' beta, assumed beta) cases: first on the exact posterior (``choice``
    at the assumed beta), then on the learned one where ``learned`` has the assumed beta.

    Args:
        learned: :func:`learned_likelihoods`.
        user_choice: the users' choice model, when it is not ``choice`` (the robustness study's
            two-option Boltzmann users, whom the exact posterior then misspecifies).

    Returns:
        ({(posterior, strategy, beta label, assumed label): Sessions}, a DataFrame with one row
        per (posterior, strategy, beta, assumed, metric, query): estimate, low, high).
    """
    import pandas as pd

    from ..data.users import beta_label

    rng = streams.rng(seed, "active_users")
    true, episode = session_users(test_preferences, np.unique(pool.episode), count, rng)
    clean = pool.clean_answers(choice.tau)
    runs, rows = {}, []
    cases = [(b, b) for b in levels] + list(misspecified)
    sources = [("exact", lambda assumed: pool.likelihood(choice, assumed), strategies),
               ("learned", lambda assumed: (learned or {}).get(beta_label(assumed)), tuple(s for s in strategies if s in LEARNED_STRATEGIES))]
    for posterior, likelihood_at, chosen in sources:
        for beta, assumed in cases:
            likelihood = likelihood_at(assumed)
            if likelihood is None:
                continue
            user = pool.likelihood(user_choice or choice, beta)
            for strategy in chosen:
                sessions = run_sessions(pool, true, episode, strategy, queries, user, likelihood, seed)
                key = (posterior, strategy, beta_label(beta), beta_label(assumed))
                runs[key] = sessions
                for metric, hits in step_metrics(sessions, clean).items():
                    for step, (est, low, high) in enumerate(curve(hits, rng, draws), start=1):
                        rows.append({"posterior": posterior, "strategy": strategy, "beta": key[2], "assumed": key[3],
                                     "metric": metric, "queries": step, "estimate": est, "low": low, "high": high})
    return runs, pd.DataFrame(rows)


def queries_needed(curves, reference: str = "random", metric: str = "TPR", fraction: float = 0.9):
    """Per (strategy, beta, assumed): the queries needed to reach ``fraction`` of the
    noise-free TPR that ``reference`` reaches after all queries (None: not within L)."""
    import pandas as pd

    part = curves[(curves.metric == metric) & (curves.posterior == "exact")]
    clean = part[(part.strategy == reference) & (part.beta == "none") & (part.assumed == "none")]
    target = fraction * float(clean[clean.queries == clean.queries.max()].estimate.iloc[0])
    rows = []
    for (strategy, beta, assumed), group in part.groupby(["strategy", "beta", "assumed"], sort=False):
        est = group.sort_values("queries")[["estimate", "low", "high"]].to_numpy()
        needed = queries_to_reach(est, target)
        rows.append({"strategy": strategy, "β (users)": beta, "β (assumed)": assumed, "target TPR": round(target, 3),
                     "queries needed": str(needed) if needed else f"not within {len(est)}",
                     f"TPR after {len(est)}": round(float(est[-1, 0]), 3)})
    return pd.DataFrame(rows)


def queries_to_match_random(curves, metric: str = "TPR"):
    """Per (posterior, users' beta, assumed beta): the queries each strategy needs to reach the
    TPR that random queries reach after all L on the same posterior (None: not within L).

    Returns:
        A DataFrame: posterior, β (users), β (assumed), random's TPR after L, then one column
        per strategy other than random (the queries needed, or "not within L").
    """
    import pandas as pd

    part = curves[curves.metric == metric]
    last = int(part.queries.max())
    rows = []
    for (posterior, beta, assumed), group in part.groupby(["posterior", "beta", "assumed"], sort=False):
        by = {s: g.sort_values("queries")[["estimate", "low", "high"]].to_numpy() for s, g in group.groupby("strategy", sort=False)}
        if "random" not in by:
            continue
        target = float(by["random"][-1, 0])
        row = {"posterior": posterior, "β (users)": beta, "β (assumed)": assumed, f"random's TPR after {last}": round(target, 3)}
        for strategy, est in by.items():
            if strategy != "random":
                needed = queries_to_reach(est, target)
                row[strategy] = str(needed) if needed else f"not within {last}"
        rows.append(row)
    return pd.DataFrame(rows)


def test_query_pool(pool_episode_index: np.ndarray, costs: np.ndarray, config) -> QueryPool:
    """The test split's trajectory pairs (as stage 03 split them) as candidate queries."""
    from ..data.dataset import episode_pairs, split_pairs

    pairs = split_pairs(episode_pairs(pool_episode_index), config)["test"]
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]  # a fixed candidate order
    return QueryPool(pairs.astype(np.int64), np.asarray(pool_episode_index)[pairs[:, 0]], costs)


def learned_curves(config, runs: dict, pool: QueryPool, trajectories: tuple, space, models_folder, models: list[str],
                   strategies: tuple[str, ...] = ("random", "information_gain"), seed: int = 0):
    """TPR of trained models on the sessions' queries. Models whose architecture takes any
    number of queries (``set``, ``compositional``) are scored after every query; the paper's
    ``concat`` takes exactly L, so only after the last one.

    Returns:
        A DataFrame: model, strategy, beta, queries, TPR; empty when no model is trained.
    """
    import pandas as pd

    from ..learning.model import pool_tensors
    from ..learning.train import predict
    from ..learning.training_stage import ModelSpec, load_trained

    rows = []
    tensors = pool_tensors(trajectories, config.training.with_state)
    for name in models:
        model = load_trained(config, space, tensors, models_folder, name)
        if model is None:
            continue
        spec = ModelSpec.parse(name, config.training.architecture)
        for (posterior, strategy, beta, assumed), sessions in runs.items():
            if posterior != "exact" or strategy not in strategies or beta != assumed:
                continue
            total = sessions.asked.shape[1]
            if spec.architecture == "concat" and total != config.dataset.queries:
                continue  # the paper's architecture reads exactly the dataset's L queries
            steps = range(1, total + 1) if spec.architecture != "concat" else (total,)
            queries, choices = model_inputs(pool, sessions, total, streams.rng(seed, "active_learned_inputs"))
            for step in steps:
                values = predict(model, tensors, queries[:, :step], choices[:, :step], "cpu")
                rows.append({"model": name, "strategy": strategy, "beta": beta, "queries": step,
                             "TPR": float((space.index_of(values) == sessions.true).mean())})
    return pd.DataFrame(rows, columns=["model", "strategy", "beta", "queries", "TPR"])
