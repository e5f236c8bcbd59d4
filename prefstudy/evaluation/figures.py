"""Figures for the notebooks and the paper: pool statistics, the choice model, PMF targets,
loss curves, calibration, active queries and closed-loop regret.

Plot functions take data and return a matplotlib Figure drawn in :data:`STYLE` (text at
least 8 pt at the printed size); :func:`save_figure` writes it as a 200-dpi PNG and a PDF.
The storyboard lives in :mod:`prefstudy.evaluation.storyboard`.
"""

from __future__ import annotations

import functools
import io
import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..core.artifacts import atomic_write_bytes, record_figure
from .table import beta_md, beta_order, model_label

PNG_DPI = 200
# Text sizes at the printed size (a figure is printed at its figsize).
STYLE = {"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
         "legend.fontsize": 8, "legend.title_fontsize": 8, "figure.titlesize": 11}
# One colour, marker and line style per strategy, so that lines that coincide stay apart.
STRATEGY_STYLE = {"random": ("#7f7f7f", "o", "-"), "information_gain": ("#1f77b4", "s", "-"),
                  "volume_removal": ("#d62728", "^", "--"), "disagreement": ("#2ca02c", "v", ":")}
# The noise-free user's colour, then matplotlib's tab10 (without its grey, the random strategy's)
# for the β of a figure from the least noise down.
NOISE_FREE_COLOUR = "#222222"
BETA_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")


def beta_colours(labels) -> dict[str, str]:
    """One colour per β label of ``labels`` (a study's levels): ∅ near-black, then
    :data:`BETA_PALETTE` in :func:`~prefstudy.evaluation.table.beta_order`."""
    noisy = [b for b in beta_order(labels) if b != "none"]
    return {"none": NOISE_FREE_COLOUR, **{b: BETA_PALETTE[i % len(BETA_PALETTE)] for i, b in enumerate(noisy)}}


def styled(draw):
    """Draw under :data:`STYLE` (sizes are fixed when text is created, so the style must be on
    while the figure is drawn)."""
    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        with plt.rc_context(STYLE):
            return draw(*args, **kwargs)
    return wrapper


def beta_words(label: str, who: str = "β") -> str:
    """"β = ∅", "β = 10", ...: the one way every figure and table writes a noise level."""
    return f"{who} = {beta_md(label)}"


def panel_grid(panels: int, size: tuple[float, float], columns: int = 3, spare: bool = False,
               sharey: bool = True) -> tuple[Figure, list[Axes], Axes | None]:
    """A figure of ``panels`` panels of ``size`` inches, at most ``columns`` a row: a figure is
    shown shrunk to its reader's width (about 9 in at 100 px per inch, see
    :mod:`prefstudy.evaluation.legibility`), so panels wrap onto rows rather than shrink the
    text below 8 px.

    Returns:
        The figure, its panels in reading order, and (``spare``) one more cell with its axis off
        for a legend or a note (None otherwise). Cells beyond those are removed.
    """
    cells = panels + int(spare)
    cols = min(columns, cells)
    rows = -(-cells // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False, sharey=sharey)
    flat = list(axes.flat)
    for ax in flat[cells:]:
        ax.remove()
    extra = flat[panels] if spare else None
    if extra is not None:
        extra.axis("off")
    return fig, flat[:panels], extra


def save_figure(fig: Figure, path: Path) -> None:
    """Save ``path`` (a .png at :data:`PNG_DPI`) and the same figure as a PDF beside it,
    atomically, with fixed metadata for stable bytes."""
    path = Path(path)
    for target, metadata in ((path.with_suffix(".png"), {"Software": None}),
                             (path.with_suffix(".pdf"), {"Creator": None, "Producer": None, "CreationDate": None})):
        buffer = io.BytesIO()
        fig.savefig(buffer, format=target.suffix.lstrip("."), dpi=PNG_DPI, bbox_inches="tight", metadata=metadata)
        atomic_write_bytes(target, buffer.getvalue())
        record_figure(target)


@styled
def pool_histograms(lengths: np.ndarray, costs: np.ndarray, episodes: np.ndarray) -> Figure:
    """Histograms of trajectory length (skills) and path cost, by episode.

    Args:
        lengths: shape (T,). costs: shape (T,), metres. episodes: shape (T,), episode names.
    """
    import seaborn as sns

    frame = pd.DataFrame({"skills": lengths, "path cost": costs, "episode": episodes})
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    sns.histplot(frame, x="skills", hue="episode", multiple="stack", discrete=True, ax=axes[0])
    sns.histplot(frame, x="path cost", hue="episode", multiple="stack", bins=20, ax=axes[1], legend=False)
    axes[0].set_xlabel("plan length (skills)")
    axes[1].set_xlabel("path cost (m, rounded up to 0.5 m per leg)")
    for ax in axes:
        ax.set_ylabel("trajectories")
    fig.tight_layout()
    return fig


@styled
def choice_probability_figure(betas: tuple[float, ...], choice) -> Figure:
    """P(A), P(B), P(no preference) against cost(B) − cost(A), one panel per beta (and
    noise-free), for a :class:`~prefstudy.data.users.ChoiceModel`."""
    from ..data.users import CHOICE_NAMES, beta_label

    diff = np.linspace(-2.5, 2.5, 501)
    levels = (None, *betas)
    fig, axes = plt.subplots(1, len(levels), figsize=(2.6 * len(levels), 2.6), sharey=True)
    for ax, beta in zip(np.atleast_1d(axes), levels):
        probs = choice.probabilities(np.zeros_like(diff), diff, beta)
        for k, name in enumerate(CHOICE_NAMES):
            ax.plot(diff, probs[:, k], label=name.replace("a ", "A ").replace("b ", "B "), ls=("-", "--", ":")[k])
        ax.set_title(beta_words(beta_label(beta)))
        ax.set_xlabel("cost(B) − cost(A) (m)")
    np.atleast_1d(axes)[0].set_ylabel("probability of the answer")
    np.atleast_1d(axes)[-1].legend()
    fig.tight_layout()
    return fig


@styled
def group_size_figure(sizes: dict[str, np.ndarray]) -> Figure:
    """Distribution of |C_m| per noise level (1: the PMF target is one-hot).

    Args:
        sizes: noise level -> shape (M,) group size of each training example.
    """
    fig, ax = plt.subplots(figsize=(5.5, 3.0))
    top = max(int(s.max()) for s in sizes.values())
    bins = np.arange(0.5, top + 1.5)
    colours = beta_colours(sizes)
    for label, s in sizes.items():
        ax.hist(s, bins=bins, histtype="step", lw=1.5, label=beta_words(label), density=True, color=colours[str(label)])
    ax.set_yscale("log")
    ax.set_xlabel("|C_m|: examples with the identical query sequence")
    ax.set_ylabel("fraction of examples")
    ax.legend()
    fig.tight_layout()
    return fig


@styled
def consistent_set_figure(set_sizes: np.ndarray, preferences: int) -> Figure:
    """How many preferences agree with each noise-free (sequence, preference) pair's answers.

    Args:
        set_sizes: any shape, the size of each pair's consistent set.
        preferences: |P|, the largest possible size.
    """
    fig, ax = plt.subplots(figsize=(5.5, 3.0))
    ax.hist(np.ravel(set_sizes), bins=np.arange(0.5, preferences + 1.5, 1), color="#4c72b0")
    ax.set_xlabel("size of the consistent set (preferences)")
    ax.set_ylabel("(sequence, preference) pairs")
    fig.tight_layout()
    return fig


@styled
def pmf_figure(heads: list[np.ndarray], head_names: list[str], value_names: list[tuple[str, ...]], titles: list[str]) -> Figure:
    """Bar plots of a few examples' PMF targets, one row per example, one panel per head.

    Args:
        heads: N arrays, array n of shape (E, |P^n|).
    """
    examples = len(heads[0])
    if examples == 0:  # a dataset so small that every target is one-hot: say so instead of failing
        fig, ax = plt.subplots(figsize=(6, 1.2))
        ax.axis("off")
        ax.text(0.5, 0.5, "Every training target is one-hot at this dataset size (no example has |C| > 1).",
                ha="center", va="center")
        return fig
    fig, axes = plt.subplots(examples, len(heads), figsize=(3.2 * len(heads), 2.0 * examples), squeeze=False, sharey=True)
    for e in range(examples):
        for n, head in enumerate(heads):
            ax = axes[e, n]
            ax.bar(range(len(value_names[n])), head[e], color="#4c72b0")
            ax.set_ylim(0, 1)
            ax.set_xticks(range(len(value_names[n])), [v.replace("_", " ") for v in value_names[n]])
            if e == 0:
                ax.set_title(head_names[n].replace("_", " "))
        axes[e, 0].set_ylabel(f"{titles[e]}\nprobability")
    fig.tight_layout()
    return fig


@styled
def loss_curve_figure(histories: dict[str, pd.DataFrame], result, model: str, rule: str) -> Figure:
    """Training loss (uncertainty-weighted, mean over the steps since the previous evaluation;
    hollow where that mean covers fewer steps than the others) and sampled validation loss per
    evaluation, one line per grid point; the state ``rule`` kept in the selected run is marked.

    Args:
        histories: grid-point tag -> history rows (epoch, train_loss, val_loss).
        result: the selected run (:class:`~prefstudy.learning.train.TrainResult`).
    """
    best = result.point.tag
    kept = result.kept[rule]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.1))
    short_said = False
    for tag, history in histories.items():
        style = {"lw": 1.6} if tag == best else {"ls": ":", "lw": 1.0}
        line, = axes[0].plot(history["epoch"], history["train_loss"], label=tag + (" (selected)" if tag == best else ""), **style)
        axes[1].plot(history["epoch"], history["val_loss"], **style)
        if "step" in history:
            # a point that averages fewer steps than the others (the epoch cap ends the last window
            # early) is noisier, not worse: drawn hollow, so that its jump does not read as divergence
            window = np.diff(history["step"].to_numpy(), prepend=0)
            short = window < np.median(window)
            if short.any():
                axes[0].plot(history["epoch"][short], history["train_loss"][short], "o", ms=5, mfc="white", mec=line.get_color(),
                             ls="none", label=None if short_said else "mean of fewer steps (noisier)")
                short_said = True
    axes[1].plot([kept.epoch], [kept.val_loss], "k*", ms=10, label=f"kept: epoch {kept.epoch:.2f} (best {rule})", zorder=5)
    axes[0].set_title("training loss (uncertainty-weighted)")
    axes[1].set_title("validation loss (sampled, sum of head KLs)")
    axes[0].set_ylabel("loss (nats per example)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.axvline(kept.epoch, color="k", lw=0.6, ls="--")
    axes[0].legend(title="grid point (batch, learning rate)")
    axes[1].legend()
    fig.suptitle(f"{model}: loss curves")
    fig.tight_layout()
    return fig


@styled
def calibration_figure(fits: dict[str, dict], target: dict[tuple[str, str], float], adopted_kind: str) -> Figure:
    """PR's TPR and AOR against kappa per beta, the paper's values, the fitted kappa, and the
    residuals at the fit: one row per choice model. Without fits (no β of the paper's PR column
    in ``users.betas``, kappa given as a number) the figure says so."""
    if not fits:
        fig, ax = plt.subplots(figsize=(6, 1.2))
        ax.axis("off")
        ax.text(0.5, 0.5, "κ not calibrated: users.betas holds no β of the paper's PR column (10, 1, 0.5);\n"
                "the config's users.kappa is used as given", ha="center", va="center")
        return fig
    fig, axes = plt.subplots(len(fits), 3, figsize=(12, 3.3 * len(fits)), squeeze=False)
    for row, (kind, fit) in zip(axes, fits.items()):
        curve = pd.DataFrame(fit["curve"])
        colours = beta_colours(curve.beta_eval)
        for ax, metric in zip(row[:2], ("TPR", "AOR")):
            for beta, part in curve.groupby("beta_eval", sort=False):
                colour = colours[str(beta)]
                ax.plot(part.kappa, part[metric], color=colour, label=f"ours, {beta_words(beta)}")
                ax.axhline(target[(metric, beta)], color=colour, ls="--", lw=1)
            ax.axvline(fit["kappa"], color="black", lw=1)
            ax.set_xscale("log")
            ax.set_xlabel("κ (cost scale, 1/m)")
            ax.set_ylabel(f"PR {metric}")
            ax.set_title(f"{kind.replace('_', '-')}{' (adopted)' if kind == adopted_kind else ''}: κ = {fit['kappa']:.3g}")
        row[0].legend(title="dashed: the paper")
        names = list(fit["residuals"])
        row[2].barh(names, [fit["residuals"][n] for n in names], color="grey")
        row[2].axvline(0, color="black", lw=0.8)
        for x in (-0.03, 0.03):
            row[2].axvline(x, color="red", ls=":", lw=0.8)
        row[2].set_xlabel("ours − paper at the fitted κ")
        row[2].set_title(f"residuals (sum of squares {fit['loss']:.4f})")
    fig.tight_layout()
    return fig


def _strategy_lines(ax, part: pd.DataFrame) -> float:
    """One line per strategy with its band; markers nudged sideways so that coinciding lines
    both show. Returns the widest half-interval drawn."""
    strategies = list(dict.fromkeys(part.strategy))
    widest = 0.0
    for k, strategy in enumerate(strategies):
        group = part[part.strategy == strategy]
        colour, marker, line = STRATEGY_STYLE.get(strategy, ("grey", "o", "-"))
        x = group.queries + (k - (len(strategies) - 1) / 2) * 0.12
        ax.fill_between(group.queries, group.low, group.high, color=colour, alpha=0.25, lw=0)
        ax.plot(x, group.estimate, marker=marker, ms=4, ls=line, color=colour, label=strategy.replace("_", " "))
        widest = max(widest, float(((group.high - group.low) / 2).max()))
    return widest


@styled
def active_query_figure(curves: pd.DataFrame, metric: str = "TPR") -> Figure:
    """``metric`` against the number of queries: one panel per users' beta with the right
    assumed beta, then one per misspecified (users' beta, assumed beta) case; one line per
    strategy with its 95% bootstrap band over sessions."""
    part = curves[curves.metric == metric]
    matched = beta_order(part.beta[part.beta == part.assumed])
    wrong = list(dict.fromkeys((b, a) for b, a in zip(part.beta, part.assumed) if a != b))
    panels = [(b, b) for b in matched] + wrong
    fig, axes, key = panel_grid(len(panels), (3.1, 2.9), spare=True)
    widest = 0.0
    for k, (ax, (beta, assumed)) in enumerate(zip(axes, panels)):
        widest = max(widest, _strategy_lines(ax, part[(part.beta == beta) & (part.assumed == assumed)]))
        title = beta_words(beta, "users' β")
        ax.set_title(title if beta == assumed else f"{title},\nassumed {beta_words(assumed)} (misspecified)")
        ax.set_xlabel("queries asked")
        ax.set_xticks(range(1, int(part.queries.max()) + 1))
        ax.grid(alpha=0.3)
        if k % 3 == 0:
            ax.set_ylabel(f"{metric} of the\nposterior's MAP")
    key.legend(*axes[0].get_legend_handles_labels(), title="strategy", loc="upper left", borderaxespad=0)
    key.text(0.0, 0.38, "\n".join(textwrap.wrap(f"Bands: 95% bootstrap intervals over sessions (at most ±{widest:.3f}, so some are "
                                                 "narrower than the lines); markers are nudged sideways so that strategies asking "
                                                 "the same queries both show.", 44)),
             transform=key.transAxes, va="top", fontsize=8)
    fig.tight_layout()
    return fig


@styled
def regret_figure(rows: pd.DataFrame, predictors: list[str]) -> Figure:
    """Closed-loop regret per predictor and users' beta: the mean normalised regret, and the
    fraction of users with zero regret, each with its 95% bootstrap interval (regret is zero
    for most users, so a box plot would collapse onto 0).

    Args:
        rows: :func:`~prefstudy.evaluation.closed_loop.run_closed_loop`'s rows (model,
            beta_eval, metric, estimate, low, high).
    """
    betas = beta_order(rows.beta_eval)
    colours = beta_colours(betas)
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.42 * len(predictors) + 1.6), sharey=True)
    y = np.arange(len(predictors))
    for ax, metric, label in ((axes[0], "normalised regret", "mean normalised regret (0 = the best plan in the pool)"),
                              (axes[1], "zero regret", "fraction of users with zero regret")):
        table = rows[rows.metric == metric].set_index(["model", "beta_eval"])
        for k, beta in enumerate(betas):
            offset = (k - (len(betas) - 1) / 2) * 0.18
            found = [(i, table.loc[(p, beta)]) for i, p in enumerate(predictors) if (p, beta) in table.index]
            if not found:
                continue
            index = np.array([i for i, _ in found])
            est = np.array([r.estimate for _, r in found])
            err = np.array([[r.estimate - r.low for _, r in found], [r.high - r.estimate for _, r in found]])
            ax.errorbar(est, y[index] + offset, xerr=err, fmt="o", ms=4, capsize=2, color=colours[beta],
                        label=beta_words(beta, "users' β"))
        ax.set_xlabel(label)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_xlim(left=0)
    axes[1].set_xlim(0, 1)
    axes[0].set_yticks(y, [model_label(p) for p in predictors])
    axes[0].invert_yaxis()
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(betas), bbox_to_anchor=(0.5, 1.0))
    fig.text(0.5, -0.01, "Points: means over users and episodes; bars: 95% bootstrap intervals over query sequences.",
             ha="center", va="top", fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig
