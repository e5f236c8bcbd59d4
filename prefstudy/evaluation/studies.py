"""The committed Table I studies at the paper's method, read back for notebook 10.

A study is trained in the background through the sweep (``configs/table1_<split>_m<M>k_s<seed>.yaml``)
and committed as ``figures/table1_<split>_m<M>k_s<seed>/table1.csv``, in the format of
``figures/default/table1.csv``: one row per (metric, beta_eval, model) with its estimate and 95%
interval, empty where the model was not trained. This module reads those files, groups the seeds
of a study, and sets them beside the paper.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..core.artifacts import file_sha256
from ..core.errors import ArtifactError
from .claims import evaluate_claims, paper_claims, paper_support
from .paper import PAPER_MODELS, paper_table1, versus_paper
from .seeds import claims_across_seeds

TABLE1_CSV_COLUMNS = ("row", "metric", "beta_eval", "group", "beta_train", "model", "estimate", "low", "high", "n")
STUDY_FOLDER = re.compile(r"(?P<study>table1_.+)_s(?P<seed>\d+)")


def read_table1_csv(path: Path) -> pd.DataFrame:
    """A committed ``table1.csv``.

    Raises:
        ArtifactError: one line naming the file and what is wrong with it.
    """
    try:
        table = pd.read_csv(path, dtype={"beta_eval": str, "beta_train": str})
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
        raise ArtifactError(f"{path}: cannot be read as Table I ({error}); restore it with git checkout") from None
    missing = [c for c in TABLE1_CSV_COLUMNS if c not in table.columns]
    if missing:
        raise ArtifactError(f"{path}: column {missing[0]!r} is missing; a Table I CSV has {', '.join(TABLE1_CSV_COLUMNS)}")
    return table


@dataclass(frozen=True)
class Table1Study:
    """One study's committed Table I, per training seed.

    Attributes:
        name: e.g. ``table1_pairs_m120k``.
        cells_by_seed: training seed -> that seed's Table I cells (:func:`read_table1_csv`).
        files: training seed -> (the CSV's path, its sha256), for the record.
    """

    name: str
    cells_by_seed: dict[int, pd.DataFrame]
    files: dict[int, tuple[str, str]]

    def models_trained(self) -> dict[int, int]:
        """Seed -> how many of the paper's 11 models have cells."""
        return {seed: int(cells[cells.model.isin(PAPER_MODELS)].dropna(subset=["estimate"]).model.nunique())
                for seed, cells in self.cells_by_seed.items()}


def find_table1_studies(figures: Path) -> list[Table1Study]:
    """Every ``figures/table1_*_s<seed>/table1.csv``, grouped by study, in name order."""
    found: dict[str, dict[int, Path]] = {}
    for path in sorted(figures.glob("table1_*/table1.csv")):
        match = STUDY_FOLDER.fullmatch(path.parent.name)
        if match:
            found.setdefault(match["study"], {})[int(match["seed"])] = path
    return [Table1Study(name, {seed: read_table1_csv(p) for seed, p in sorted(paths.items())},
                        {seed: (str(p.relative_to(figures.parent)), file_sha256(p)) for seed, p in sorted(paths.items())})
            for name, paths in sorted(found.items())]


def seed_mean_cells(study: Table1Study) -> pd.DataFrame:
    """The study's cells averaged over the seeds that trained each model, with the seed spread.

    Returns:
        Columns metric, beta_eval, model, estimate (the seed mean), low and high (with one seed,
        its 95% interval over test sequences; with more, the smallest and largest seed estimate),
        seeds (how many seeds have the cell). Only cells some seed has.
    """
    frames = [cells.dropna(subset=["estimate"]).assign(seed=seed) for seed, cells in study.cells_by_seed.items()]
    every = pd.concat(frames, ignore_index=True)
    keys = ["metric", "beta_eval", "model"]
    grouped = every.groupby(keys, sort=False)
    out = grouped.estimate.agg(estimate="mean", seed_min="min", seed_max="max", seeds="count").reset_index()
    single = grouped[["low", "high"]].first().reset_index()
    out = out.merge(single, on=keys)
    many = out.seeds > 1
    out["low"] = out.low.where(~many, out.seed_min)
    out["high"] = out.high.where(~many, out.seed_max)
    return out[[*keys, "estimate", "low", "high", "seeds"]]


def studies_versus_paper(studies: list[Table1Study], paper: pd.DataFrame | None = None) -> dict[str, pd.DataFrame]:
    """Study name -> its seed-mean cells beside the paper's (:func:`~prefstudy.evaluation.paper.versus_paper`)."""
    paper = paper_table1() if paper is None else paper
    return {s.name: versus_paper(seed_mean_cells(s), paper) for s in studies}


def study_claims(study: Table1Study) -> pd.DataFrame:
    """The paper's 63 claims read on each seed of the study, and across its seeds
    (:func:`~prefstudy.evaluation.seeds.claims_across_seeds`): a claim whose cells a seed lacks
    is ``not evaluated`` there, and across the seeds only the seeds that have both cells count."""
    claims = claims_across_seeds(study.cells_by_seed, paper_claims())
    seeds = [c for c in claims.columns if c.startswith("seed ")]

    def across(row) -> str:  # the seeds that trained both cells decide; none: not evaluated
        verdicts = {v for v in row[seeds] if v != "not evaluated"}
        return "not evaluated" if not verdicts else verdicts.pop() if len(verdicts) == 1 else "inconclusive"

    claims["across seeds"] = claims.apply(across, axis=1)
    return claims


def studies_table(studies: list[Table1Study]) -> pd.DataFrame:
    """One row per study: its seeds, the paper's models trained per seed, and its files."""
    return pd.DataFrame([{"study": s.name, "training seeds": ", ".join(map(str, s.cells_by_seed)),
                          "paper models trained (of 11)": ", ".join(f"{n} (seed {k})" for k, n in s.models_trained().items()),
                          "files": ", ".join(path for path, _ in s.files.values())} for s in studies]).set_index("study")


# The default run's three readings of the split (notebook 06), as committed.
DEFAULT_READINGS = {"pairs_and_preferences": "table1.csv", "pairs": "table1_pairs.csv", "examples": "table1_examples.csv"}


def default_readings(folder: Path) -> dict[str, pd.DataFrame]:
    """The default run's Table I under each reading of the split, from its committed CSVs."""
    return {reading: read_table1_csv(folder / name) for reading, name in DEFAULT_READINGS.items()}


def claim_counts(verdicts: dict[str, pd.Series]) -> pd.DataFrame:
    """How many of the paper's claims get each verdict, one column per reading (``verdicts``:
    reading -> one verdict per claim), with the paper's own table read the same way first."""
    claims = paper_claims()
    own = pd.Series([v for _, v in paper_support(claims, paper_table1())]).replace(
        {"supports": "holds", "does not support": "does not hold"})
    columns = {"the paper's own table": own, **verdicts}
    order = ["holds", "does not hold", "inconclusive", "not evaluated"]
    table = pd.DataFrame({name: v.value_counts() for name, v in columns.items()}).reindex(order).fillna(0).astype(int)
    return table[table.sum(axis=1) > 0].rename_axis(index="verdict")


def reading_verdicts(readings: dict[str, pd.DataFrame], studies: list[Table1Study]) -> dict[str, pd.Series]:
    """Reading or study name -> the verdict on each of the paper's claims (a study: across its seeds)."""
    claims = paper_claims()
    out = {name: evaluate_claims(cells, claims).verdict for name, cells in readings.items()}
    return out | {s.name: study_claims(s)["across seeds"] for s in studies}
