"""What every figure of the analysis shares: :class:`FigureResult` (a figure, the notes about what it leaves out, its
pooled statistics and its caption) and :func:`new_figure`, a matplotlib :class:`~matplotlib.figure.Figure` on an Agg
canvas.

Figures are built on :class:`~matplotlib.backends.backend_agg.FigureCanvasAgg` directly (no pyplot, no global
backend switch; nothing is shown); ``figure.savefig(path)`` writes PNG or PDF by the file's extension.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["FigureResult", "new_figure"]


@dataclass
class FigureResult:
    """A figure (``None`` if there was nothing to draw), the notes about what was left out, pooled statistics, and
    a caption sentence saying what the figure shows where that is not obvious (e.g. a slice of a d-D landscape)."""

    figure: Figure | None
    missing: list[str] = field(default_factory=list)
    stats: dict[str, float] = field(default_factory=dict)
    caption: str = ""


def new_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    return figure
