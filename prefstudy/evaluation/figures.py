"""Figures: the kitchen storyboard a user is shown in a query, and pool statistics.

Plot functions take data and return a matplotlib Figure; :func:`save_figure` writes it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..chain.artifacts import atomic_write_bytes, record_figure
from ..planning.kitchen import BOWL, FRIDGE, FRUIT, GOALS, OBJECT_START, POSITIONS, RECEPTACLES, START, is_fridge
from ..planning.trajectory import Trajectory


def save_figure(fig: Figure, path: Path) -> None:
    """Save a figure atomically (PNG, or PDF by suffix), with fixed metadata for stable bytes."""
    import io

    buffer = io.BytesIO()
    fmt = Path(path).suffix.lstrip(".")
    metadata = {"Software": None} if fmt == "png" else {"Creator": None, "Producer": None, "CreationDate": None}
    fig.savefig(buffer, format=fmt, dpi=110, bbox_inches="tight", metadata=metadata)
    atomic_write_bytes(Path(path), buffer.getvalue())
    record_figure(Path(path))


def _final_open(trajectory: Trajectory, receptacle: str) -> bool:
    fact = f"{'opened_fridge' if is_fridge(receptacle) else 'opened_cab'}({receptacle})"
    return fact in trajectory.steps[-1].state


# One colour per kind of action, the same in the map and in the list of steps.
ACTION_COLOURS = {"go to": "#5d6d7e", "open": "#d35400", "close": "#1f618d", "pick up": "#1e8449", "put": "#7d3c98"}
OBJECT_WORDS = {BOWL: "the bowl", FRUIT: "the apple"}


def place_words(location: str) -> str:
    """A receptacle, a goal or the start, as a participant reads it."""
    if location == FRIDGE:
        return "the fridge"
    if location.startswith("cab_push_point_"):
        return f"drawer {location.rsplit('_', 1)[1]}"
    if location in GOALS:
        return "the table"
    if location in OBJECT_WORDS:  # an object where it starts (it is only reached before it is picked)
        return f"{OBJECT_WORDS[location]} in {place_words(OBJECT_START[location])}"
    return "the start"


def step_words(action: tuple[str, tuple[str, ...]]) -> tuple[str, str]:
    """(kind, sentence) of one Habitat-vocabulary action: ``("open", "open the fridge")``."""
    name, args = action
    if name.startswith("nav"):
        return "go to", f"go to {place_words(args[0])}"
    if name.startswith(("open", "close")):
        kind = name.split("_")[0]
        return kind, f"{kind} {place_words(args[0])}"
    if name == "pick":
        return "pick up", f"pick up {OBJECT_WORDS.get(args[0], args[0])}"
    return "put", f"put {OBJECT_WORDS.get(args[0], args[0])} on the table"


def draw_storyboard(ax: plt.Axes, trajectory: Trajectory, title: str = "") -> None:
    """A trajectory as a participant reads it: the kitchen from above on the left (receptacles
    open, hatched, or closed at the end; the robot's path; each skill a numbered dot in its
    action's colour) and the numbered steps in words on the right, in the same colours."""
    ax.axis("off")
    kitchen = ax.inset_axes([0.0, 0.0, 0.5, 0.92])
    kitchen.add_patch(Rectangle((0.95, 0.15), 0.95, 0.8, color="#d9c3a5", zorder=0))
    kitchen.text(1.42, 0.05, "table", ha="center", va="top", fontsize=8)
    kitchen.add_patch(Rectangle((-1.55, 3.5), 2.15, 0.25, color="#bbbbbb", zorder=0))
    for r in RECEPTACLES:
        x, y = POSITIONS[r]
        w, h = (0.5, 0.6) if is_fridge(r) else (0.45, 0.2)
        opened = _final_open(trajectory, r)
        kitchen.add_patch(Rectangle((x - w / 2, y - h / 2 + (0.2 if is_fridge(r) else 0.1)), w, h,
                                    facecolor="#fbe3b0" if opened else "#a9c4dc", edgecolor="k",
                                    hatch="//" if opened else None, zorder=1))
        label = "fridge" if is_fridge(r) else r.rsplit("_", 1)[1]
        kitchen.text(x, y + (0.62 if is_fridge(r) else 0.34), label, ha="center", fontsize=8)
    path, dots, here = [POSITIONS[START]], [], START
    for i, step in enumerate(trajectory.steps, 1):
        kind, _ = step_words(step.action)
        if kind == "go to":
            here = step.action[1][0]
            path.append(POSITIONS[here])
        else:
            dots.append((i, kind, here))
    xy = np.array(path)
    kitchen.plot(xy[:, 0], xy[:, 1], "-", color="#c0392b", lw=1.2, alpha=0.7, zorder=2)
    kitchen.plot(*POSITIONS[START], "o", color="#c0392b", ms=7, zorder=3)
    kitchen.text(POSITIONS[START][0], POSITIONS[START][1] - 0.3, "start", ha="center", fontsize=8)
    seen: dict[str, int] = {}
    for i, kind, where in dots:  # the k-th skill at a place sits on a ring around it
        k = seen.get(where, 0)
        seen[where] = k + 1
        angle = -np.pi / 2 + k * np.pi / 4
        x, y = POSITIONS[where]
        kitchen.text(x + 0.32 * np.cos(angle), y - 0.25 + 0.32 * np.sin(angle), str(i), fontsize=7, ha="center",
                     va="center", color="white", fontweight="bold", zorder=5,
                     bbox={"boxstyle": "circle,pad=0.2", "fc": ACTION_COLOURS[kind], "ec": "none"})
    kitchen.set_xlim(-2.7, 2.1)
    kitchen.set_ylim(-0.2, 4.3)
    kitchen.set_aspect("equal")
    kitchen.set_xticks([])
    kitchen.set_yticks([])
    size = 9 if len(trajectory) <= 16 else 8 if len(trajectory) <= 22 else 6.5
    line = min(0.056, 0.9 / max(len(trajectory), 1))
    for i, step in enumerate(trajectory.steps, 1):
        kind, words = step_words(step.action)
        ax.text(0.53, 0.9 - (i - 1) * line, f"{i}. {words}", transform=ax.transAxes, fontsize=size, va="top",
                color=ACTION_COLOURS[kind], fontweight="bold" if kind != "go to" else "normal")
    ax.set_title(title, fontsize=12, fontweight="bold", loc="left")


def storyboard_figure(trajectories: list[Trajectory], titles: list[str]) -> Figure:
    """One storyboard per trajectory, two per row."""
    n = len(trajectories)
    cols = min(n, 2)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(6.4 * cols, 4.6 * rows), squeeze=False)
    for ax, trajectory, title in zip(axes.flat, trajectories, titles):
        draw_storyboard(ax, trajectory, title)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    return fig


def pool_histograms(lengths: np.ndarray, costs: np.ndarray, episodes: np.ndarray) -> Figure:
    """Histograms of trajectory length (skills) and path cost, by episode.

    Args:
        lengths: shape (T,). costs: shape (T,). episodes: shape (T,), episode names.
    """
    import seaborn as sns

    frame = pd.DataFrame({"skills": lengths, "path cost": costs, "episode": episodes})
    fig, axes = plt.subplots(1, 2, figsize=(9, 3))
    sns.histplot(frame, x="skills", hue="episode", multiple="stack", discrete=True, ax=axes[0])
    sns.histplot(frame, x="path cost", hue="episode", multiple="stack", bins=20, ax=axes[1])
    fig.tight_layout()
    return fig



def query_figure(queries: list[tuple[Trajectory, Trajectory, str]]) -> Figure:
    """Queries as a user sees them: per row, two storyboards side by side and the question."""
    fig, axes = plt.subplots(len(queries), 2, figsize=(12.8, 4.8 * len(queries)), squeeze=False)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.9, wspace=0.05, hspace=0.35)
    for row, (trajectory_a, trajectory_b, title) in zip(axes, queries):
        draw_storyboard(row[0], trajectory_a, "A")
        draw_storyboard(row[1], trajectory_b, "B")
        top = row[0].get_position().y1
        fig.text(0.5, top + 0.12 / len(queries), title, ha="center", fontsize=8)
    return fig


def choice_probability_figure(betas: tuple[float, ...], choice) -> Figure:
    """P(a), P(b), P(no preference) against cost_b - cost_a, one panel per beta (and
    noise-free), for a :class:`~prefstudy.data.users.ChoiceModel`."""
    from ..data.users import CHOICE_NAMES

    diff = np.linspace(-2.5, 2.5, 501)
    levels = (None, *betas)
    fig, axes = plt.subplots(1, len(levels), figsize=(2.6 * len(levels), 2.4), sharey=True)
    for ax, beta in zip(np.atleast_1d(axes), levels):
        probs = choice.probabilities(np.zeros_like(diff), diff, beta)
        for k, name in enumerate(CHOICE_NAMES):
            ax.plot(diff, probs[:, k], label=name)
        ax.set_title("noise-free" if beta is None else f"β = {beta:g}", fontsize=9)
        ax.set_xlabel("cost(b) − cost(a)")
    np.atleast_1d(axes)[0].set_ylabel("probability")
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def group_size_figure(sizes: dict[str, np.ndarray]) -> Figure:
    """Distribution of |C_m| per noise level (1: the PMF target is one-hot).

    Args:
        sizes: noise level -> shape (M,) group size of each training example.
    """
    fig, ax = plt.subplots(figsize=(5.5, 2.8))
    top = max(int(s.max()) for s in sizes.values())
    bins = np.arange(0.5, top + 1.5)
    for label, s in sizes.items():
        ax.hist(s, bins=bins, histtype="step", lw=1.5, label=f"β={label}", density=True)
    ax.set_yscale("log")
    ax.set_xlabel("|C_m| (examples with the identical query sequence)")
    ax.set_ylabel("fraction of examples")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def pmf_figure(heads: list[np.ndarray], head_names: list[str], value_names: list[tuple[str, ...]], titles: list[str]) -> Figure:
    """Bar plots of a few examples' PMF targets, one row per example, one panel per head.

    Args:
        heads: N arrays, array n of shape (E, |P^n|).
    """
    examples = len(heads[0])
    fig, axes = plt.subplots(examples, len(heads), figsize=(3 * len(heads), 1.9 * examples), squeeze=False)
    for e in range(examples):
        for n, head in enumerate(heads):
            ax = axes[e, n]
            ax.bar(range(len(value_names[n])), head[e], color="#4c72b0")
            ax.set_ylim(0, 1)
            ax.set_xticks(range(len(value_names[n])), value_names[n], fontsize=6)
            if e == 0:
                ax.set_title(head_names[n], fontsize=8)
        axes[e, 0].set_ylabel(titles[e], fontsize=7)
    fig.tight_layout()
    return fig


def loss_curve_figure(histories: dict[str, pd.DataFrame], best: str) -> Figure:
    """Training loss (weighted) and sampled validation loss per evaluation, one line per grid point."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 2.8))
    for tag, history in histories.items():
        style = "-" if tag == best else ":"
        axes[0].plot(history["epoch"], history["train_loss"], style, label=tag)
        axes[1].plot(history["epoch"], history["val_loss"], style, label=tag)
    axes[0].set_title("training loss (uncertainty-weighted)", fontsize=9)
    axes[1].set_title("validation loss (5% samples, sum of head KLs)", fontsize=9)
    for ax in axes:
        ax.set_xlabel("epoch")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def calibration_figure(fits: dict[str, dict], target: dict[tuple[str, str], float], adopted_kind: str) -> Figure:
    """PR's TPR and AOR against kappa per beta, the paper's values, the fitted kappa, and the
    residuals at the fit: one row per choice model."""
    colours = {"10": "tab:blue", "1": "tab:orange", "0.5": "tab:green"}
    fig, axes = plt.subplots(len(fits), 3, figsize=(12, 3.1 * len(fits)), squeeze=False)
    for row, (kind, fit) in zip(axes, fits.items()):
        curve = pd.DataFrame(fit["curve"])
        for ax, metric in zip(row[:2], ("TPR", "AOR")):
            for beta, part in curve.groupby("beta_eval", sort=False):
                colour = colours.get(beta, "grey")
                ax.plot(part.kappa, part[metric], color=colour, label=f"ours, β = {beta}")
                ax.axhline(target[(metric, beta)], color=colour, ls="--", lw=1)
            ax.axvline(fit["kappa"], color="black", lw=1)
            ax.set_xscale("log")
            ax.set_xlabel("κ (cost scale)")
            ax.set_ylabel(f"PR {metric}")
            ax.set_title(f"{kind}{' (adopted)' if kind == adopted_kind else ''}: κ = {fit['kappa']:.3g}", fontsize=9)
        row[0].legend(fontsize=7, title="dashed: the paper", title_fontsize=7)
        names = list(fit["residuals"])
        row[2].barh(names, [fit["residuals"][n] for n in names], color="grey")
        row[2].axvline(0, color="black", lw=0.8)
        for x in (-0.03, 0.03):
            row[2].axvline(x, color="red", ls=":", lw=0.8)
        row[2].set_xlabel("ours − paper at the fitted κ")
        row[2].set_title(f"residuals (sum of squares {fit['loss']:.4f})", fontsize=9)
    fig.tight_layout()
    return fig


def active_query_figure(curves: pd.DataFrame, metric: str = "TPR") -> Figure:
    """``metric`` against the number of queries, one panel per users' beta (assumed = true),
    one line per strategy with its 95% bootstrap band over sessions."""
    part = curves[(curves.metric == metric) & (curves.beta == curves.assumed)]
    levels = list(dict.fromkeys(part.beta))
    fig, axes = plt.subplots(1, len(levels), figsize=(3.3 * len(levels), 3.0), sharey=True)
    for ax, beta in zip(np.atleast_1d(axes), levels):
        for strategy, group in part[part.beta == beta].groupby("strategy", sort=False):
            ax.plot(group.queries, group.estimate, marker="o", ms=3, label=strategy.replace("_", " "))
            ax.fill_between(group.queries, group.low, group.high, alpha=0.2)
        ax.set_title("noise-free users" if beta == "none" else f"users at β = {beta}", fontsize=9)
        ax.set_xlabel("queries asked")
        ax.set_xticks(range(1, int(part.queries.max()) + 1))
    np.atleast_1d(axes)[0].set_ylabel(f"{metric} of the posterior's MAP")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def regret_figure(normalised: dict[tuple[str, str], np.ndarray], predictors: list[str]) -> Figure:
    """Distributions of normalised regret (one box per predictor, one panel per beta_eval),
    every user in every episode; the diamond is the mean."""
    betas = list(dict.fromkeys(b for _, b in normalised))
    fig, axes = plt.subplots(1, len(betas), figsize=(4.2 * len(betas), 0.45 * len(predictors) + 1.6), sharey=True)
    for ax, beta in zip(np.atleast_1d(axes), betas):
        data = [normalised[(p, beta)] for p in predictors]
        ax.boxplot(data, vert=False, widths=0.6, showfliers=False, showmeans=True,
                   meanprops={"marker": "D", "markerfacecolor": "black", "markeredgecolor": "black", "markersize": 4})
        ax.set_title(f"users at β = {'∅' if beta == 'none' else beta}")
        ax.set_xlabel("normalised regret")
        ax.set_xlim(-0.02, 1.02)
        ax.grid(axis="x", alpha=0.3)
    np.atleast_1d(axes)[0].set_yticks(range(1, len(predictors) + 1), predictors)
    np.atleast_1d(axes)[0].invert_yaxis()
    fig.tight_layout()
    return fig
