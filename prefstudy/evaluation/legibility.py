"""How large a figure's text is on a reader's screen, where the figure is shown.

A figure's text is set in points at its printed size; on screen it is scaled with the figure to
the width the figure is shown at. A figure saved by
:func:`~prefstudy.evaluation.figures.save_figure` is shown:

- on GitHub (the README, ``docs/``) one PNG pixel per screen pixel, at most :data:`README_WIDTH`
  pixels wide, so at ``min(width × PNG_DPI, README_WIDTH) / width`` pixels per inch;
- in a notebook in JupyterLab (a retina PNG at :data:`NOTEBOOK_PX_PER_INCH` per inch, at most
  its output area wide) at ``min(width × 100, NOTEBOOK_WIDTH) / width`` pixels per inch.

A text of ``s`` points is then ``s / 72 × pixels per inch`` pixels high (its font size in
screen pixels), and :data:`MIN_TEXT_PX` is the smallest a reader should meet.
"""

from __future__ import annotations

from dataclasses import dataclass

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

MIN_TEXT_PX = 8.0
README_WIDTH = 888  # GitHub's column for a README or a docs page (px)
NOTEBOOK_WIDTH = 934  # a notebook's output area in JupyterLab at 1366x768 with the file browser open (px)
NOTEBOOK_PX_PER_INCH = 100  # a retina inline PNG is shown at half its pixels: the figure's 100 dpi
PAD_INCHES = 0.1  # what bbox_inches="tight" adds on each side


@dataclass(frozen=True)
class Legibility:
    """A figure's smallest text and its printed width.

    Attributes:
        smallest_pt: the smallest font size (points) of any text drawn.
        smallest_text: that text (the first one drawn at that size).
        width_in: the width (inches) of the figure as it is saved (tight, padded).
    """

    smallest_pt: float
    smallest_text: str
    width_in: float

    def px(self, room: float, px_per_inch: float) -> float:
        """The smallest text's size on screen (px) when the figure is shown at its natural
        ``px_per_inch``, shrunk to at most ``room`` pixels wide."""
        shown = min(self.width_in * px_per_inch, room)
        return self.smallest_pt / 72 * shown / self.width_in

    def readme_px(self, dpi: float = 200) -> float:
        """On GitHub, the PNG saved at ``dpi``, in a column of :data:`README_WIDTH` px."""
        return self.px(README_WIDTH, dpi)

    def notebook_px(self) -> float:
        """In a notebook in JupyterLab at 1366 px wide (:data:`NOTEBOOK_WIDTH`)."""
        return self.px(NOTEBOOK_WIDTH, NOTEBOOK_PX_PER_INCH)


def legibility(fig: Figure) -> Legibility:
    """Draw ``fig`` once and record every text the renderer draws (tick labels, legends,
    annotations, titles: what is shown, not what is merely made), and its tight width."""
    canvas = FigureCanvasAgg(fig) if not isinstance(fig.canvas, FigureCanvasAgg) else fig.canvas
    renderer = canvas.get_renderer()
    drawn: list[tuple[float, str]] = []
    draw_text = renderer.draw_text

    def recording(gc, x, y, s, prop, angle, ismath=False, mtext=None):
        if str(s).strip():
            drawn.append((float(prop.get_size_in_points()), str(s)))
        return draw_text(gc, x, y, s, prop, angle, ismath=ismath, mtext=mtext)

    renderer.draw_text = recording
    try:
        fig.draw(renderer)
    finally:
        del renderer.draw_text
    width = float(fig.get_tightbbox(renderer).width) + 2 * PAD_INCHES
    if not drawn:
        return Legibility(float("inf"), "", width)
    size, text = min(drawn, key=lambda item: item[0])
    return Legibility(size, text, width)
