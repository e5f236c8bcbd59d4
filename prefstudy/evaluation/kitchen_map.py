"""The kitchen from above: the fridge and the four drawers along the counter, the table, and the
robot's start, drawn by one function for every storyboard's map and for notebook 01's picture of
the kitchen, so that the kitchen a reader meets first is the one every storyboard shows.

Geometry is in metres (:data:`prefstudy.planning.kitchen.POSITIONS`); the boxes are drawn around
the points the robot stands at.
"""

from __future__ import annotations

from collections.abc import Collection

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from ..planning.kitchen import BOWL, FRIDGE, FRUIT, OBJECT_START, POSITIONS, RECEPTACLES, START, TARGETS, is_fridge

OPEN_FILL, CLOSED_FILL = "#fbe3b0", "#a9c4dc"
TABLE_COLOUR, COUNTER_COLOUR, START_COLOUR = "#d9c3a5", "#bbbbbb", "#c0392b"
TABLE = (0.95, 0.15, 0.95, 0.8)  # (x, y, width, height) of the table
COUNTER = (-1.55, 3.5, 2.15, 0.25)  # behind the drawers
X_LIMITS, Y_LIMITS = (-2.75, 2.15), (-0.35, 4.35)
OBJECT_NAMES = {BOWL: "bowl", FRUIT: "apple"}
OBJECT_COLOURS = {BOWL: "#7d3c98", FRUIT: "#1e8449"}


def receptacle_box(receptacle: str) -> tuple[float, float, float, float]:
    """(x, y, width, height) of a receptacle's box: the fridge tall, a drawer flat."""
    x, y = POSITIONS[receptacle]
    w, h = (0.5, 0.6) if is_fridge(receptacle) else (0.45, 0.2)
    return x - w / 2, y - h / 2 + (0.2 if is_fridge(receptacle) else 0.1), w, h


def map_labels() -> dict[str, tuple[float, float]]:
    """Where each map label sits (metres), by its text: "table", "start", "fridge", "4" to "7"."""
    out = {"table": (TABLE[0] + TABLE[2] / 2, TABLE[1] - 0.12), "start": (POSITIONS[START][0], POSITIONS[START][1] - 0.3)}
    for r in RECEPTACLES:
        x, y = POSITIONS[r]
        out["fridge" if is_fridge(r) else r.rsplit("_", 1)[1]] = (x, y + (0.62 if is_fridge(r) else 0.34))
    return out


def draw_kitchen(ax: Axes, font_size: float, open_at_end: Collection[str] = (), open_at_start: Collection[str] = ()) -> None:
    """Draw the kitchen into ``ax``: the table, the counter, each receptacle (hatched and light
    where it is in ``open_at_end``, its outline dashed where it is in ``open_at_start``), the
    labels at ``font_size`` points and the robot's start; the axes fitted to the kitchen."""
    ax.add_patch(Rectangle(TABLE[:2], *TABLE[2:], color=TABLE_COLOUR, zorder=0))
    ax.add_patch(Rectangle(COUNTER[:2], *COUNTER[2:], color=COUNTER_COLOUR, zorder=0))
    for r in RECEPTACLES:
        opened = r in open_at_end
        ax.add_patch(Rectangle(receptacle_box(r)[:2], *receptacle_box(r)[2:], facecolor=OPEN_FILL if opened else CLOSED_FILL,
                               edgecolor="k", hatch="//" if opened else None, lw=1.3, ls="--" if r in open_at_start else "-",
                               zorder=1))
    for text, (x, y) in map_labels().items():
        ax.text(x, y, text, ha="center", va="center", fontsize=font_size, zorder=4)
    ax.plot(*POSITIONS[START], "o", color=START_COLOUR, ms=7, zorder=3)
    ax.set_xlim(*X_LIMITS)
    ax.set_ylim(*Y_LIMITS)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_objects(ax: Axes, font_size: float) -> None:
    """Each object where it starts and its place on the table, named."""
    for obj, name in OBJECT_NAMES.items():
        colour = OBJECT_COLOURS[obj]
        ax.plot(*POSITIONS[obj], "o", color=colour, ms=7, mec="white", zorder=5)
        ax.plot(*POSITIONS[TARGETS[obj]], "X", color=colour, ms=8, mec="white", zorder=5)
        where = "the fridge" if OBJECT_START[obj] == FRIDGE else f"drawer {OBJECT_START[obj].rsplit('_', 1)[1]}"
        x, y = POSITIONS[obj]
        ax.annotate(f"{name}\n(in {where})", (x, y), xytext=(x + 0.1, y - 0.75), fontsize=font_size, color=colour,
                    ha="center", va="top", arrowprops={"arrowstyle": "-", "color": colour, "lw": 0.8}, zorder=5)
    bowl, apple = POSITIONS[TARGETS[BOWL]], POSITIONS[TARGETS[FRUIT]]
    ax.annotate("the bowl's place", bowl, xytext=(bowl[0] - 0.35, bowl[1] + 0.05), fontsize=font_size,
                color=OBJECT_COLOURS[BOWL], ha="right", va="center", zorder=5)
    ax.annotate("the apple's\nplace", apple, xytext=(apple[0], apple[1] + 0.65), fontsize=font_size, color=OBJECT_COLOURS[FRUIT],
                ha="center", va="bottom", arrowprops={"arrowstyle": "-", "color": OBJECT_COLOURS[FRUIT], "lw": 0.8}, zorder=5)


def kitchen_figure(font_size: float = 10) -> Figure:
    """The kitchen as notebook 01 describes it, drawn by :func:`draw_kitchen` as every
    storyboard's map is: the receptacles (all closed; an episode may start with some open), the
    bowl and the apple where they start and their places on the table, and the robot's start."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.2, 5.4))
    draw_kitchen(ax, font_size)
    _draw_objects(ax, font_size)
    handles = [Patch(facecolor=CLOSED_FILL, edgecolor="k", label="fridge / drawer (closed)"),
               Patch(facecolor=TABLE_COLOUR, label="the table"),
               Line2D([], [], marker="o", ls="", ms=7, color="#555555", label="an object where it starts"),
               Line2D([], [], marker="X", ls="", ms=8, color="#555555", label="its place on the table"),
               Line2D([], [], marker="o", ls="", ms=7, color=START_COLOUR, label="the robot's start")]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=2, fontsize=font_size - 1, frameon=False)
    ax.set_title("The kitchen from above, to scale", fontsize=font_size + 1, loc="left")
    fig.tight_layout()
    return fig
