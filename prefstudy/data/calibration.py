"""The unstated cost scale kappa, fitted to the paper's PR column (notebook 03).

The PR baseline does not learn: its TPR and AOR are properties of the data generator (pool,
costs, choice model, beta). The paper publishes its PR column, so the one scale it leaves
unstated — how large a trajectory's cost differences are, hence how noisy a beta-user is —
can be identified from it. For each kappa of a log grid, PR's *expected* TPR and AOR (exact
over PR's random draw) are estimated on a seeded sample of noise-free **train** examples,
with noisy answers drawn from fixed uniforms (common random numbers: the curves are smooth in
kappa and the fit is deterministic). kappa minimises the squared error over the six noisy
cells (TPR and AOR at beta = 10, 1, 0.5); a finer grid around the best point refines it.
"""

from __future__ import annotations

import csv
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import streams
from ..core.errors import ConfigError
from .dataset import calibration_examples
from .targets import answer_codes, choice_codes
from .users import CHOICE_MODELS, ChoiceModel, beta_label, choices_from_uniforms

PAPER_PR = Path(__file__).parent / "reference" / "paper_pr_column.csv"
KAPPA_GRID = np.geomspace(0.05, 50.0, 61)


def paper_pr(path: Path = PAPER_PR) -> dict[tuple[str, str], float]:
    """The paper's PR column: {(metric, beta label): value}, from the data file."""
    with open(path, newline="") as f:
        return {(row["metric"], row["beta_eval"]): float(row["value"]) for row in csv.DictReader(f)}


def pr_expectation(codes: np.ndarray, example_sequence: np.ndarray, true: np.ndarray, choices: np.ndarray) -> dict[str, float]:
    """PR's expected TPR and AOR, and its fallback rate, on noisy answers.

    Args:
        codes: shape (n_seq, |P|), noise-free answer codes of the sequences.
        example_sequence: shape (M,). true: shape (M,), the true preferences.
        choices: shape (R, M, L), R noisy replicates of every example's answers.

    Returns:
        ``TPR``, ``AOR`` (expectations over PR's uniform draw from the consistent set, all of
        P when it is empty) and ``fallback`` (the fraction of empty consistent sets).
    """
    clean = codes[example_sequence]  # (M, P)
    consistent = clean[None] == choice_codes(choices.reshape(-1, choices.shape[-1])).reshape(choices.shape[:2])[..., None]
    count = consistent.sum(axis=2)  # (R, M)
    empty = count == 0
    consistent[empty] = True
    count = np.where(empty, clean.shape[1], count)
    hit = np.take_along_axis(consistent, np.broadcast_to(true[None, :, None], (*count.shape, 1)), axis=2)[..., 0]
    same = clean == clean[np.arange(len(true)), true][:, None]  # (M, P): accepted predictions
    return {"TPR": float((hit / count).mean()), "AOR": float(((consistent & same[None]).sum(axis=2) / count).mean()),
            "fallback": float(empty.mean())}


@dataclass(frozen=True)
class CalibrationSample:
    """Noise-free examples to calibrate on, with fixed uniforms for their noisy answers.

    Attributes:
        codes: shape (n_seq, |P|). example_sequence, true: shape (M,).
        cost_a, cost_b: shape (M, L), the true preference's costs of each query's trajectories.
        uniforms: shape (n_betas, R, M, L).
    """

    codes: np.ndarray
    example_sequence: np.ndarray
    true: np.ndarray
    cost_a: np.ndarray
    cost_b: np.ndarray
    uniforms: np.ndarray


def calibration_sample(sequences: np.ndarray, example_sequence: np.ndarray, true: np.ndarray, costs: np.ndarray, tau: float,
                       n_betas: int, replicates: int, rng: np.random.Generator) -> CalibrationSample:
    """Gather the costs the users see and draw the fixed uniforms (shapes as in the class)."""
    queries = sequences[example_sequence]  # (M, L, 2)
    cost_a = costs[queries[..., 0], true[:, None]]
    cost_b = costs[queries[..., 1], true[:, None]]
    return CalibrationSample(answer_codes(sequences, costs, tau), example_sequence, true, cost_a, cost_b,
                             rng.random((n_betas, replicates, *cost_a.shape)))


def pr_curves(sample: CalibrationSample, betas: tuple[float, ...], kappas: np.ndarray, tau: float, kind: str) -> list[dict]:
    """PR's expected TPR, AOR and fallback rate at every (kappa, beta): one row each."""
    rows = []
    for kappa in kappas:
        choice = ChoiceModel(tau, float(kappa), kind)
        for b, beta in enumerate(betas):
            probs = choice.probabilities(sample.cost_a, sample.cost_b, beta)
            answers = choices_from_uniforms(probs[None], sample.uniforms[b])
            rows.append({"choice_model": kind, "kappa": float(kappa), "beta_eval": beta_label(beta),
                         **pr_expectation(sample.codes, sample.example_sequence, sample.true, answers)})
    return rows


def _loss(rows: list[dict], target: dict[tuple[str, str], float]) -> float:
    return float(sum((r[m] - target[(m, r["beta_eval"])]) ** 2 for r in rows for m in ("TPR", "AOR")))


def fit_kappa(sample: CalibrationSample, betas: tuple[float, ...], tau: float, kind: str,
              target: dict[tuple[str, str], float], grid: np.ndarray = KAPPA_GRID) -> dict:
    """Least-squares kappa for one choice model.

    Returns:
        ``kappa``, ``loss`` (sum of squared residuals), ``residuals`` {"TPR@10": ours - paper, ...},
        ``at_fit`` (PR's values at kappa) and ``curve`` (the coarse grid's rows, for the figure).
    """
    curve = pr_curves(sample, betas, grid, tau, kind)
    by_kappa = [curve[i : i + len(betas)] for i in range(0, len(curve), len(betas))]
    best = int(np.argmin([_loss(rows, target) for rows in by_kappa]))
    low, high = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    fine = np.geomspace(low, high, 41)
    fine_rows = pr_curves(sample, betas, fine, tau, kind)
    fine_by = [fine_rows[i : i + len(betas)] for i in range(0, len(fine_rows), len(betas))]
    j = int(np.argmin([_loss(rows, target) for rows in fine_by]))
    at_fit = fine_by[j]
    return {"choice_model": kind, "kappa": float(fine[j]), "loss": _loss(at_fit, target),
            "residuals": {f"{m}@{r['beta_eval']}": r[m] - target[(m, r["beta_eval"])] for r in at_fit for m in ("TPR", "AOR")},
            "at_fit": at_fit, "curve": curve}


def target_record(path: Path = PAPER_PR) -> dict:
    """Where the targets came from, for the manifest: the file and its SHA-256."""
    root = Path(__file__).resolve().parents[2]
    resolved = Path(path).resolve()
    name = resolved.relative_to(root).as_posix() if resolved.is_relative_to(root) else str(path)
    return {"file": name, "sha256": hashlib.sha256(resolved.read_bytes()).hexdigest()}


def calibrate(config, pool_episode_index: np.ndarray, costs: np.ndarray, space, replicates: int = 8,
              size: int = 10_000) -> tuple[dict[str, dict], ChoiceModel]:
    """Fit kappa for both choice models, and the choice model the config adopts.

    With ``users.kappa: fit`` the adopted kappa is the fit of ``users.choice_model``; a number
    is used as given (the fits are still computed and shown).

    Returns:
        ({choice model: :func:`fit_kappa` result}, the adopted :class:`ChoiceModel`).
    """
    users = config.users
    target = paper_pr()
    betas = tuple(b for b in users.betas if ("TPR", beta_label(b)) in target)
    if not betas:
        if users.kappa == "fit":
            raise ConfigError(f"configs/{config.name}.yaml: key 'users.kappa': 'fit' needs a beta of the paper's PR column "
                              "(10, 1 or 0.5) in users.betas; give kappa as a number instead")
        return {}, ChoiceModel(users.tau, float(users.kappa), users.choice_model)
    sequences, example_sequence, true = calibration_examples(pool_episode_index, costs, space, config, size)
    rng = streams.rng(config.seed, "calibration_answers")
    sample = calibration_sample(sequences, example_sequence, true, costs, users.tau, len(betas), replicates, rng)
    fits = {kind: fit_kappa(sample, betas, users.tau, kind, target) for kind in CHOICE_MODELS}
    kappa = fits[users.choice_model]["kappa"] if users.kappa == "fit" else float(users.kappa)
    return fits, ChoiceModel(users.tau, kappa, users.choice_model)


def fit_summary(fits: dict[str, dict], adopted: ChoiceModel) -> dict:
    """The fits without their curves, for the manifest and the notebook."""
    return {"adopted": {"kappa": adopted.kappa, "choice_model": adopted.kind, "tau": adopted.tau},
            "targets": target_record(),
            "fits": {kind: {"kappa": round(f["kappa"], 6), "loss": round(f["loss"], 6),
                            "residuals": {k: round(v, 4) for k, v in f["residuals"].items()},
                            "fallback": {r["beta_eval"]: round(r["fallback"], 4) for r in f["at_fit"]}}
                     for kind, f in fits.items()}}


def calibration_table(fits: dict[str, dict], target: dict[tuple[str, str], float]) -> pd.DataFrame:
    """One row per (choice model, noisy cell): the paper's PR, ours at the fitted kappa, the
    residual, and how often PR falls back to all of P (no consistent preference)."""
    rows = []
    for kind, fit in fits.items():
        for r in fit["at_fit"]:
            for metric in ("TPR", "AOR"):
                rows.append({"choice model": kind, "κ": round(fit["kappa"], 4), "cell": f"{metric} β_eval={r['beta_eval']}",
                             "paper": target[(metric, r["beta_eval"])], "ours at κ": round(r[metric], 4),
                             "ours − paper": round(r[metric] - target[(metric, r["beta_eval"])], 4),
                             "PR fallback rate": round(r["fallback"], 4)})
    return pd.DataFrame(rows)
