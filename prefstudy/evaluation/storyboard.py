"""The storyboard: a trajectory as a participant reads it, shared by notebooks 02 and 03 and
the query page.

The kitchen from above on the left (:mod:`.kitchen_map`, each receptacle filled by its state at the end, its
outline dashed where it was open at the start; the robot's legs as curved arrows; each
skill a numbered dot in its action's colour, placed so that no dot covers another or a
label) and, on the right, the state before, the numbered steps in words and the state after,
in the same colours, with a legend under both.
"""

from __future__ import annotations

import io
import threading

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch

from ..planning.kitchen import BOWL, FRIDGE, FRUIT, GOALS, OBJECT_START, POSITIONS, RECEPTACLES, START, is_fridge
from ..planning.trajectory import Trajectory
from .kitchen_map import (
    CLOSED_FILL,
    COUNTER,
    OPEN_FILL,
    START_COLOUR,
    TABLE,
    X_LIMITS,
    Y_LIMITS,
    draw_kitchen,
    map_labels,
    receptacle_box,
)

# One colour per kind of action, the same in the map, the list of steps and the legend.
ACTION_COLOURS = {"go to": "#5d6d7e", "open": "#d35400", "close": "#1f618d", "pick up": "#1e8449", "put": "#7d3c98"}
OBJECT_WORDS = {BOWL: "the bowl", FRUIT: "the apple"}
FONT_SIZE = 9  # every storyboard's text, none smaller, whatever the plan's length (9 px where a notebook shows two side by side)
LINE_INCHES = 0.19  # height of one line in the list of steps
PANEL_WIDTH = 6.6  # inches per storyboard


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


def _open_fact(receptacle: str) -> str:
    return f"{'opened_fridge' if is_fridge(receptacle) else 'opened_cab'}({receptacle})"


def open_at_end(trajectory: Trajectory, receptacle: str) -> bool:
    return _open_fact(receptacle) in trajectory.steps[-1].state


def open_at_start(trajectory: Trajectory, receptacle: str) -> bool:
    """Whether the receptacle was open before the first step (the first step's state, undone
    when that step opened or closed it)."""
    first = trajectory.steps[0]
    kind, _ = step_words(first.action)
    if kind in ("open", "close") and first.action[1][0] == receptacle:
        return kind == "close"
    return _open_fact(receptacle) in first.state


def state_words(trajectory: Trajectory, at_start: bool) -> str:
    """"Before: the fridge and drawers 4 and 5 are open." / "After: everything is closed"."""
    test = open_at_start if at_start else open_at_end
    opened = [r for r in RECEPTACLES if test(trajectory, r)]
    drawers = [r.rsplit("_", 1)[1] for r in opened if r != FRIDGE]
    names = ["the fridge"] if FRIDGE in opened else []
    if drawers:
        names.append(f"drawer {drawers[0]}" if len(drawers) == 1 else f"drawers {', '.join(drawers[:-1])} and {drawers[-1]}")
    when = "Before" if at_start else "After"
    if not names:
        return f"{when}: everything is closed"
    return f"{when}: {' and '.join(names)} {'is' if len(opened) == 1 else 'are'} open"


MAP_INCHES = 3.0  # the map's height (its width is set by the aspect of the kitchen)
LEGEND_INCHES = 0.55
TITLE_INCHES = 0.4  # above a storyboard, for its title


def _content_inches(trajectory: Trajectory) -> float:
    """Height of the map or of the words (the state before, the steps, the state after),
    whichever is taller."""
    return max(MAP_INCHES, (len(trajectory) + 2) * LINE_INCHES)


def storyboard_height(trajectories: list[Trajectory]) -> float:
    """Inches a storyboard (without its title) needs so that the longest plan's steps and the
    legend fit at :data:`FONT_SIZE`: every storyboard of a figure gets this height."""
    return max(_content_inches(t) for t in trajectories) + LEGEND_INCHES


def _clear_of_box(point: np.ndarray, box: tuple[float, float, float, float], margin: float) -> bool:
    x, y, w, h = box
    dx = max(x - point[0], 0.0, point[0] - (x + w))
    dy = max(y - point[1], 0.0, point[1] - (y + h))
    return bool(np.hypot(dx, dy) >= margin)


def place_markers(places: list[str], radius: float = 0.17) -> list[np.ndarray]:
    """Positions (metres) of numbered dots, one per skill done at ``places[i]``: each the
    nearest free spot around its place, clear of every earlier dot, of every label and of the
    receptacles' boxes, inside the map (a fixed search order: the same plan, the same
    drawing)."""
    labels = [np.array(p) for p in map_labels().values()]
    boxes = [receptacle_box(r) for r in RECEPTACLES] + [TABLE, COUNTER]
    placed: list[np.ndarray] = []
    angles = -np.pi / 2 + np.arange(16) * (2 * np.pi / 16)  # start below the place, then around it
    for where in places:
        anchor = np.array(POSITIONS[where]) - np.array([0.0, 0.25])
        chosen = None
        for ring in np.arange(0.0, 2.0, 2 * radius * 0.55):
            for angle in angles if ring else angles[:1]:
                spot = anchor + ring * np.array([np.cos(angle), np.sin(angle)])
                inside = X_LIMITS[0] + radius <= spot[0] <= X_LIMITS[1] - radius and \
                    Y_LIMITS[0] + radius <= spot[1] <= Y_LIMITS[1] - radius
                if inside and all(np.hypot(*(spot - p)) >= 2 * radius for p in placed) \
                        and all(np.hypot(*(spot - q)) >= radius + 0.16 for q in labels) \
                        and all(_clear_of_box(spot, b, radius) for b in boxes):
                    chosen = spot
                    break
            if chosen is not None:
                break
        placed.append(anchor if chosen is None else chosen)
    return placed


def legend_handles() -> list:
    """What the colours, fills and outlines mean."""
    dots = [Line2D([], [], marker="o", ls="", ms=9, color=c, label=k) for k, c in ACTION_COLOURS.items() if k != "go to"]
    return [*dots,
            Line2D([], [], color=START_COLOUR, lw=1.2, marker=">", ms=5, label="robot's path"),
            Patch(facecolor=OPEN_FILL, edgecolor="k", hatch="//", label="open at the end"),
            Patch(facecolor=CLOSED_FILL, edgecolor="k", label="closed at the end"),
            Patch(facecolor="white", edgecolor="k", ls="--", label="open at the start")]


def draw_storyboard(ax: Axes, trajectory: Trajectory, title: str = "", legend: bool = True) -> None:
    """Draw one storyboard into ``ax`` (its whole area): the map on the left, the words on the
    right, the legend under both (unless ``legend`` is False, for a figure that has one)."""
    ax.axis("off")
    height = ax.get_position().height * ax.figure.get_figheight()  # inches
    content = _content_inches(trajectory)
    kitchen = ax.inset_axes([0.0, 1 - MAP_INCHES / height, 0.47, MAP_INCHES / height])
    kitchen.set_anchor("NW")
    draw_kitchen(kitchen, FONT_SIZE, [r for r in RECEPTACLES if open_at_end(trajectory, r)],
                 [r for r in RECEPTACLES if open_at_start(trajectory, r)])
    here, dots = START, []
    legs = []
    for i, step in enumerate(trajectory.steps, 1):
        kind, _ = step_words(step.action)
        if kind == "go to":
            legs.append((here, step.action[1][0]))
            here = step.action[1][0]
        else:
            dots.append((i, kind, here))
    for source, target in legs:  # curved, so that a leg and its way back stay apart
        kitchen.add_patch(FancyArrowPatch(POSITIONS[source], POSITIONS[target], connectionstyle="arc3,rad=0.18",
                                          arrowstyle="-|>,head_length=4,head_width=2.5", color=START_COLOUR, lw=1.1,
                                          alpha=0.75, shrinkA=4, shrinkB=6, zorder=2))
    for (i, kind, where), spot in zip(dots, place_markers([w for _, _, w in dots])):
        anchor = np.array(POSITIONS[where]) - np.array([0.0, 0.25])
        if np.hypot(*(spot - anchor)) > 0.3:
            kitchen.plot([anchor[0], spot[0]], [anchor[1], spot[1]], color=ACTION_COLOURS[kind], lw=0.8, zorder=4)
        kitchen.text(*spot, str(i), fontsize=FONT_SIZE, ha="center", va="center", color="white", fontweight="bold", zorder=5,
                     bbox={"boxstyle": "circle,pad=0.18", "fc": ACTION_COLOURS[kind], "ec": "none"})
    line = LINE_INCHES / height
    y = 1.0
    lines = [(state_words(trajectory, True), "#555555", "italic")]
    lines += [(f"{i}. {step_words(s.action)[1]}", ACTION_COLOURS[step_words(s.action)[0]], "normal")
              for i, s in enumerate(trajectory.steps, 1)]
    lines += [(state_words(trajectory, False), "#555555", "italic")]
    for text, colour, style in lines:
        bold = colour not in (ACTION_COLOURS["go to"], "#555555")
        ax.text(0.5, y, text, transform=ax.transAxes, fontsize=FONT_SIZE, va="top", color=colour, style=style,
                fontweight="bold" if bold else "normal")
        y -= line
    if legend:  # under the map and the words, whichever ends lower
        ax.legend(handles=legend_handles(), loc="upper center", bbox_to_anchor=(0.5, 1 - (content + 0.05) / height), ncol=4,
                  fontsize=FONT_SIZE, frameon=False, handlelength=1.6, columnspacing=1.0, borderaxespad=0)
    ax.set_title(title, fontsize=FONT_SIZE + 2, fontweight="bold", loc="left")


def _fill_storyboards(fig: Figure, trajectories: list[Trajectory], titles: list[str], height: float) -> None:
    """Draw one storyboard per trajectory into ``fig`` (sized by :func:`_storyboards_size`)."""
    cols = min(len(trajectories), 2)
    for k, (trajectory, title) in enumerate(zip(trajectories, titles)):
        row, col = divmod(k, cols)
        top = 1 - (row * (height + TITLE_INCHES) + TITLE_INCHES) / fig.get_figheight()
        ax = fig.add_axes([0.01 + col / cols, top - height / fig.get_figheight(), 1 / cols - 0.02, height / fig.get_figheight()])
        draw_storyboard(ax, trajectory, title)


def _storyboards_size(trajectories: list[Trajectory], height: float | None) -> tuple[tuple[float, float], float]:
    """((width, height) of the figure in inches, each panel's height in inches)."""
    n = len(trajectories)
    cols = min(n, 2)
    rows = int(np.ceil(n / cols))
    height = storyboard_height(trajectories) if height is None else height
    return (PANEL_WIDTH * cols, (height + TITLE_INCHES) * rows), height


def storyboard_figure(trajectories: list[Trajectory], titles: list[str], height: float | None = None) -> Figure:
    """One storyboard per trajectory, two per row, every panel at the longest plan's height (or
    ``height`` inches, to match storyboards drawn apart), as a pyplot figure for a notebook
    (the query page draws with :func:`storyboard_svg`, which never touches pyplot)."""
    import matplotlib.pyplot as plt

    size, height = _storyboards_size(trajectories, height)
    fig = plt.figure(figsize=size)
    _fill_storyboards(fig, trajectories, titles, height)
    return fig


# The page's drawings depend on these settings alone, not on the process's rcParams (which a
# notebook, a style or pyplot's backend may have changed): matplotlib's defaults, text as
# paths, and SVG ids from a fixed salt, so that the same query gives the same bytes.
SVG_RC = {"svg.fonttype": "path", "svg.hashsalt": "prefstudy-storyboard", "figure.dpi": 100.0, "savefig.dpi": 100.0}
_SVG_LOCK = threading.Lock()  # rcParams are process-global: one SVG drawn at a time


def figure_svg(draw, size: tuple[float, float]) -> bytes:
    """SVG of a figure of ``size`` inches that ``draw(fig)`` fills, made with matplotlib's object
    API (``Figure`` and its SVG canvas, never pyplot: nothing is registered with pyplot, so a
    kernel never displays it) under :data:`SVG_RC` alone, one at a time across threads.

    The bytes are a pure function of what ``draw`` draws: the same whatever else the process
    draws, on whatever thread."""
    with _SVG_LOCK, mpl.rc_context():
        mpl.rcdefaults()
        mpl.rcParams.update(SVG_RC)
        fig = Figure(figsize=size, dpi=SVG_RC["figure.dpi"])
        canvas = FigureCanvasSVG(fig)
        draw(fig)
        buffer = io.BytesIO()
        canvas.print_svg(buffer, metadata={"Date": None})
    return buffer.getvalue()


def storyboard_svg(trajectories: list[Trajectory], titles: list[str], height: float | None = None) -> bytes:
    """:func:`storyboard_figure` as SVG bytes (text as paths), drawn by :func:`figure_svg`."""
    size, height = _storyboards_size(trajectories, height)
    return figure_svg(lambda fig: _fill_storyboards(fig, trajectories, titles, height), size)


def query_figure(queries: list[tuple[Trajectory, Trajectory, str]]) -> Figure:
    """Queries as a user sees them: per row, the question, then storyboards A and B side by side."""
    height = storyboard_height([t for a, b, _ in queries for t in (a, b)])
    row_inches = height + 2 * TITLE_INCHES
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(2 * PANEL_WIDTH, row_inches * len(queries)))
    total = fig.get_figheight()
    for row, (trajectory_a, trajectory_b, question) in enumerate(queries):
        top = 1 - row * row_inches / total
        fig.text(0.01, top - 0.05 / total, question, fontsize=FONT_SIZE + 2, va="top", fontweight="bold")
        for col, (trajectory, name) in enumerate(((trajectory_a, "A"), (trajectory_b, "B"))):
            ax = fig.add_axes([0.01 + col * 0.5, top - (2 * TITLE_INCHES + height) / total, 0.48, height / total])
            draw_storyboard(ax, trajectory, name)
    return fig


def example_plans(pool, space, count: int, episode: int = 0) -> tuple[list[Trajectory], list[str]]:
    """The first ``count`` distinct preference-optimal plans of an episode, each titled by the
    preference it is cheapest for (and how many others share it)."""
    ids = sorted(set(pool.optimal[episode]))[:count]
    titles = []
    for i in ids:
        owners = [p for p, t in enumerate(pool.optimal[episode]) if t == i]
        more = f" (+{len(owners) - 1} more)" if len(owners) > 1 else ""
        titles.append(f"The cheapest plan for: {space.words(owners[0])}{more}")
    return [pool.trajectories[i] for i in ids], titles
