"""The design C = {λ^(1), …, λ^(N)}: N = 2^m scrambled-Sobol points in [0, 1]² mapped to (η, α).

The points are drawn once with ``scipy.stats.qmc.Sobol(d=2, scramble=True, seed=sobol_seed).random_base2(m)`` and
mapped coordinate-wise into the search space (paper, appendix "Hyperparameters"): a log-scaled x ∈ [a, b] is
x(u) = 10^(log10 a + u (log10 b − log10 a)), a linear one x(u) = a + u (b − a). Coordinate 0 is η (``learning_rate``),
coordinate 1 is α (``awr_temperature``). The same design is enqueued in every phase.

With a base-2 size the scrambled Sobol points form a (0, m, 2)-net: every elementary box
[i/2^k, (i+1)/2^k) × [j/2^(m−k), (j+1)/2^(m−k)) holds exactly one point; in particular each coordinate puts exactly one
point into each of the 2^m intervals of width 2^−m.

The stream behind a seed is SciPy's; the landscape stores the drawn points (:meth:`DesignPoint.to_dict`) so that a
stored design never depends on the SciPy version that reads it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import qmc

from gcrl_hpo.landscape.spec import PARAM_NAMES, DesignSpec, Dimension, LandscapeSpec, SearchSpace, SpecError

__all__ = ["DesignPoint", "design_from_dicts", "landscape_design", "map_unit", "sobol_design", "sobol_unit_points"]


@dataclass(frozen=True)
class DesignPoint:
    """One configuration λ^(j) of the design.

    Attributes:
        index: j − 1, the point's position in the Sobol sequence (0-based); the trial's configuration index.
        unit: (u_η, u_α) ∈ [0, 1)², the Sobol coordinates.
        learning_rate: η = x_η(u_η).
        awr_temperature: α = x_α(u_α).
    """

    index: int
    unit: tuple[float, float]
    learning_rate: float
    awr_temperature: float

    @property
    def params(self) -> dict[str, float]:
        """The Optuna trial params ``{"learning_rate": η, "awr_temperature": α}`` (what is enqueued)."""
        return {"learning_rate": self.learning_rate, "awr_temperature": self.awr_temperature}

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "unit": list(self.unit),
            "learning_rate": self.learning_rate,
            "awr_temperature": self.awr_temperature,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DesignPoint:
        u_eta, u_alpha = data["unit"]
        return cls(
            index=int(data["index"]),
            unit=(float(u_eta), float(u_alpha)),
            learning_rate=float(data["learning_rate"]),
            awr_temperature=float(data["awr_temperature"]),
        )


def map_unit(u: float, dimension: Dimension) -> float:
    """x(u) for u ∈ [0, 1]: 10^(log10 a + u (log10 b − log10 a)) on a log scale, a + u (b − a) on a linear one.

    The result is clipped to [a, b] so float rounding never puts a point outside the Optuna distribution.
    """
    a, b = dimension.low, dimension.high
    if dimension.log:
        x = 10.0 ** (math.log10(a) + u * (math.log10(b) - math.log10(a)))
    else:
        x = a + u * (b - a)
    return float(min(max(x, a), b))


def sobol_unit_points(size: int, seed: int) -> np.ndarray:
    """The first ``size`` = 2^m points of SciPy's scrambled 2-D Sobol sequence for ``seed``, ``[size, 2]`` in [0, 1)."""
    try:
        design = DesignSpec(size=size, sobol_seed=seed)
    except SpecError as err:
        raise err.under("design") from None
    engine = qmc.Sobol(d=2, scramble=True, seed=design.sobol_seed)
    return engine.random_base2(design.m)


def sobol_design(size: int, seed: int, space: SearchSpace) -> list[DesignPoint]:
    """The design: ``size`` = 2^m scrambled-Sobol points (``seed``) mapped into ``space``, in sequence order.

    Deterministic: the same (size, seed, space) gives the same points, in every phase and on every machine with the
    same SciPy.
    """
    units = sobol_unit_points(size, seed)
    dims: Sequence[Dimension] = [space.dimensions()[name] for name in PARAM_NAMES]
    points = []
    for index, (u_eta, u_alpha) in enumerate(units.tolist()):
        points.append(
            DesignPoint(
                index=index,
                unit=(float(u_eta), float(u_alpha)),
                learning_rate=map_unit(u_eta, dims[0]),
                awr_temperature=map_unit(u_alpha, dims[1]),
            )
        )
    return points


def landscape_design(spec: LandscapeSpec) -> list[DesignPoint]:
    """The design of a landscape spec: ``sobol_design(spec.design.size, spec.design.sobol_seed, spec.search_space)``."""
    return sobol_design(spec.design.size, spec.design.sobol_seed, spec.search_space)


def design_from_dicts(records: Sequence[Mapping[str, Any]]) -> list[DesignPoint]:
    """A design read back from its stored form (``[point.to_dict() for point in design]``)."""
    points = [DesignPoint.from_dict(r) for r in records]
    if [p.index for p in points] != list(range(len(points))):
        raise ValueError("stored design points must be in index order 0..N-1")
    return points
