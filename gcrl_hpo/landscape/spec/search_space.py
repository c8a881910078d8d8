"""The search space Λ: each axis's domain (:class:`Dimension`) and the set of axes (:class:`SearchSpace`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator

from gcrl_hpo.landscape.axes import MAX_AXES, SAMPLING_GOALS, SEARCHABLE_FIELDS, field_type
from gcrl_hpo.landscape.spec.errors import SpecError, invalid, show_value, unknown_key
from gcrl_hpo.landscape.spec.model import FiniteFloat, StrictBool, StrictInt, dump, rule, spec_section

__all__ = ["DEFAULT_DIMENSIONS", "DIMENSION_TYPES", "PARAM_NAMES", "Dimension", "SearchSpace", "type_rule"]

#: The swept hyperparameters, in design order (Sobol coordinate 0 → η, coordinate 1 → α); also the Optuna param names.
PARAM_NAMES: tuple[str, str] = ("learning_rate", "awr_temperature")
#: The kinds of axis values (:attr:`Dimension.type`).
DIMENSION_TYPES: tuple[str, ...] = ("float", "int")

_NUMBER = "must be a finite number"


@spec_section
class Dimension:
    """One hyperparameter's domain [a, b] = [``low``, ``high``], sampled on a log or linear scale.

    ``low == high`` pins the axis (:attr:`pinned`): every configuration takes that one value (an integer on an int
    axis; > 0 on a log scale), and its Optuna distribution is the single-value ``FloatDistribution(v, v)`` /
    ``IntDistribution(v, v)``. It is stored like any other dimension (:meth:`to_dict`).

    A Sobol coordinate u ∈ [0, 1] maps to x(u) = 10^(log10 a + u (log10 b − log10 a)) on a log scale and to
    x(u) = a + u (b − a) on a linear one (:func:`gcrl_hpo.landscape.design.map_unit`).

    ``type = "int"`` makes an integer axis over the values low, low + step, …, high (``step`` defaults to 1; the
    rules are Optuna's IntDistribution's: integer bounds, (high − low) divisible by step, low ≥ 1 and no step on a
    log scale). ``step`` is only for int axes; :meth:`to_dict` leaves ``type`` and ``step`` out at their defaults.
    """

    low: Annotated[StrictInt | FiniteFloat, rule(_NUMBER)]
    high: Annotated[StrictInt | FiniteFloat, rule(_NUMBER)]
    log: Annotated[StrictBool, rule("must be true or false")] = False
    type: Annotated[Literal["float", "int"], rule('must be one of "float", "int"')] = "float"
    step: Annotated[StrictInt | None, rule("must be an integer ≥ 1")] = None

    def __post_init__(self) -> None:
        if self.type == "float":
            if self.step is not None:
                raise invalid("step", self.step, 'only for integer axes (type = "int"); leave it out')
            object.__setattr__(self, "low", float(self.low))
            object.__setattr__(self, "high", float(self.high))
        else:
            self._check_int_axis()
        if self.log and self.low <= 0:
            raise invalid("low", self.low, "must be > 0 on a log scale (log = true)")
        if self.low > self.high:
            raise invalid(
                "low",
                self.low,
                f"must be < high = {show_value(self.high)} (or equal to it, which pins the axis at that value)",
            )

    def _check_int_axis(self) -> None:
        for name in ("low", "high"):
            if not isinstance(getattr(self, name), int):
                raise invalid(name, getattr(self, name), 'must be an integer on an integer axis (type = "int")')
        if self.step is not None:
            if self.log:
                raise invalid("step", self.step, "must be left out on a log scale (log = true)")
            if self.step < 1:
                raise invalid("step", self.step, "must be an integer ≥ 1")
            if (self.high - self.low) % self.step:
                raise invalid(
                    "step",
                    self.step,
                    f"must divide high − low = {self.high - self.low} (the values are low, low + step, …, high)",
                )
            if self.step == 1:
                object.__setattr__(self, "step", None)
        if self.log and self.low < 1:
            raise invalid("low", self.low, "must be ≥ 1 on an integer log scale (log = true)")

    @property
    def is_int(self) -> bool:
        return self.type == "int"

    @property
    def pinned(self) -> bool:
        """``low == high``: the axis is not swept; every configuration takes :attr:`low`."""
        return self.low == self.high

    @property
    def grid_step(self) -> int:
        """An int axis's step (1 unless given)."""
        return 1 if self.step is None else self.step

    def distribution(self) -> Any:
        """The Optuna distribution: ``FloatDistribution(low, high, log)``, or ``IntDistribution(low, high, log,
        step)`` for an int axis."""
        from optuna.distributions import FloatDistribution, IntDistribution

        if self.is_int:
            return IntDistribution(self.low, self.high, log=self.log, step=self.grid_step)
        return FloatDistribution(self.low, self.high, log=self.log)

    def to_dict(self) -> dict[str, Any]:
        return dump(self, omit_defaults=("type", "step"))


DEFAULT_DIMENSIONS: dict[str, Dimension] = {
    "learning_rate": Dimension(1e-6, 1e-2, log=True),
    "awr_temperature": Dimension(0.0, 30.0, log=False),
}
# What a parameter's values must satisfy for AgentConfig (η > 0, α ≥ 0), whatever the bounds.
_PARAM_FLOOR = {"learning_rate": (0.0, "> 0 (η is a learning rate)"), "awr_temperature": (0.0, "≥ 0 (α ≥ 0)")}
_TYPE_RULE = {
    "int": 'must be "int": {name} is an integer field (give type = "int")',
    "float": 'must be "float" (leave type out): {name} is a real-valued field',
}


def type_rule(name: str) -> str:
    """What ``type`` axis ``name`` must have (its field's kind)."""
    return _TYPE_RULE[field_type(name)].format(name=name)


def _axis_pairs(extra: Any) -> Any:
    """The extra axes as ``(name, dimension)`` pairs (a mapping is accepted)."""
    if isinstance(extra, Mapping):
        return tuple(extra.items())
    if isinstance(extra, (list, tuple)) and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in extra):
        return tuple(tuple(p) for p in extra)
    raise invalid("extra", extra, "must be a mapping {field name: Dimension}")


_DIMENSION = "must be a Dimension (a table with low, high, log)"


@spec_section
class SearchSpace:
    """The domain Λ the design covers: the (η, α) plane Λ_η × Λ_α, times any extra axes.

    Defaults are the paper's: η ∈ [1e-6, 1e-2] log, α ∈ [0, 30], no extra axes. ``extra`` maps further searchable
    fields (:data:`~gcrl_hpo.landscape.axes.SEARCHABLE_FIELDS`, e.g. ``batch_size``, ``expectile``,
    ``sampling.value_p_randomgoal``) to their dimensions; it may be given as a dict and is kept as ``(name,
    Dimension)`` pairs in canonical order (that tuple's order), so two spaces with the same axes are equal whatever
    order they were written in. The axes are η, α, then the extras in that order.

    An axis whose dimension has ``low == high`` is pinned (:attr:`Dimension.pinned`): it is not a Sobol coordinate
    and not an axis of the analysis, but every configuration carries its value. The swept axes
    (:attr:`swept_names`, d = :attr:`ndim` of them, 1 ≤ d ≤ :data:`MAX_AXES`) are the Sobol coordinates in that order
    (coordinate k → swept axis k); at least one must be swept.
    """

    learning_rate: Annotated[Dimension, rule(_DIMENSION)] = DEFAULT_DIMENSIONS["learning_rate"]
    awr_temperature: Annotated[Dimension, rule(_DIMENSION)] = DEFAULT_DIMENSIONS["awr_temperature"]
    extra: Annotated[
        tuple[tuple[str, Dimension], ...],
        BeforeValidator(_axis_pairs),
        rule("must be a mapping {field name: Dimension}"),
    ] = ()

    def __post_init__(self) -> None:
        for name in PARAM_NAMES:
            dim = getattr(self, name)
            if dim.is_int:
                raise invalid(f"{name}.type", dim.type, 'must be "float" (it is a real-valued field)')
            floor, floor_rule = _PARAM_FLOOR[name]
            strict = name == "learning_rate"
            if dim.low < floor or (strict and dim.low <= floor):
                raise invalid(f"{name}.low", dim.low, f"must be {floor_rule}")
        extras = self._checked_extras()
        self._check_counts([getattr(self, name) for name in PARAM_NAMES] + list(extras.values()))
        for triple in SAMPLING_GOALS.values():
            swept = [n for n in triple if n in extras]
            if len(swept) > 1:
                raise SpecError(
                    swept[1],
                    f"at most one of {', '.join(triple)} may be an axis (they sum to 1: sweeping one rescales the "
                    f"other two); {swept[0]} is one already",
                )
        ordered = tuple((name, extras[name]) for name in SEARCHABLE_FIELDS if name in extras)
        object.__setattr__(self, "extra", ordered)

    def _checked_extras(self) -> dict[str, Dimension]:
        extras: dict[str, Dimension] = {}
        for name, dim in self.extra:
            if name in extras:
                raise SpecError(str(name), "given twice")
            if name in PARAM_NAMES:
                raise SpecError(str(name), "always an axis: give it as its own field, not in extra")
            if name not in SEARCHABLE_FIELDS:
                raise unknown_key("", str(name), SEARCHABLE_FIELDS)
            if dim.type != field_type(name):
                raise invalid(f"{name}.type", dim.type, type_rule(name))
            extras[name] = dim
        return extras

    @staticmethod
    def _check_counts(dims: list[Dimension]) -> None:
        swept = sum(not dim.pinned for dim in dims)
        if swept > MAX_AXES:
            pinned = len(dims) - swept
            also = f" ({swept} swept, {pinned} pinned)" if pinned else ""
            raise SpecError(
                None,
                f"{len(dims)} axes{also}: a search space has at most {MAX_AXES} swept axes (η, α and "
                f"{MAX_AXES - 2} more); drop some axes (or set them in [agent_config])",
            )
        if swept == 0:
            raise SpecError(
                None,
                "every axis is pinned (low = high): a landscape needs at least one swept axis. Fix: give one axis "
                "low < high (e.g. [search_space.learning_rate] low = 1e-6, high = 1e-2), or drop the pinned extra "
                "axes and set their values in [agent_config]",
            )

    @classmethod
    def from_dimensions(cls, dimensions: Mapping[str, Dimension]) -> SearchSpace:
        """The space of ``{name: Dimension}`` (η and α default when absent)."""
        dims = dict(dimensions)
        fixed = {name: dims.pop(name) for name in PARAM_NAMES if name in dims}
        return cls(**fixed, extra=dims)

    @property
    def names(self) -> tuple[str, ...]:
        """Every axis (Optuna param name) in design order: η, α, then the extras; pinned axes included (the trials
        carry their values)."""
        return (*PARAM_NAMES, *(name for name, _ in self.extra))

    @property
    def extra_names(self) -> tuple[str, ...]:
        """The axes beyond (η, α), in design order."""
        return tuple(name for name, _ in self.extra)

    @property
    def ndim(self) -> int:
        """d, the number of swept axes (Sobol dimensions): pinned axes are not counted."""
        return len(self.swept_names)

    @property
    def swept_names(self) -> tuple[str, ...]:
        """The swept axes (``low < high``) in design order: the Sobol coordinates and the axes of the analysis."""
        return tuple(name for name, dim in self.dimensions().items() if not dim.pinned)

    @property
    def pinned_names(self) -> tuple[str, ...]:
        """The pinned axes (``low == high``) in design order: every configuration takes their one value."""
        return tuple(name for name, dim in self.dimensions().items() if dim.pinned)

    def swept_dimensions(self) -> dict[str, Dimension]:
        """``{param name: Dimension}`` of the swept axes in design order (the Sobol coordinates)."""
        return {name: dim for name, dim in self.dimensions().items() if not dim.pinned}

    def dimension(self, name: str) -> Dimension:
        """The dimension of axis ``name``; :class:`KeyError` if it is not an axis."""
        dims = self.dimensions()
        if name not in dims:
            raise KeyError(f"{name!r} is not an axis of this search space ({', '.join(dims)})")
        return dims[name]

    def dimensions(self) -> dict[str, Dimension]:
        """``{param name: Dimension}`` in design order (η, α, then the extras)."""
        return {**{name: getattr(self, name) for name in PARAM_NAMES}, **dict(self.extra)}

    def distributions(self) -> dict[str, Any]:
        """Optuna distributions per param in design order: ``FloatDistribution(low, high, log)``, or
        ``IntDistribution(low, high, log, step)`` for an int axis (single-valued, ``low == high``, for a pinned
        one: Optuna's samplers leave those out of their search space and give the value)."""
        return {name: dim.distribution() for name, dim in self.dimensions().items()}

    def to_dict(self) -> dict[str, Any]:
        """``{name: dimension dict}`` in design order; ``sampling.*`` axes under their dotted names."""
        return {name: dim.to_dict() for name, dim in self.dimensions().items()}
