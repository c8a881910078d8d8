"""How the tables print: numbers (:func:`fmt`, :func:`fmt_pm`, :func:`fmt_p`), axis values and names
(:func:`axis_text`, :func:`axes_text`), the identity columns and the order of the rows (:func:`ident`,
:func:`ident_display`, :func:`sorted_landscapes`, :func:`sorted_targets`), and the caption pieces several tables
append (:func:`awr_footnote`, :func:`pinned_caption`, :func:`axes_caption`, :func:`join_text`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from gcrl_hpo.analysis.axes import Axis
from gcrl_hpo.analysis.loading import LandscapeData
from gcrl_hpo.analysis.tables.core import AWR_ONLY_FOOTNOTE, VALUE_FREE_FOOTNOTE
from gcrl_hpo.metrics.diagnostic_names import AWR_ONLY_DIAGNOSTICS

__all__ = [
    "awr_footnote",
    "awr_only",
    "value_footnote",
    "axes_caption",
    "axes_text",
    "axis_text",
    "d_dimensional",
    "fmt",
    "fmt_p",
    "fmt_pm",
    "ident",
    "ident_display",
    "join_text",
    "pinned_caption",
    "sorted_landscapes",
    "sorted_targets",
]


def fmt(value: Any, digits: int = 2) -> str:
    """``value`` with ``digits`` decimals ("–" if not finite; a non-number as its text)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "–" if not math.isfinite(number) else f"{number:.{digits}f}"


def fmt_pm(mean: float, spread: float, digits: int = 2) -> str:
    """``mean ± spread`` (just the mean if the spread is not finite, "–" if the mean is not)."""
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.{digits}f} ± {spread:.{digits}f}" if math.isfinite(spread) else f"{mean:.{digits}f}"


def fmt_p(value: float) -> str:
    """A p-value: "<0.01" below 0.01, else two decimals ("–" if not finite)."""
    if not math.isfinite(value):
        return "–"
    return "<0.01" if value < 0.01 else f"{value:.2f}"


def _row_order(land: LandscapeData) -> tuple[str, str, str]:
    return (land.environment, land.algorithm, land.name)


def sorted_landscapes(lands: Iterable[LandscapeData]) -> list[LandscapeData]:
    """The landscapes in the tables' row order: by environment, then algorithm, then name."""
    return sorted(lands, key=_row_order)


def sorted_targets(landscapes: Iterable[tuple[LandscapeData, int]]) -> list[tuple[LandscapeData, int]]:
    """``(landscape, phase)`` pairs in the tables' row order (see :func:`sorted_landscapes`)."""
    return sorted(landscapes, key=lambda item: _row_order(item[0]))


def ident(land: LandscapeData, phase: int | None = None) -> dict[str, Any]:
    """The identity columns of a frame row: environment, algorithm, landscape (and phase)."""
    out: dict[str, Any] = {"environment": land.environment, "algorithm": land.algorithm, "landscape": land.name}
    if phase is not None:
        out["phase"] = int(phase)
    return out


def ident_display(land: LandscapeData, phase: int | None = None) -> dict[str, Any]:
    """The identity columns of a display row: Environment, Algorithm, Landscape (and Phase)."""
    out: dict[str, Any] = {"Environment": land.environment, "Algorithm": land.algorithm, "Landscape": land.name}
    if phase is not None:
        out["Phase"] = str(phase)
    return out


def awr_only(name: str, land: LandscapeData) -> bool:
    """Whether diagnostic ``name`` does not apply to ``land``: an AWR-weight diagnostic of a landscape not extracted
    by AWR weights, or any diagnostic of an agent with no value (GCBC)."""
    return (name in AWR_ONLY_DIAGNOSTICS and not land.awr) or not land.has_value


def awr_footnote(lands: Iterable[LandscapeData]) -> str:
    """The footnotes of the n/a cells ``lands`` give: :data:`AWR_ONLY_FOOTNOTE` for a DDPG+BC landscape,
    :data:`VALUE_FREE_FOOTNOTE` for an agent with no value."""
    lands = list(lands)
    notes = [
        AWR_ONLY_FOOTNOTE if any(land.has_value and not land.awr for land in lands) else "",
        VALUE_FREE_FOOTNOTE if any(not land.has_value for land in lands) else "",
    ]
    return " ".join(note for note in notes if note)


def value_footnote(lands: Iterable[LandscapeData]) -> str:
    """:data:`VALUE_FREE_FOOTNOTE` when one of ``lands`` is of an agent with no value (a table whose numbers all need
    one, but none of the AWR weights)."""
    return VALUE_FREE_FOOTNOTE if any(not land.has_value for land in lands) else ""


def join_text(*parts: str) -> str:
    """The non-empty ``parts`` joined by a space."""
    return " ".join(part for part in parts if part)


def axis_text(axis: Axis, value: Any) -> str:
    """One axis value as the tables print it: η as 1.23e-04, α with one decimal, an integer axis as an integer, a
    log axis in e-notation, any other with three significant digits."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(number):
        return "–"
    if axis.name == "learning_rate":
        return f"{number:.2e}"
    if axis.name == "awr_temperature":
        return f"{number:.1f}"
    if axis.integer:
        return str(int(round(number)))
    return f"{number:.2e}" if axis.log else f"{number:.3g}"


def axes_text(axes: Sequence[Axis], scaled: bool = False) -> str:
    """``η, α, batch_size, expectile`` (``scaled``: ``log₁₀ η, α, log₁₀ batch_size, expectile``)."""
    return ", ".join(f"log₁₀ {a.label}" if scaled and a.log else a.label for a in axes)


def d_dimensional(lands: Iterable[LandscapeData]) -> list[LandscapeData]:
    """The landscapes whose swept axes are not exactly the paper's (η, α) (more axes, or η or α pinned)."""
    return [land for land in lands if not land.plane]


def axes_caption(intro: str, lands: Iterable[LandscapeData], scaled: bool = False) -> str:
    """``intro`` followed by ``L: (η, α, expectile); …`` for the d-dimensional ones of ``lands`` (``""`` when none
    is); ``scaled`` names the log axes as in :func:`axes_text`."""
    wide = d_dimensional(lands)
    if not wide:
        return ""
    return intro + "; ".join(f"{land.name}: ({axes_text(land.axes, scaled=scaled)})" for land in wide) + "."


def pinned_caption(lands: Iterable[LandscapeData]) -> str:
    """``Pinned axes (…): L: α pinned at 10.`` for the landscapes with pinned axes (``""`` when none has one)."""
    pinned = [land for land in lands if land.pinned_axes]
    if not pinned:
        return ""
    return (
        "Pinned axes (one value in every configuration, so not analysed): "
        + "; ".join(f"{land.name}: {land.pinned_text}" for land in pinned)
        + "."
    )
