"""A landscape's axes as the analysis reads them from its stored spec: ranges, scales, pinned axes."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcrl_hpo.analysis.labels import axis_label
from gcrl_hpo.storage.schema import PARAM_NAMES, SchemaError

__all__ = ["Axis", "axes_from_spec"]


@dataclass(frozen=True)
class Axis:
    """One axis of a landscape's search space, as stored in the spec's ``search_space`` (η and α first).

    Attributes:
        name: the trial param's name (an :class:`~gcrl_hpo.agents.config.AgentConfig` field, dotted for a nested one).
        low, high: the range (``low == high``: a pinned axis, :attr:`pinned`). log: sampled on a log scale.
        integer: an ``IntDistribution`` (``type = "int"``). step: the grid step of an integer or stepped axis, if
        stored.
    """

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False
    step: float | None = None

    @property
    def label(self) -> str:
        return axis_label(self.name)

    @property
    def pinned(self) -> bool:
        """``low == high``: every configuration takes this one value; not an axis of the analysis."""
        return self.low == self.high

    @property
    def pinned_text(self) -> str:
        """``α pinned at 10``: how tables and figures name a pinned axis (four significant digits)."""
        value = int(round(self.low)) if self.integer else self.low
        return f"{self.label} pinned at {value:.4g}"

    def scaled(self, values: object) -> np.ndarray:
        """The values on the axis's own scale: log₁₀ where the axis is log, else as they are."""
        array = np.asarray(values, dtype=float)
        if not self.log:
            return array
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log10(array)


def axes_from_spec(spec: Mapping[str, Any] | None) -> tuple[Axis, ...]:
    """The axes of a stored spec's ``search_space`` (``{name: {low, high, log[, type][, step]}}``), η and α first
    whatever the stored order; the paper's defaults for η and α when the spec holds none."""
    space = dict((spec or {}).get("search_space") or {})
    defaults = {
        "learning_rate": {"low": 1e-6, "high": 1e-2, "log": True},
        "awr_temperature": {"low": 0.0, "high": 30.0},
    }
    names = list(PARAM_NAMES) + [name for name in space if name not in PARAM_NAMES]
    axes = []
    for name in names:
        entry = space.get(name) or defaults.get(name) or {}
        try:
            step = entry.get("step")
            axes.append(
                Axis(
                    name=str(name),
                    low=float(entry["low"]),
                    high=float(entry["high"]),
                    log=bool(entry.get("log", False)),
                    integer=str(entry.get("type", "float")) == "int",
                    step=None if step is None else float(step),
                )
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SchemaError(f"search_space.{name}: {err!s} (expected {{low, high, log}})") from None
    return tuple(axes)
