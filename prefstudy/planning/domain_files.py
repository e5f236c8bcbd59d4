"""Stage 01's artifacts: PDDL3 and compiled PDDL files for every episode and preference, and
the tables notebook 01 shows."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..core.artifacts import atomic_write_json, atomic_write_text
from ..core.config import StudyConfig
from ..core.errors import ArtifactError, ConfigError
from .compile import PlanningTask, pddl3_task, planning_task, soft_goals, study_episodes
from .kitchen import (
    GOALS,
    OBJECTS,
    POSITIONS,
    RECEPTACLES,
    START,
    Episode,
    habitat_name,
    habitat_solution,
    is_fridge,
)
from .preferences import preference_space
from .trajectory import ground_for_pddl, replay
from .validate import UPValidator


def layout_table() -> pd.DataFrame:
    """Entities, their Habitat names, types and assumed positions."""
    rows = []
    for name, (x, y) in POSITIONS.items():
        kind = ("fridge" if is_fridge(name) else "drawer") if name in RECEPTACLES else (
            "object" if name in OBJECTS else "goal" if name in GOALS else "robot start" if name == START else "?")
        rows.append({"entity": name, "habitat": habitat_name(name), "kind": kind, "x (m)": x, "y (m)": y})
    return pd.DataFrame(rows)


def episode_table(config: StudyConfig) -> pd.DataFrame:
    return pd.DataFrame(
        [{"episode": e.name, "initially open": ", ".join(e.initially_open) or "(none)"} for e in study_episodes(config)]
    )


def soft_goal_table(config: StudyConfig, episode: Episode, preference: int) -> pd.DataFrame:
    """The soft goals standing for one preference: PDDL3 form, compiled literal and weight.

    Raises:
        ConfigError: when ``preference`` (notebook 01's ``example_preference``) is no preference id.
    """
    space = preference_space(config)
    if not (isinstance(preference, int) and 0 <= preference < space.size):
        raise ConfigError(f"notebook parameter 'example_preference': {preference!r} is not a preference id; give 0 to {space.size - 1}")
    goals = soft_goals(episode, space, preference, config.planner)
    return pd.DataFrame([{"soft goal": g.name, "PDDL3": g.pddl3, "compiled literal": g.literal, "weight": g.weight} for g in goals])


def habitat_solution_check(config: StudyConfig) -> pd.DataFrame:
    """Habitat's 11-skill solution on episode 0 (all closed): replayed by the simulator and
    validated by unified-planning on the classical problem."""
    episode = Episode("habitat", ())
    actions = habitat_solution()
    trajectory = replay(episode, actions, "Habitat's solution")
    task = planning_task(episode, preference_space(config), -1, config.planner)
    UPValidator(task.domain, task.problem, "habitat episode").validate(ground_for_pddl(episode, actions), "Habitat's solution")
    return pd.DataFrame(
        [{"step": i + 1, "skill": s.action[0], "args": ", ".join(habitat_name(a) for a in s.action[1]), "cost": round(s.cost, 3)}
         for i, s in enumerate(trajectory.steps)]
    )


def write_pddl_files(folder: Path, config: StudyConfig) -> list[str]:
    """Write every episode's PDDL3 and compiled problems, and ``tasks.json`` indexing them.

    Returns:
        The file names written, relative to ``folder``.
    """
    space = preference_space(config)
    files: list[str] = []
    tasks = []

    def put(name: str, text: str) -> str:
        atomic_write_text(folder / name, text)
        files.append(name)
        return name

    put("pddl3/domain.pddl", pddl3_task(Episode("ep", ()), space, 0, config.planner)[0])
    for episode in study_episodes(config):
        for p in range(-1, space.size):
            tag = "base" if p < 0 else f"p{p:02d}"
            task = planning_task(episode, space, p, config.planner)
            entry = {"episode": episode.name, "initially_open": list(episode.initially_open), "preference": p,
                     "domain": put(f"classical/{episode.name}/{tag}_domain.pddl", task.domain),
                     "problem": put(f"classical/{episode.name}/{tag}_problem.pddl", task.problem)}
            if p >= 0:
                entry["pddl3_problem"] = put(f"pddl3/{episode.name}/{tag}.pddl", pddl3_task(episode, space, p, config.planner)[1])
            tasks.append(entry)
    atomic_write_json(folder / "tasks.json", tasks)
    files.append("tasks.json")
    return files


def load_planning_tasks(folder: Path) -> list[PlanningTask]:
    """Read stage 01's compiled tasks (episode-major, base task first).

    Raises:
        ArtifactError: naming the file when the index or a PDDL file is missing or malformed.
    """
    index = Path(folder) / "tasks.json"
    try:
        entries = json.loads(index.read_text())
        return [
            PlanningTask(Episode(e["episode"], tuple(e["initially_open"])), int(e["preference"]),
                         (Path(folder) / e["domain"]).read_text(), (Path(folder) / e["problem"]).read_text())
            for e in entries
        ]
    except FileNotFoundError as error:
        # the folder is data/<study>/01_pddl_domain/: the study names its config
        raise ArtifactError(f"{error.filename}: missing; rerun stage 01: python -m prefstudy run "
                            f"--config configs/{Path(folder).resolve().parent.name}.yaml --to 01 --force") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ArtifactError(f"{index}: malformed task index ({error}); rerun stage 01 with --force") from None


def pddl_excerpt(text: str, marker: str, limit: int = 1500) -> str:
    """``text`` from ``marker`` to the end of the expression that encloses it, cut at an
    s-expression boundary within ``limit`` characters, with how many sibling expressions were
    left out.

    The cut is after the last expression, at the outermost depth that closes within the
    limit, that fits; "… N more" counts that depth's expressions after it, up to the end of
    their enclosing expression.
    """
    segment = text[text.index(marker):]
    depth, closings = 0, []  # (position after ')', depth it returns to)
    for i, char in enumerate(segment):
        if char == "(":
            depth += 1
        elif char == ")":
            depth -= 1
            if depth < 0:  # the enclosing expression ends
                break
            closings.append((i + 1, depth))
    if len(segment) <= limit or not closings or closings[-1][0] <= limit:
        return segment[: closings[-1][0]] if closings else segment
    levels = sorted({d for p, d in closings if p <= limit and d >= 0})
    if not levels:
        return segment[:limit]
    level = levels[0]
    cut = max(p for p, d in closings if p <= limit and d == level)
    rest = 0
    for p, d in closings:
        if p <= cut:
            continue
        if d < level:
            break
        rest += d == level
    return segment[:cut] + (f"\n  … {rest} more" if rest else "")
