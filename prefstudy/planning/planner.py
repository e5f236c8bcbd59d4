"""Planner adapters: top-k planning on compiled classical PDDL.

SymK (PyPI ``up-symk``) is called as a binary on PDDL files; going through
unified-planning's AnytimePlanner would add about 20 ms a plan. Another planner (OPTIC, for
example) plugs in by implementing :class:`Planner`; only tested adapters ship.

Results are cached on disk by a hash of the compiled PDDL, ``k`` and the planner, so an
interrupted pool resumes where it stopped. An entry records the compiled problem's hash and the
planner's version it was made for, and is verified against both when read (and for plans a
top-k planner cannot give: repeated plans, costs out of order): an entry copied from another
problem, made by another planner version, or edited and re-signed is planned again. An entry of
fewer than k plans is planned again too (cut and re-signed, it passes every other check);
``reuse=False`` (``run --force``) reads no entry at all.

Each planner run works in a temporary folder named after its process
(``prefstudy-symk-<pid>-*``); the folders of processes that no longer run (a kernel killed
mid-plan) are removed by the next :func:`solve_all`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

from ..core.artifacts import atomic_write_text
from .compile import PlanningTask

GroundAction = tuple[str, tuple[str, ...]]


@dataclass(frozen=True)
class PlannerResult:
    """What one planner run gave.

    Attributes:
        label: the task's label (``ep00/p03``).
        plans: the plans found, best first, each a tuple of ground actions.
        costs: the planner's cost of each plan (integer units).
        error: ``None`` on success, else a one-line reason and the planner's stderr tail.
    """

    label: str
    plans: tuple[tuple[GroundAction, ...], ...]
    costs: tuple[int, ...]
    error: str | None = None


class Planner(Protocol):
    name: str
    version: str  # what produced a cached entry: another version's entries are planned again

    def solve(self, task: PlanningTask, k: int, timeout_s: float) -> PlannerResult: ...


def parse_plan(text: str, source: str = "plan") -> tuple[tuple[GroundAction, ...], int | None]:
    """Parse a Fast Downward plan file: one ``(action arg ...)`` a line, ``; cost = N`` at the end.

    Raises:
        ValueError: naming the source and the malformed line.
    """
    actions: list[GroundAction] = []
    cost = None
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith(";"):
            if "cost =" in line:
                cost = int(line.split("cost =")[1].split()[0])
            continue
        if not (line.startswith("(") and line.endswith(")")) or len(line[1:-1].split()) == 0:
            raise ValueError(f"{source}: line {number} is not a PDDL action: {raw!r}")
        name, *args = line[1:-1].split()
        actions.append((name.lower(), tuple(a.lower() for a in args)))
    return tuple(actions), cost


def _symk_driver() -> Path:
    import up_symk

    return Path(up_symk.__file__).parent / "symk" / "fast-downward.py"


class SymKPlanner:
    """SymK's bidirectional symbolic top-k search for loopless plans (``simple=true``).

    Which of several equal-cost plans SymK reports first varies from run to run, so the k
    plans are made canonical: SymK is asked for more plans until every plan as cheap as the
    k-th is known, and the k first in (cost, text) order are kept.
    """

    name = "symk"
    max_plans = 4096

    @property
    def version(self) -> str:
        return symk_version()

    def solve(self, task: PlanningTask, k: int, timeout_s: float) -> PlannerResult:
        wanted = 8 * k + 8  # enumerating extra plans is cheap next to the search itself
        while True:
            result = self._run(task, wanted, timeout_s)
            if result.error or len(result.plans) < wanted or result.costs[-1] > result.costs[k - 1]:
                break
            if wanted >= self.max_plans:
                return PlannerResult(task.label, (), (), f"more than {self.max_plans} plans tie at cost {result.costs[k - 1]}; raise planner.cost_scale")
            wanted = min(4 * wanted, self.max_plans)
        if result.error:
            return result
        bound = result.costs[min(k, len(result.costs)) - 1]
        ranked = sorted((c, plan) for c, plan in zip(result.costs, result.plans) if c <= bound)[:k]
        return PlannerResult(task.label, tuple(p for _, p in ranked), tuple(c for c, _ in ranked))

    def _run(self, task: PlanningTask, k: int, timeout_s: float) -> PlannerResult:
        search = f"symk_bd(simple=true,plan_selection=top_k(num_plans={k}))"
        with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}-") as tmp:
            folder = Path(tmp)
            (folder / "domain.pddl").write_text(task.domain)
            (folder / "problem.pddl").write_text(task.problem)
            command = [sys.executable, str(_symk_driver()), "--plan-file", str(folder / "plan"),
                       str(folder / "domain.pddl"), str(folder / "problem.pddl"), "--search", search]
            try:
                # The translator is Python: fix its hash seed, or set iteration order (and with it
                # the choice among equal-cost plans) changes from run to run.
                env = {**os.environ, "PYTHONHASHSEED": "0"}
                run = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=timeout_s, env=env)
            except subprocess.TimeoutExpired as expired:
                tail = (expired.stdout or b"")[-400:] if isinstance(expired.stdout, bytes) else (expired.stdout or "")[-400:]
                return PlannerResult(task.label, (), (), f"timeout after {timeout_s:g} s; log tail: {tail!r}")
            files = sorted(folder.glob("plan.*"), key=lambda p: int(p.suffix[1:]))
            if not files and (folder / "plan").exists():
                files = [folder / "plan"]
            # 10/11: proved unsolvable; SymK's complete search also exits 12 when it finds no plan
            if run.returncode in (10, 11) or (run.returncode == 12 and not files):
                return PlannerResult(task.label, (), (), "unsolvable: the planner proved the goal unreachable")
            if run.returncode != 0 or not files:
                tail = (run.stderr or run.stdout)[-400:].strip().replace("\n", " | ")
                return PlannerResult(task.label, (), (), f"SymK exit code {run.returncode}, no plan; tail: {tail}")
            plans, costs = [], []
            for f in files:
                actions, cost = parse_plan(f.read_text(), f"{task.label}/{f.name}")
                plans.append(actions)
                costs.append(cost if cost is not None else -1)
        return PlannerResult(task.label, tuple(plans), tuple(costs))


PLANNERS: dict[str, Callable[[], Planner]] = {"symk": SymKPlanner}
TEMP_PREFIX = "prefstudy-symk-"
# bump when SymKPlanner's own handling of SymK's plans changes (the canonical k plans)
ADAPTER_VERSION = "2"
STALE_LEGACY_TEMP_S = 3600.0  # a temp folder of the old unnamed form, untouched this long, is a leftover


@functools.cache
def symk_version() -> str:
    """The SymK adapter's version: the installed ``up-symk`` distribution and the adapter's own."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        installed = version("up-symk")
    except PackageNotFoundError:
        installed = "unknown"
    return f"up-symk {installed}, adapter {ADAPTER_VERSION}"


def _pid_alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def remove_stale_temp_folders(root: Path | None = None) -> list[Path]:
    """Remove the planner temp folders (``prefstudy-symk-<pid>-*``) of processes that no
    longer run, so that a planner killed mid-run (``kill -9``, the OOM killer) leaves nothing
    behind after the next run; folders of running processes are left alone. Returns those removed."""
    import time

    root = Path(tempfile.gettempdir() if root is None else root)
    removed = []
    for folder in root.glob(f"{TEMP_PREFIX}*"):
        match = re.fullmatch(rf"{re.escape(TEMP_PREFIX)}(\d+)-.*", folder.name)
        try:
            if match is not None:
                stale = not _pid_alive(int(match.group(1)))
            else:  # made before the folders carried their process's id
                stale = time.time() - folder.stat().st_mtime > STALE_LEGACY_TEMP_S
        except OSError:
            continue
        if stale and folder.is_dir():
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def task_hash(task: PlanningTask, k: int, planner: str) -> str:
    digest = hashlib.sha256()
    for part in (planner, str(k), task.domain, task.problem):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:24]


CACHE_FORMAT = 2  # entries carry the problem's hash and the planner's version


def _payload_hash(data: dict) -> str:
    keys = ("format", "task", "planner", "k", "costs", "plans")
    return hashlib.sha256(json.dumps({key: data.get(key) for key in keys}, sort_keys=True).encode()).hexdigest()


def _result_to_json(result: PlannerResult, task_key: str, planner_version: str, k: int) -> str:
    data = {"format": CACHE_FORMAT, "task": task_key, "planner": planner_version, "k": k, "label": result.label,
            "costs": list(result.costs), "plans": [[[n, list(a)] for n, a in plan] for plan in result.plans]}
    return json.dumps({**data, "sha256": _payload_hash(data)})


def _result_from_json(text: str, label: str, task_key: str, planner_version: str, k: int) -> PlannerResult:
    """A cached result, verified against the problem and planner it is read for.

    Raises:
        KeyError: naming the first check the entry fails (the caller plans it again): its own
            hash, the compiled problem's hash, the planner's version, ``k``, plans a top-k
            planner cannot give (more than k, repeated, costs out of order), or fewer than k
            plans (which only planning again can tell from an entry cut and re-signed).
    """
    data = json.loads(text)
    for key, wanted in (("format", CACHE_FORMAT), ("sha256", _payload_hash(data)), ("task", task_key),
                        ("planner", planner_version), ("k", k)):
        if data.get(key) != wanted:
            raise KeyError(key)
    plans = tuple(tuple((n, tuple(a)) for n, a in plan) for plan in data["plans"])
    costs = tuple(int(c) for c in data["costs"])
    if len(plans) != len(costs) or not 0 < len(plans) <= k:
        raise KeyError("plans")
    # an entry cut to its first plans and re-signed passes every check above, and a top-k planner
    # may find fewer than k plans, so fewer than k is not trusted from the cache: planned again
    # (none of the smoke's or default's problems has fewer than k plans)
    if len(plans) < k:
        raise KeyError("fewer than k plans")
    if len(set(plans)) != len(plans):
        raise KeyError("plans repeat")
    if list(costs) != sorted(costs):
        raise KeyError("costs out of order")
    return PlannerResult(label, plans, costs)


def cache_path(cache_dir: Path, task: PlanningTask, k: int, planner: Planner) -> Path:
    """Where ``task``'s entry lies in the planner cache."""
    return cache_dir / f"{task_hash(task, k, planner.name)}.json"


def solve_all(
    tasks: list[PlanningTask],
    planner: Planner,
    k: int,
    timeout_s: float,
    workers: int,
    cache_dir: Path | None = None,
    progress: Callable[[PlannerResult], None] | None = None,
    reuse: bool = True,
) -> list[PlannerResult]:
    """Solve every task (in parallel threads, each running a planner process).

    Successful results are cached under ``cache_dir`` as soon as they arrive, so a failure
    or an interruption loses no plan already found. Failures are returned, not raised.
    ``reuse`` False reads no entry (every task is planned, and its entry written anew): an entry
    that passes every check may still lack a plan (one cut off and re-signed), which only
    planning again finds.
    """
    remove_stale_temp_folders()
    version = getattr(planner, "version", planner.name)  # a planner without versions: its name

    def one(task: PlanningTask) -> PlannerResult:
        key = task_hash(task, k, planner.name)
        path = cache_path(cache_dir, task, k, planner) if cache_dir else None
        if reuse and path is not None and path.exists():
            try:
                return _result_from_json(path.read_text(), task.label, key, version, k)
            except (json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError):
                pass  # a damaged, edited, foreign or outdated entry is planned again (and rewritten)
        result = planner.solve(task, k, timeout_s)
        if path is not None and result.error is None:
            atomic_write_text(path, _result_to_json(result, key, version, k))
        return result

    results: list[PlannerResult] = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for result in pool.map(one, tasks):
            results.append(result)
            if progress:
                progress(result)
    return results
