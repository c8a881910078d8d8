"""Durations, byte counts and structures written for people, as a plan's rows and notes show them."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["format_bytes", "format_seconds", "structure_text"]


def structure_text(structure: Any) -> str:
    """``name = value`` of every structural axis, comma-separated (``structure``: a mapping or its pairs)."""
    return ", ".join(f"{name} = {value:,}" for name, value in dict(structure).items())


def format_seconds(seconds: float | None) -> str:
    """A duration for people: ``4.2 s``, ``12.5 min``, ``3.1 h``, ``2.4 d``, ``1.3 y``."""
    if seconds is None or not math.isfinite(seconds):
        return "–"
    for unit, size in (("y", 365 * 86400), ("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size * (2 if unit == "min" else 1):
            return f"{seconds / size:,.1f} {unit}"
    return f"{seconds:.1f} s"


def format_bytes(count: float | None) -> str:
    """A byte count for people: ``512 B``, ``4.0 KiB``, ``1.5 MiB``, ``2.0 GiB``, ``1.1 TiB``."""
    if count is None:
        return "–"
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if count >= size:
            return f"{count / size:,.1f} {unit}"
    return f"{int(count)} B"
