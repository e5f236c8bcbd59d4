"""The query page's drawings: storyboards and the experimenter's chart, as SVG bytes.

Everything is drawn with matplotlib's object API (:func:`prefstudy.evaluation.storyboard.figure_svg`):
no pyplot, so nothing is registered with a pyplot state that the kernel would display, and
the SVG of a query is a pure function of the query, whatever else the process draws.

Being a pure function, a storyboard is drawn once for every kernel of a page server: the
:class:`StoryboardCache` on disk (``data/<study>/storyboards/``), which ``sessions serve``
fills for the session's episode before the first visitor (:func:`predraw_storyboards`). A
click then reads two files instead of drawing for 0.4 s, which is what lets twenty
participants share two cores.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.artifacts import atomic_write_bytes


@dataclass(frozen=True)
class StoryboardKey:
    """What one storyboard file is: the trajectory it shows (the SHA-256 of its steps), its title,
    the height it is drawn at (``longest``: the steps of the taller plan of its pair) and the
    drawing code it was drawn by (:func:`drawing_sources` and matplotlib's version, hashed)."""

    trajectory: str
    title: str
    longest: int
    drawing: str

    def line(self) -> bytes:
        """The key as the file's first line (JSON, sorted keys)."""
        return json.dumps(dataclasses.asdict(self), sort_keys=True, ensure_ascii=True).encode()

    @property
    def name(self) -> str:
        """The file's name (without ``.svg``): a hash of :meth:`line`."""
        return hashlib.sha256(self.line()).hexdigest()[:32]


class StoryboardCache:
    """Storyboard SVGs in a folder, shared by every process that draws the same pool: one file per
    :class:`StoryboardKey`, named by a hash of it. Each file holds its key, its SVG's SHA-256 and
    the SVG; a read checks all three, so that a torn or altered file, or one copied over another
    storyboard's name (whole, but of another trajectory, title or height), is drawn again, never
    shown.

    Args:
        folder: where the files live (created when the first is written).
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._code = _drawing_code_digest()

    def entry(self, trajectory, title: str, longest: int) -> StoryboardKey:
        """The key of one storyboard: ``trajectory`` drawn under ``title``, at the height of a plan
        of ``longest`` steps (the taller plan of its pair sets the height)."""
        return StoryboardKey(hashlib.sha256(repr(trajectory).encode()).hexdigest(), str(title), int(longest), self._code)

    def key(self, trajectory, title: str, longest: int) -> str:
        """The file name (without ``.svg``) of one storyboard (see :meth:`entry`)."""
        return self.entry(trajectory, title, longest).name

    def read(self, key: StoryboardKey | str) -> bytes | None:
        """The SVG of ``key`` (a key, or a file name from :meth:`key`); None when it was not drawn
        yet, when its file holds another key than its name's, or when its SVG does not match its hash."""
        name = key.name if isinstance(key, StoryboardKey) else str(key)
        try:
            data = (self.folder / f"{name}.svg").read_bytes()
        except OSError:
            return None
        held, _, rest = data.partition(b"\n")
        digest, _, svg = rest.partition(b"\n")
        if isinstance(key, StoryboardKey) and held != key.line():
            return None
        if hashlib.sha256(held).hexdigest()[:32] != name:  # a file copied over another storyboard's name
            return None
        return svg if digest.decode("ascii", "replace") == hashlib.sha256(svg).hexdigest() else None

    def write(self, key: StoryboardKey, svg: bytes) -> None:
        """Store an SVG under its key (atomically: a reader sees the old file, the new one, or none)."""
        atomic_write_bytes(self.folder / f"{key.name}.svg", key.line() + b"\n" + hashlib.sha256(svg).hexdigest().encode() + b"\n" + svg)


def drawing_sources() -> list[Path]:
    """The modules a storyboard's pixels come from: this one and the evaluation's drawing code."""
    package = Path(__file__).resolve().parents[1]
    return [Path(__file__).resolve(), package / "evaluation" / "storyboard.py", package / "evaluation" / "kitchen_map.py"]


def _drawing_code_digest() -> str:
    digest = hashlib.sha256(importlib.metadata.version("matplotlib").encode())
    for path in drawing_sources():
        digest.update(path.read_bytes())
    return digest.hexdigest()


class Drawings:
    """The page's drawings, made on one worker thread, so that the page's first screen does not
    wait for matplotlib's import and the page can draw the next screen's storyboards while the
    participant reads this one.

    Args:
        pool: the trajectory pool the storyboards show.
        cache: where storyboards drawn before (by any process) are read and new ones kept; None: none.
    """

    def __init__(self, pool, cache: StoryboardCache | None = None) -> None:
        self._pool = pool
        self._cache = cache
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="drawings")
        self._ahead: dict[tuple, Future] = {}

    def _storyboards(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> list[bytes]:
        return cached_storyboards(self._pool, ids, titles, self._cache)

    def prepare(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> tuple:
        """Start drawing these storyboards (one SVG per trajectory) for a later :meth:`storyboards`;
        returns the drawing's key."""
        key = (tuple(int(i) for i in ids), tuple(titles))
        if key not in self._ahead:
            self._ahead[key] = self._worker.submit(self._storyboards, *key)
        return key

    def storyboards(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> list[bytes]:
        """Storyboards at one height and scale (the taller plan sets it), one SVG each; waits for
        them if :meth:`prepare` started them, and re-raises a drawing's error."""
        return self._ahead.pop(self.prepare(ids, titles)).result()

    def figure(self, make: Callable[[], bytes]) -> bytes:
        """``make()`` (SVG bytes) run on the worker thread."""
        return self._worker.submit(make).result()


def storyboards_svg(pool, ids: tuple[int, ...], titles: tuple[str, ...]) -> list[bytes]:
    """One SVG per trajectory of ``ids``, every one at the taller plan's height and scale (so that
    A and B, drawn apart, compare at one scale).

    Args:
        pool: the trajectory pool. ids: trajectory ids. titles: one title each.
    """
    from ..evaluation.storyboard import storyboard_height, storyboard_svg

    shown = [pool.trajectories[i] for i in ids]
    height = storyboard_height(shown)
    return [storyboard_svg([t], [title], height) for t, title in zip(shown, titles)]


def _cache_keys(pool, ids: tuple[int, ...], titles: tuple[str, ...], cache: StoryboardCache) -> list[StoryboardKey]:
    shown = [pool.trajectories[i] for i in ids]
    longest = max(len(t) for t in shown)
    return [cache.entry(t, title, longest) for t, title in zip(shown, titles)]


def cached_storyboards(pool, ids: tuple[int, ...], titles: tuple[str, ...], cache: StoryboardCache | None) -> list[bytes]:
    """:func:`storyboards_svg`, read from ``cache`` where it has them all (else drawn at the
    pair's height, and the missing ones kept)."""
    if cache is None:
        return storyboards_svg(pool, ids, titles)
    keys = _cache_keys(pool, ids, titles, cache)
    found = [cache.read(key) for key in keys]
    if all(svg is not None for svg in found):
        return found
    drawn = storyboards_svg(pool, ids, titles)
    for key, svg, old in zip(keys, drawn, found):
        if old is None:
            cache.write(key, svg)
    return drawn


def page_storyboards(pool, candidates, episode: int, example: tuple[int, int] | None) -> list[tuple[tuple[int, ...], tuple[str, ...]]]:
    """Every (ids, titles) the page can show for ``episode``: each test pair in both orders as
    A and B, the instructions' example, and the reveal's plan for every preference."""
    from .page_text import EXAMPLE_TITLES, REVEAL_TITLE

    shown = [((int(a), int(b)), ("A", "B")) for pair in candidates.pairs[candidates.episode == episode] for a, b in (pair, pair[::-1])]
    shown += [] if example is None else [(tuple(example), EXAMPLE_TITLES)]
    shown += [((int(plan),), (REVEAL_TITLE,)) for plan in sorted(set(pool.optimal[episode]))]
    return shown


def predraw_storyboards(pool, shown: Iterable[tuple[tuple[int, ...], tuple[str, ...]]], cache: StoryboardCache,
                        workers: int | None = None) -> int:
    """Draw into ``cache`` every storyboard of ``shown`` that it lacks, on ``workers`` processes
    (default: every core); returns how many of ``shown`` had to be drawn."""
    missing = [(ids, titles) for ids, titles in dict.fromkeys(shown)
               if any(cache.read(key) is None for key in _cache_keys(pool, ids, titles, cache))]
    count = min(workers or os.cpu_count() or 1, len(missing))
    if count:
        # spawned, not forked: the caller may hold threads (a kernel's drawing thread, a model's
        # handover) whose locks a forked child would inherit taken
        with ProcessPoolExecutor(max_workers=count, mp_context=multiprocessing.get_context("spawn")) as processes:
            list(processes.map(_draw_into, [pool] * count, [missing[k::count] for k in range(count)], [cache.folder] * count))
    return len(missing)


def _draw_into(pool, shown: list[tuple[tuple[int, ...], tuple[str, ...]]], folder: Path) -> None:
    cache = StoryboardCache(folder)
    for ids, titles in shown:
        cached_storyboards(pool, ids, titles, cache)


def marginal_svg(heads: list[np.ndarray], space, model_marginals: list[np.ndarray] | None = None) -> bytes:
    """The experimenter's chart: one bar chart per sub-preference of the exact posterior's
    marginal (and a learned model's, as diamonds), stacked for a side panel.

    Args:
        heads: N arrays, array n of shape (|P^n|,).
        space: the preference space (names and values).
        model_marginals: N arrays of the same shapes, or None.
    """
    from ..evaluation.storyboard import figure_svg

    subs = space.sub_preferences

    def draw(fig) -> None:
        axes = np.atleast_1d(fig.subplots(len(subs), 1))
        for n, (ax, sub) in enumerate(zip(axes, subs)):
            ax.barh(range(len(sub.values)), heads[n], color="#2e86c1", label="exact posterior")
            if model_marginals is not None:
                ax.scatter(model_marginals[n], range(len(sub.values)), color="k", marker="D", zorder=3, label="learned model")
            ax.set_yticks(range(len(sub.values)), [v.replace("_", " ") for v in sub.values], fontsize=8)
            ax.set_xlim(0, 1)
            ax.tick_params(axis="x", labelsize=7)
            ax.set_title(sub.name.replace("_", " "), fontsize=9)
        axes[0].legend(fontsize=7, loc="lower right")
        fig.tight_layout()

    return figure_svg(draw, (3.4, 1.25 * len(subs) + 0.3))
