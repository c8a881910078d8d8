"""The design C = {λ^(1), …, λ^(N)}: N = 2^m scrambled-Sobol points in [0, 1]^d mapped into the search space.

The points are drawn once with ``scipy.stats.qmc.Sobol(d=d, scramble=True, seed=sobol_seed).random_base2(m)``, d the
number of swept axes (2 for an (η, α) landscape), and
mapped coordinate-wise into the search space (paper, appendix "Hyperparameters"): a log-scaled x ∈ [a, b] is
x(u) = 10^(log10 a + u (log10 b − log10 a)), a linear one x(u) = a + u (b − a). Coordinate k is swept axis k of
:attr:`SearchSpace.swept_names <gcrl_hpo.landscape.spec.SearchSpace.swept_names>`: η (``learning_rate``), α
(``awr_temperature``), then the extra axes in canonical order, each where it is swept. The same design is enqueued in
every phase.

A pinned axis (``low == high``) is no Sobol coordinate: every point takes its one value. A design over (η, α pinned,
expectile) is therefore the 2-D design over (η, expectile) with α constant, and pinning an axis never moves the
others' points.

An integer axis (``type = "int"``) takes the values of its grid: linear with step s, the n = (b − a) / s + 1 values
a, a + s, …, b each get an equal share of [0, 1): x(u) = a + s · min(⌊u · n⌋, n − 1); on a log scale x(u) is the
log-mapped value above rounded half up to an integer and clipped to [a, b]. A design whose mapped configurations
repeat (only possible when the grid is coarser than the design) is refused with a :class:`SpecError`.

With a base-2 size the scrambled Sobol points form a (t, m, d)-net; for d = 2 a (0, m, 2)-net: every elementary box
[i/2^k, (i+1)/2^k) × [j/2^(m−k), (j+1)/2^(m−k)) holds exactly one point; in particular each coordinate puts exactly one
point into each of the 2^m intervals of width 2^−m (for every d).

The stream behind a seed is SciPy's; the landscape stores the drawn points (:meth:`DesignPoint.to_dict`) so that a
stored design never depends on the SciPy version that reads it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcrl_hpo.landscape.axes import SEARCHABLE_FIELDS, field_type
from gcrl_hpo.landscape.spec import DesignSpec, Dimension, LandscapeSpec, SearchSpace, SpecError

__all__ = ["DesignPoint", "design_from_dicts", "landscape_design", "map_unit", "sobol_design", "sobol_unit_points"]


@dataclass(frozen=True)
class DesignPoint:
    """One configuration λ^(j) of the design.

    Attributes:
        index: j − 1, the point's position in the Sobol sequence (0-based); the trial's configuration index.
        unit: (u_0, …, u_{d−1}) ∈ [0, 1)^d, the Sobol coordinates: one per *swept* axis
            (:attr:`~gcrl_hpo.landscape.spec.SearchSpace.swept_names`), in axis order; a pinned axis has none.
        values: ``{axis name: x_k(u_k)}`` in axis order (η, α, then the extras), pinned axes included (at their one
            value): floats, ints for int axes. These are the Optuna trial params.
    """

    index: int
    unit: tuple[float, ...]
    values: dict[str, float | int] = field(hash=False)

    @property
    def learning_rate(self) -> float:
        """η."""
        return self.values["learning_rate"]

    @property
    def awr_temperature(self) -> float:
        """α."""
        return self.values["awr_temperature"]

    @property
    def params(self) -> dict[str, float | int]:
        """The Optuna trial params, every axis (what is enqueued): ``{"learning_rate": η, "awr_temperature": α, …}``."""
        return dict(self.values)

    def to_dict(self) -> dict[str, Any]:
        """``{"index", "unit": [u_0, …], **values}``: the design record a phase study stores."""
        return {"index": self.index, "unit": list(self.unit), **self.values}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DesignPoint:
        """A stored record (old (η, α) records, d-dimensional ones and ones with pinned axes, which have fewer unit
        coordinates than values); values are typed by their field (η, α and float fields as floats, int fields as
        ints) and put in axis order."""
        names = [key for key in data if key not in ("index", "unit")]
        unknown = [name for name in names if name not in SEARCHABLE_FIELDS]
        if unknown:
            raise ValueError(f"design point {data.get('index')!r}: unknown axis {unknown[0]!r}")
        missing = [name for name in ("learning_rate", "awr_temperature") if name not in data]
        if missing:
            raise ValueError(f"design point {data.get('index')!r}: lacks {missing[0]!r}")
        unit = tuple(float(u) for u in data["unit"])
        if not 1 <= len(unit) <= len(names):
            raise ValueError(
                f"design point {data.get('index')!r}: {len(unit)} unit coordinates for {len(names)} axes {names} "
                "(one per swept axis: at least 1, at most one per axis)"
            )
        values: dict[str, float | int] = {}
        for name in SEARCHABLE_FIELDS:
            if name in data:
                values[name] = int(data[name]) if field_type(name) == "int" else float(data[name])
        return cls(index=int(data["index"]), unit=unit, values=values)


def map_unit(u: float, dimension: Dimension) -> float | int:
    """x(u) for u ∈ [0, 1]: 10^(log10 a + u (log10 b − log10 a)) on a log scale, a + u (b − a) on a linear one.

    The result is clipped to [a, b] so float rounding never puts a point outside the Optuna distribution. An int
    axis gives an int on its grid: linear a + s · min(⌊u · n⌋, n − 1) over its n values; log the log-mapped value
    rounded half up, clipped to [a, b]. A pinned dimension (a = b) gives a for every u.
    """
    a, b = dimension.low, dimension.high
    if dimension.pinned:
        return int(a) if dimension.is_int else float(a)
    if dimension.is_int:
        if dimension.log:
            x = 10.0 ** (math.log10(a) + u * (math.log10(b) - math.log10(a)))
            return int(min(max(math.floor(x + 0.5), a), b))
        step = dimension.grid_step
        n = (b - a) // step + 1
        k = min(max(math.floor(u * n), 0), n - 1)
        return int(a + step * k)
    if dimension.log:
        x = 10.0 ** (math.log10(a) + u * (math.log10(b) - math.log10(a)))
    else:
        x = a + u * (b - a)
    return float(min(max(x, a), b))


def sobol_unit_points(size: int, seed: int, d: int = 2) -> np.ndarray:
    """The first ``size`` = 2^m points of SciPy's scrambled d-dimensional Sobol sequence for ``seed``, ``[size, d]``
    in [0, 1)."""
    try:
        design = DesignSpec(size=size, sobol_seed=seed)
    except SpecError as err:
        raise err.under("design") from None
    if not isinstance(d, int) or isinstance(d, bool) or d < 1:
        raise ValueError(f"d={d!r}: the number of Sobol dimensions must be an integer ≥ 1")
    from scipy.stats import qmc  # scipy.stats takes ~1 s to import: only when a design is drawn

    engine = qmc.Sobol(d=d, scramble=True, seed=design.sobol_seed)
    return engine.random_base2(design.m)


def sobol_design(size: int, seed: int, space: SearchSpace) -> list[DesignPoint]:
    """The design: ``size`` = 2^m scrambled-Sobol points (``seed``) over the swept axes of ``space`` mapped into it,
    in sequence order; every point also carries each pinned axis at its value.

    Deterministic: the same (size, seed, space) gives the same points, in every phase and on every machine with the
    same SciPy. :class:`SpecError` if two points map to the same configuration.
    """
    dims = space.dimensions()
    swept = space.swept_dimensions()
    units = sobol_unit_points(size, seed, len(swept))
    points = []
    seen: dict[tuple[float | int, ...], int] = {}
    for index, row in enumerate(units.tolist()):
        coordinate = dict(zip(swept, row, strict=True))
        values = {name: map_unit(coordinate.get(name, 0.0), dim) for name, dim in dims.items()}
        key = tuple(values.values())
        if key in seen:
            raise SpecError(
                "search_space",
                f"the design repeats a configuration (points {seen[key]} and {index}: {values}): the axes' grids "
                f"hold fewer distinct configurations than the {size} design points. Fix: widen the axes, use a "
                "smaller step, or a smaller design.size",
            )
        seen[key] = index
        points.append(DesignPoint(index=index, unit=tuple(float(u) for u in row), values=values))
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
