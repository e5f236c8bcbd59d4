"""The query page's drawings: storyboards and the experimenter's chart, as SVG bytes.

Everything is drawn with matplotlib's object API (:func:`prefstudy.evaluation.storyboard.figure_svg`):
no pyplot, so nothing is registered with a pyplot state that the kernel would display, and
the SVG of a query is a pure function of the query, whatever else the process draws.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np


class Drawings:
    """The page's drawings, made on one worker thread, so that the page's first screen does not
    wait for matplotlib's import and the page can draw the next screen's storyboards while the
    participant reads this one.

    Args:
        pool: the trajectory pool the storyboards show.
    """

    def __init__(self, pool) -> None:
        self._pool = pool
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="drawings")
        self._ahead: dict[tuple, Future] = {}

    def _storyboards(self, ids: tuple[int, ...], titles: tuple[str, ...]) -> list[bytes]:
        return storyboards_svg(self._pool, ids, titles)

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
