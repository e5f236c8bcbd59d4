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

from .artifacts import atomic_write_bytes, record_figure
from .kitchen import GOALS, POSITIONS, RECEPTACLES, START, habitat_name, is_fridge
from .trajectory import Trajectory

SKILL_LETTER = {"pick": "P", "place": "L", "open": "O", "close": "C"}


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


def draw_storyboard(ax: plt.Axes, trajectory: Trajectory, title: str = "") -> None:
    """Top-down kitchen: receptacles drawn open (hatched) or closed at the end, the robot's
    path, and numbered markers for each skill (P pick, L place, O open, C close)."""
    table = Rectangle((0.95, 0.15), 0.95, 0.8, color="#d9c3a5", zorder=0)
    ax.add_patch(table)
    ax.text(1.42, 0.05, "table", ha="center", va="top", fontsize=7)
    ax.add_patch(Rectangle((-1.55, 3.5), 2.15, 0.25, color="#bbbbbb", zorder=0))
    for r in RECEPTACLES:
        x, y = POSITIONS[r]
        w, h = (0.5, 0.6) if is_fridge(r) else (0.45, 0.2)
        opened = _final_open(trajectory, r)
        ax.add_patch(Rectangle((x - w / 2, y - h / 2 + (0.2 if is_fridge(r) else 0.1)), w, h,
                               facecolor="#fbe3b0" if opened else "#7fa7c9", edgecolor="k",
                               hatch="//" if opened else None, zorder=1))
        label = "fridge" if is_fridge(r) else r.replace("cab_push_point_", "d")
        ax.text(x, y + (0.6 if is_fridge(r) else 0.32), f"{label}\n{'open' if opened else 'closed'}", ha="center", fontsize=6)
    for g in GOALS:
        ax.plot(*POSITIONS[g], marker="x", color="k", ms=5)
    path = [POSITIONS[START]]
    markers = []
    here = START
    for i, step in enumerate(trajectory.steps, 1):
        name, args = step.action
        if name.startswith("nav"):
            here = args[0]
            path.append(POSITIONS[here])
        else:
            markers.append((i, SKILL_LETTER[name.split("_")[0]], POSITIONS[here]))
    xy = np.array(path)
    ax.plot(xy[:, 0], xy[:, 1], "-", color="#c0392b", lw=1.2, zorder=2)
    ax.plot(*POSITIONS[START], "o", color="#c0392b", ms=6, zorder=3)
    counts: dict[tuple[float, float], int] = {}
    for i, letter, (x, y) in markers:
        n = counts.get((x, y), 0)
        counts[(x, y)] = n + 1
        ax.text(x + 0.16 * (n % 4) - 0.24, y - 0.28 - 0.2 * (n // 4), f"{i}{letter}", fontsize=6, ha="center",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "#c0392b", "lw": 0.6}, zorder=4)
    ax.set_xlim(-2.7, 2.1)
    ax.set_ylim(-0.2, 4.2)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    order = [a[1][0] for a in trajectory.actions if a[0] == "place"]
    ax.set_title(title + ("\n" if title else "") + f"{len(trajectory)} skills, places: " +
                 " then ".join(habitat_name(o).split("_")[0] for o in order), fontsize=7)


def storyboard_figure(trajectories: list[Trajectory], titles: list[str]) -> Figure:
    """One storyboard panel per trajectory."""
    n = len(trajectories)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.2 * rows), squeeze=False)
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
    fig, axes = plt.subplots(len(queries), 2, figsize=(6.6, 3.6 * len(queries)), squeeze=False)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.9, wspace=0.05, hspace=0.55)
    for row, (trajectory_a, trajectory_b, title) in zip(axes, queries):
        draw_storyboard(row[0], trajectory_a, "A")
        draw_storyboard(row[1], trajectory_b, "B")
        top = row[0].get_position().y1
        fig.text(0.5, top + 0.12 / len(queries), title, ha="center", fontsize=8)
    return fig


def choice_probability_figure(betas: tuple[float, ...], choice) -> Figure:
    """P(a), P(b), P(no preference) against cost_b - cost_a, one panel per beta (and
    noise-free), for a :class:`~prefstudy.users.ChoiceModel`."""
    from .users import CHOICE_NAMES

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
