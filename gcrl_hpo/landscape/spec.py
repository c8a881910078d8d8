"""Landscape specs: a TOML file (or its JSON-able dict) validated into a frozen :class:`LandscapeSpec`.

A spec names one landscape: one agent × one OGBench dataset × one search space (η, α and up to six more axes,
:mod:`gcrl_hpo.landscape.axes`) × one Sobol design, trained for P phases (studies ``<name>/phase-<i>``). It is stored
as a study user attribute (:meth:`LandscapeSpec.to_dict`) and read back with :func:`spec_from_dict`, so every worker,
on every machine, trains exactly what was stored.

The file format (every table and key is optional except ``name``, ``agent``, ``dataset`` and ``[phases]``)::

    name = "crl-cube"                    # letters, digits, '-', '_', '.'; studies are "<name>/phase-<i>"
    agent = "crl"                        # gciql, gcivl, qrl, crl
    dataset = "cube-single-play-v0"      # an OGBench dataset name
    dataset_dir = "data"                 # optional; default OGBench's ~/.ogbench/data
    seeds = 5                            # training seeds per configuration
    device = "cuda"                      # cpu, cuda, cuda:<i>, mps, xpu
    precision = "bfloat16"               # float32 (default), bfloat16 or tf32: part of the landscape's identity

    [search_space.learning_rate]         # η
    low = 1e-6
    high = 1e-2
    log = true
    [search_space.awr_temperature]       # α
    low = 0.0
    high = 30.0
    log = false
    # Optional extra axes (at most 8 swept; η, α, then these in the fixed order of gcrl_hpo.landscape.axes):
    [search_space.expectile]             # a float AgentConfig field
    low = 0.6
    high = 0.95
    [search_space.batch_size]            # integer fields need type = "int"; step is optional
    low = 256
    high = 1024
    log = true
    type = "int"
    [search_space.sampling.value_p_randomgoal]   # one goal probability; the other two keep their ratio
    low = 0.0
    high = 0.6

    [design]
    size = 64                            # N = 2^m scrambled-Sobol points
    sobol_seed = 0

    [phases]
    steps = [78879, 157758, 236637, 315517]   # end step t_ls(i) of each phase, or:
    # calibrate = true, count = 4, max_steps = 1_000_000, threshold = 0.95, eval_steps = [...]

    [evaluation]
    episodes_per_task = 2                # × OGBench's 5 tasks = 10 episodes per member
    eval_seed = 0

    [agent_config]                       # AgentConfig fields over the agent's defaults
    batch_size = 1024

    [worker]
    members_per_worker = 64              # members (configuration × seed) one worker trains as one batch
    compile = false                      # torch.compile the batched step
    snapshot_seconds = 600               # upload the training state every 10 minutes (0: off)

    [checkpoints]
    keep = "all"                         # all, best, none

Extra axes are checked against the agent: both bounds must give a valid AgentConfig, an axis that changes parameter
shapes (``actor_width``, ``value_width``, ``latent_dim``) needs one phase, and an axis may not also be set in
``[agent_config]`` (``actor_hidden`` there still sets the depth a width axis keeps).

An axis with ``low == high`` is *pinned*: every configuration takes that value (``[search_space.awr_temperature]
low = 10.0, high = 10.0`` fixes α = 10 and sweeps η alone). The Sobol design is drawn over the swept axes only (d of
them, 1 ≤ d ≤ 8), the trials still carry the pinned value as a single-value Optuna distribution, and the analysis
leaves pinned axes out (:attr:`SearchSpace.swept_names`, :attr:`SearchSpace.pinned_names`). A pinned axis is stored
in the same form as a swept one (``{low, high, log[, type, step]}``).

Every error is a :class:`SpecError` naming the field by its dotted path, the value, and what is allowed.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import typing
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcrl_hpo.agents.config import (
    AGENT_NAMES,
    PRECISIONS,
    AgentConfig,
    PrecisionError,
    check_precision,
    default_agent_config,
)
from gcrl_hpo.data.errors import UnknownDatasetError
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.data.names import DatasetName, parse_dataset_name
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.axes import (
    MAX_AXES,
    SAMPLING_GOALS,
    SEARCHABLE_FIELDS,
    SHAPE_FIELDS,
    apply_point,
    axis_value,
    field_type,
    sampling_partners,
)
from gcrl_hpo.landscape.numerics import NUMERICS, check_numerics_value
from gcrl_hpo.landscape.phases import (
    PAPER_MAX_STEPS,
    PAPER_PHASE_COUNT,
    PAPER_THRESHOLD,
    PhaseError,
    calibrated_phase_steps,
    paper_eval_steps,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = [
    "CHECKPOINT_KEEP",
    "DIMENSION_TYPES",
    "MAX_AXES",
    "MAX_DESIGN_SIZE",
    "OGBENCH_TASKS",
    "PARAM_NAMES",
    "CheckpointSpec",
    "DesignSpec",
    "Dimension",
    "EvaluationSpec",
    "LandscapeSpec",
    "PhaseSpec",
    "SearchSpace",
    "SpecError",
    "TuningSpec",
    "WorkerSpec",
    "load_spec",
    "spec_from_dict",
]

#: The swept hyperparameters, in design order (Sobol coordinate 0 → η, coordinate 1 → α); also the Optuna param names.
PARAM_NAMES: tuple[str, str] = ("learning_rate", "awr_temperature")
#: Checkpoint retention policies (see :class:`CheckpointSpec`).
CHECKPOINT_KEEP: tuple[str, ...] = ("all", "best", "none")
#: Evaluation tasks per OGBench environment.
OGBENCH_TASKS = 5
#: The largest design (2^16 configurations): beyond it the storage and the analysis stop being practical.
MAX_DESIGN_SIZE = 1 << 16
#: The kinds of axis values (:attr:`Dimension.type`).
DIMENSION_TYPES: tuple[str, ...] = ("float", "int")
_DEVICE_TYPES = ("cpu", "cuda", "mps", "xpu")
_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_MAX_NAME_LENGTH = 128


class SpecError(GcrlHpoError, ValueError):
    """A landscape spec is invalid; the message names the field (dotted path), its value and what is allowed.

    Attributes:
        field: the dotted path of the offending field (``search_space.learning_rate.low``), or ``None`` for
            problems with the file as a whole (unreadable, malformed TOML).
        problem: the message without the source prefix.
        source: the spec file the error comes from, if any.
    """

    def __init__(self, field: str | None, problem: str, *, source: str | None = None):
        self.field = field
        self.problem = problem
        self.source = source
        text = problem if field is None else f"{field}: {problem}"
        super().__init__(f"{source}: {text}" if source else text)

    def under(self, prefix: str) -> SpecError:
        """The same error for a field nested under ``prefix`` (``design`` + ``size`` → ``design.size``)."""
        nested = prefix if self.field is None else f"{prefix}.{self.field}"
        return SpecError(nested, self.problem, source=self.source)

    def with_source(self, source: str) -> SpecError:
        return SpecError(self.field, self.problem, source=source)


@contextmanager
def _under(prefix: str) -> Iterator[None]:
    try:
        yield
    except SpecError as err:
        raise err.under(prefix) from None


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        value = list(value)
    return repr(value)


def _invalid(name: str, value: Any, allowed: str) -> SpecError:
    return SpecError(name, f"{_show(value)} is invalid: {allowed}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_int(name: str, value: Any, minimum: int) -> int:
    if not _is_int(value) or value < minimum:
        raise _invalid(name, value, f"must be an integer ≥ {minimum}")
    return value


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _invalid(name, value, "must be true or false")
    return value


def _check_float(name: str, value: Any) -> float:
    if not _is_number(value) or not math.isfinite(value):
        raise _invalid(name, value, "must be a finite number")
    return float(value)


def _check_steps(name: str, value: Any, minimum: int = 1) -> tuple[int, ...]:
    allowed = f"must be a non-empty list of strictly increasing integers ≥ {minimum}"
    if not isinstance(value, (list, tuple)) or not value or not all(_is_int(v) for v in value):
        raise _invalid(name, value, allowed)
    if value[0] < minimum or any(b <= a for a, b in zip(value, value[1:], strict=False)):
        raise _invalid(name, value, allowed)
    return tuple(value)


def _unknown_key(path: str, key: str, allowed: Sequence[str]) -> SpecError:
    close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.6)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    where = f"[{path}]" if path else "the top level"
    return SpecError(
        f"{path}.{key}" if path else str(key),
        f"unknown key.{hint} Allowed keys at {where}: {', '.join(allowed)}",
    )


def _check_keys(table: Mapping[str, Any], path: str, allowed: Sequence[str]) -> None:
    for key in table:
        if key not in allowed:
            raise _unknown_key(path, key, allowed)


def _table(parent: Mapping[str, Any], key: str, path: str, allowed: Sequence[str]) -> dict[str, Any]:
    """``parent[key]`` as a table whose keys are all in ``allowed`` (``{}`` when absent)."""
    full = f"{path}.{key}" if path else key
    value = parent.get(key, {})
    if not isinstance(value, Mapping):
        raise SpecError(full, f"{_show(value)} is invalid: must be a table ([{full}]) with keys {', '.join(allowed)}")
    _check_keys(value, full, allowed)
    return dict(value)


@dataclass(frozen=True)
class Dimension:
    """One hyperparameter's domain [a, b] = [``low``, ``high``], sampled on a log or linear scale.

    ``low == high`` pins the axis (:attr:`pinned`): every configuration takes that one value (an integer on an int
    axis; > 0 on a log scale), and its Optuna distribution is the single-value ``FloatDistribution(v, v)`` /
    ``IntDistribution(v, v)``. It is stored like any other dimension (:meth:`to_dict`).

    A Sobol coordinate u ∈ [0, 1] maps to x(u) = 10^(log10 a + u (log10 b − log10 a)) on a log scale and to
    x(u) = a + u (b − a) on a linear one (:func:`gcrl_hpo.landscape.design.map_unit`).

    ``type = "int"`` makes an integer axis over the values low, low + step, …, high (``step`` defaults to 1; the
    rules are Optuna's IntDistribution's: integer bounds, (high − low) divisible by step, low ≥ 1 and no step on a
    log scale). ``step`` is only for int axes. :meth:`to_dict` leaves out ``type`` and ``step`` when they are the
    defaults, so a float axis is stored exactly as before int axes existed.
    """

    low: float
    high: float
    log: bool = False
    type: str = "float"
    step: int | None = None

    def __post_init__(self) -> None:
        if self.type not in DIMENSION_TYPES:
            raise _invalid("type", self.type, f"must be one of {', '.join(map(_show, DIMENSION_TYPES))}")
        _check_bool("log", self.log)
        if self.type == "float":
            if self.step is not None:
                raise _invalid("step", self.step, 'only for integer axes (type = "int"); leave it out')
            object.__setattr__(self, "low", _check_float("low", self.low))
            object.__setattr__(self, "high", _check_float("high", self.high))
        else:
            for name in ("low", "high"):
                if not _is_int(getattr(self, name)):
                    raise _invalid(name, getattr(self, name), 'must be an integer on an integer axis (type = "int")')
            if self.step is not None:
                if self.log:
                    raise _invalid("step", self.step, "must be left out on a log scale (log = true)")
                _check_int("step", self.step, 1)
                if (self.high - self.low) % self.step:
                    raise _invalid(
                        "step",
                        self.step,
                        f"must divide high − low = {self.high - self.low} (the values are low, low + step, …, high)",
                    )
                if self.step == 1:
                    object.__setattr__(self, "step", None)
            if self.log and self.low < 1:
                raise _invalid("low", self.low, "must be ≥ 1 on an integer log scale (log = true)")
        if self.log and self.low <= 0:
            raise _invalid("low", self.low, "must be > 0 on a log scale (log = true)")
        if self.low > self.high:
            raise _invalid(
                "low",
                self.low,
                f"must be < high = {_show(self.high)} (or equal to it, which pins the axis at that value)",
            )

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
        out: dict[str, Any] = {"low": self.low, "high": self.high, "log": self.log}
        if self.type != "float":
            out["type"] = self.type
        if self.step is not None:
            out["step"] = self.step
        return out


_DEFAULT_DIMENSIONS: dict[str, Dimension] = {
    "learning_rate": Dimension(1e-6, 1e-2, log=True),
    "awr_temperature": Dimension(0.0, 30.0, log=False),
}
# What a parameter's values must satisfy for AgentConfig (η > 0, α ≥ 0), whatever the bounds.
_PARAM_FLOOR = {"learning_rate": (0.0, "> 0 (η is a learning rate)"), "awr_temperature": (0.0, "≥ 0 (α ≥ 0)")}
_TYPE_RULE = {
    "int": 'must be "int": {name} is an integer field (give type = "int")',
    "float": 'must be "float" (leave type out): {name} is a real-valued field',
}


@dataclass(frozen=True)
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

    learning_rate: Dimension = _DEFAULT_DIMENSIONS["learning_rate"]
    awr_temperature: Dimension = _DEFAULT_DIMENSIONS["awr_temperature"]
    extra: tuple[tuple[str, Dimension], ...] = ()

    def __post_init__(self) -> None:
        for name in PARAM_NAMES:
            dim = getattr(self, name)
            if not isinstance(dim, Dimension):
                raise _invalid(name, dim, "must be a Dimension (a table with low, high, log)")
            if dim.is_int:
                raise _invalid(f"{name}.type", dim.type, 'must be "float" (it is a real-valued field)')
            floor, rule = _PARAM_FLOOR[name]
            strict = name == "learning_rate"
            if dim.low < floor or (strict and dim.low <= floor):
                raise _invalid(f"{name}.low", dim.low, f"must be {rule}")
        extra = self.extra
        if isinstance(extra, Mapping):
            pairs = list(extra.items())
        elif isinstance(extra, (list, tuple)) and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in extra):
            pairs = [tuple(p) for p in extra]
        else:
            raise _invalid("extra", extra, "must be a mapping {field name: Dimension}")
        extras: dict[str, Dimension] = {}
        for name, dim in pairs:
            if name in PARAM_NAMES or name not in SEARCHABLE_FIELDS or name in extras:
                if name in extras:
                    raise SpecError(str(name), "given twice")
                if name in PARAM_NAMES:
                    raise SpecError(str(name), "always an axis: give it as its own field, not in extra")
                raise _unknown_key("", str(name), SEARCHABLE_FIELDS)
            if not isinstance(dim, Dimension):
                raise _invalid(name, dim, "must be a Dimension (a table with low, high, log, type, step)")
            kind = field_type(name)
            if dim.type != kind:
                raise _invalid(f"{name}.type", dim.type, _TYPE_RULE[kind].format(name=name))
            extras[name] = dim
        dims = [getattr(self, name) for name in PARAM_NAMES] + list(extras.values())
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
        """``{name: dimension dict}`` in design order; ``sampling.*`` axes under their dotted names. For a (η, α)
        space exactly the dict stored before extra axes existed."""
        return {name: dim.to_dict() for name, dim in self.dimensions().items()}


@dataclass(frozen=True)
class DesignSpec:
    """The configuration set C: N = ``size`` = 2^m scrambled-Sobol points drawn with ``sobol_seed``."""

    size: int = 64
    sobol_seed: int = 0

    def __post_init__(self) -> None:
        if not _is_int(self.size) or self.size < 2 or self.size & (self.size - 1):
            raise _invalid("size", self.size, "must be a power of two 2^m ≥ 2 (2, 4, 8, 16, 32, 64, 128, …)")
        if self.size > MAX_DESIGN_SIZE:
            raise _invalid(
                "size",
                self.size,
                f"must be at most 2^16 = {MAX_DESIGN_SIZE} configurations (the paper uses 64; every configuration is "
                "one trial per phase)",
            )
        _check_int("sobol_seed", self.sobol_seed, 0)

    @property
    def m(self) -> int:
        """log2 of the design size."""
        return self.size.bit_length() - 1

    def to_dict(self) -> dict[str, Any]:
        return {"size": self.size, "sobol_seed": self.sobol_seed}


@dataclass(frozen=True)
class PhaseSpec:
    """How the phase end steps t_ls(1..P) are set: given (``steps``) or calibrated (``calibrate = true``).

    Calibration trains the agent's default configuration for ``max_steps``, evaluates it at ``eval_steps`` (default:
    the paper's grid scaled to ``max_steps``, :func:`~gcrl_hpo.landscape.phases.paper_eval_steps`), and splits the
    last step reaching ``threshold`` × the final success into ``count`` equal phases
    (:func:`~gcrl_hpo.landscape.phases.calibrated_phase_steps`). The calibration fields are unused with ``steps``.
    """

    steps: tuple[int, ...] | None = None
    calibrate: bool = False
    count: int = PAPER_PHASE_COUNT
    max_steps: int = PAPER_MAX_STEPS
    threshold: float = PAPER_THRESHOLD
    eval_steps: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _check_bool("calibrate", self.calibrate)
        if self.steps is not None and self.calibrate:
            raise _invalid("calibrate", True, "give either steps = [...] or calibrate = true, not both")
        if self.steps is None and not self.calibrate:
            raise SpecError(
                None,
                "no phase end steps: give steps = [t_1, …, t_P] (e.g. the paper's table) or calibrate = true",
            )
        if self.steps is not None:
            object.__setattr__(self, "steps", _check_steps("steps", self.steps))
            return
        _check_int("count", self.count, 1)
        if not _is_int(self.max_steps) or self.max_steps < self.count:
            raise _invalid("max_steps", self.max_steps, f"must be an integer ≥ count = {self.count}")
        threshold = _check_float("threshold", self.threshold)
        if not 0.0 < threshold <= 1.0:
            raise _invalid("threshold", self.threshold, "must lie in (0, 1] (the paper's 0.95)")
        object.__setattr__(self, "threshold", threshold)
        if self.eval_steps:
            eval_steps = list(_check_steps("eval_steps", self.eval_steps))
        else:
            eval_steps = paper_eval_steps(self.max_steps)
        if eval_steps[-1] != self.max_steps:
            raise _invalid("eval_steps", self.eval_steps, f"must end at max_steps = {self.max_steps}")
        object.__setattr__(self, "eval_steps", tuple(eval_steps))

    @property
    def num_phases(self) -> int:
        """P: ``len(steps)``, or ``count`` when calibrated."""
        return len(self.steps) if self.steps is not None else self.count

    def end_steps(self, eval_steps: Sequence[int] | None = None, success: Sequence[float] | None = None) -> list[int]:
        """The phase end steps: the given ``steps``, or calibrated from the reference curve.

        With ``calibrate = true`` the reference curve ``(eval_steps, success)`` is required (it is measured on
        ``eval_steps``); with explicit steps it must not be given (:class:`~gcrl_hpo.landscape.phases.PhaseError`).
        """
        if self.steps is not None:
            if eval_steps is not None or success is not None:
                raise PhaseError("the spec gives its phase steps; a calibration curve is not used, do not pass one")
            return list(self.steps)
        if eval_steps is None or success is None:
            raise PhaseError(
                "the spec calibrates its phases (calibrate = true): "
                "pass the reference run's curve (eval_steps, success)"
            )
        return calibrated_phase_steps(eval_steps, success, self.count, self.threshold)

    def to_dict(self) -> dict[str, Any]:
        if self.steps is not None:
            return {"steps": list(self.steps)}
        return {
            "calibrate": True,
            "count": self.count,
            "max_steps": self.max_steps,
            "threshold": self.threshold,
            "eval_steps": list(self.eval_steps),
        }


POLICY_DTYPES = ("float64", "float32")


@dataclass(frozen=True)
class EvaluationSpec:
    """Evaluation of each member: ``episodes_per_task`` episodes in each of OGBench's 5 tasks, seeded by ``eval_seed``.

    The default 2 gives the paper's K = 10 evaluation episodes per member. ``max_episode_steps`` shortens the
    environment's time limit (OGBench's: 1000 for mazes, 200 cube-single, …); leave it out for the benchmark's own.
    ``policy_dtype`` is the precision of policy inference: ``"float64"`` (default) makes every episode independent of
    which members share the batch and of the machine's matrix kernels (:mod:`gcrl_hpo.evaluation`); ``"float32"`` is
    about twice as fast for large actors on a CPU (the calls read every member's weights) but a retried or
    differently batched trial may then differ in the last bit of an action.
    """

    episodes_per_task: int = 2
    eval_seed: int = 0
    max_episode_steps: int | None = None
    policy_dtype: str = "float64"

    def __post_init__(self) -> None:
        _check_int("episodes_per_task", self.episodes_per_task, 1)
        _check_int("eval_seed", self.eval_seed, 0)
        if self.max_episode_steps is not None:
            _check_int("max_episode_steps", self.max_episode_steps, 1)
        if self.policy_dtype not in POLICY_DTYPES:
            raise _invalid("policy_dtype", self.policy_dtype, f"must be one of {', '.join(map(_show, POLICY_DTYPES))}")

    @property
    def torch_policy_dtype(self) -> Any:
        import torch

        return getattr(torch, self.policy_dtype)

    @property
    def episodes_per_member(self) -> int:
        """K, the evaluation episodes per member over OGBench's 5 tasks."""
        return OGBENCH_TASKS * self.episodes_per_task

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"episodes_per_task": self.episodes_per_task, "eval_seed": self.eval_seed}
        if self.max_episode_steps is not None:
            out["max_episode_steps"] = self.max_episode_steps
        if self.policy_dtype != "float64":
            out["policy_dtype"] = self.policy_dtype
        return out


@dataclass(frozen=True)
class WorkerSpec:
    """How much one worker trains at once: at most ``members_per_worker`` members (configuration × seed pairs).

    A worker claims whole trials (all seeds of a configuration), so it claims at most
    :meth:`LandscapeSpec.trials_per_claim` = ⌊members_per_worker / seeds⌋ trials at a time. ``compile`` runs the
    batched step through ``torch.compile`` (worth it for long phases; tens of seconds of compilation per worker).
    ``snapshot_seconds``: every this many seconds a worker uploads its whole batched training state as a snapshot
    artifact of the trials it trains, so a preempted or released trial resumes from there (0: no snapshots).
    All three are execution settings (:mod:`gcrl_hpo.landscape.execution`): each machine may choose its own.
    """

    members_per_worker: int = 64
    compile: bool = False
    snapshot_seconds: float = 600.0

    def __post_init__(self) -> None:
        _check_int("members_per_worker", self.members_per_worker, 1)
        _check_bool("compile", self.compile)
        seconds = _check_float("snapshot_seconds", self.snapshot_seconds)
        if seconds < 0:
            raise _invalid("snapshot_seconds", self.snapshot_seconds, "must be ≥ 0 (seconds; 0 turns snapshots off)")
        object.__setattr__(self, "snapshot_seconds", seconds)

    def to_dict(self) -> dict[str, Any]:
        return {
            "members_per_worker": self.members_per_worker,
            "compile": self.compile,
            "snapshot_seconds": self.snapshot_seconds,
        }


@dataclass(frozen=True)
class DiagnosticsSpec:
    """The probe of the extraction diagnostics: ``batches`` validation batches of ``batch_size`` anchors (the paper:
    10 × 256), each anchor's matched goal ranked against negatives of the kind ``negative_goals``:

    * ``"cross"`` (the default, the paper's implementation): the ``B × B`` cross-goal matrix of the batch, i.e. the
      other anchors' matched goals, K = ``batch_size`` − 1 (255 at B = 256); ``negatives`` is then K and need not be
      given;
    * ``"random"``: ``negatives`` = K uniformly random valid states of the ``-val`` split per anchor (default 255).

    Naming ``negatives`` = K without ``negative_goals`` means K random goals (what the field has always meant), so a
    spec stored before ``negative_goals`` existed (it always carries ``negatives``) reads back as ``"random"``, as it
    was trained; a spec that names neither gets ``"cross"``. Both fields are identity (they change the numbers).
    Smaller probes cost proportionally less (M × batches × batch_size × (K + 1) advantage evaluations)."""

    #: The kinds of negatives; the paper's K for random ones.
    NEGATIVE_GOALS: typing.ClassVar[tuple[str, ...]] = ("cross", "random")
    PAPER_NEGATIVES: typing.ClassVar[int] = 255

    batches: int = 10
    batch_size: int = 256
    negatives: int | None = None
    negative_goals: str | None = None

    def __post_init__(self) -> None:
        _check_int("batches", self.batches, 1)
        _check_int("batch_size", self.batch_size, 2)
        kind = self.negative_goals
        if kind is None:
            kind = "random" if self.negatives is not None else "cross"
        if kind not in self.NEGATIVE_GOALS:
            allowed = ", ".join(_show(k) for k in self.NEGATIVE_GOALS)
            raise _invalid("negative_goals", kind, f"must be one of {allowed} (cross: the paper's B × B matrix)")
        if kind == "cross":
            if self.negatives is not None and self.negatives != self.batch_size - 1:
                raise _invalid(
                    "negatives",
                    self.negatives,
                    f'with negative_goals = "cross" the negatives are the other batch_size − 1 = '
                    f"{self.batch_size - 1} anchors' goals; leave negatives out (or use negative_goals = "
                    '"random" for K random goals)',
                )
            negatives = self.batch_size - 1
        else:
            negatives = _check_int("negatives", self.PAPER_NEGATIVES if self.negatives is None else self.negatives, 1)
        object.__setattr__(self, "negative_goals", kind)
        object.__setattr__(self, "negatives", negatives)

    def to_dict(self) -> dict[str, Any]:
        return {
            "batches": self.batches,
            "batch_size": self.batch_size,
            "negatives": self.negatives,
            "negative_goals": self.negative_goals,
        }


#: Optuna samplers ``gcrl-hpo tune`` can propose configurations with.
TUNING_SAMPLERS: tuple[str, ...] = ("tpe", "gp", "cmaes", "random", "sobol")
#: How a tuning study's phase i+1 chooses its configurations and where they start.
PROMOTIONS: tuple[str, ...] = ("halving", "best")


@dataclass(frozen=True)
class TuningSpec:
    """``[tuning]``: phase-wise HPO with an Optuna sampler (``gcrl-hpo tune``) instead of a fixed design.

    Attributes:
        sampler: ``tpe`` (Optuna's TPESampler, constant liar), ``gp``, ``cmaes``, ``random`` or ``sobol``
            (QMCSampler): what proposes configurations in the search space.
        trials: configurations of phase 1 (``halving``) or of every phase (``best``).
        promotion: ``halving`` (successive halving: phase i+1 keeps the top ⌈n_i / reduction⌉ configurations of
            phase i, each continuing its own checkpoints) or ``best`` (the paper's rule: phase i+1 proposes
            ``trials`` new configurations, each starting from phase i's best trial's checkpoints).
        reduction: halving's η ≥ 2.
        sampler_seed: the sampler's seed (each proposal batch's sampler is seeded by it, the phase and the batch's
            first trial number, so a single tuner is reproducible and parallel tuners differ).
    """

    sampler: str = "tpe"
    trials: int = 16
    promotion: str = "halving"
    reduction: int = 3
    sampler_seed: int = 0

    def __post_init__(self) -> None:
        if self.sampler not in TUNING_SAMPLERS:
            raise _invalid("sampler", self.sampler, f"must be one of {', '.join(TUNING_SAMPLERS)}")
        _check_int("trials", self.trials, 1)
        if self.promotion not in PROMOTIONS:
            raise _invalid(
                "promotion",
                self.promotion,
                "must be 'halving' (successive halving: keep the top 1/reduction, each from its own checkpoint) or "
                "'best' (every configuration of phase i+1 starts from phase i's best)",
            )
        _check_int("reduction", self.reduction, 2)
        _check_int("sampler_seed", self.sampler_seed, 0)

    def phase_size(self, phase: int) -> int:
        """How many configurations phase ``phase`` (1-based) trains: ``trials``, or under halving
        n_1 = ``trials``, n_(i+1) = ⌈n_i / reduction⌉."""
        size = self.trials
        if self.promotion == "halving":
            for _ in range(phase - 1):
                size = -(-size // self.reduction)
        return size

    def to_dict(self) -> dict[str, Any]:
        return {
            "sampler": self.sampler,
            "trials": self.trials,
            "promotion": self.promotion,
            "reduction": self.reduction,
            "sampler_seed": self.sampler_seed,
        }


@dataclass(frozen=True)
class CheckpointSpec:
    """Which member checkpoints are kept in the artifact store once a phase is complete.

    * ``"all"`` (default): every member checkpoint of every phase (any trial can be resumed or inspected later);
    * ``"best"``: per phase, only the best trial's member checkpoints (phase i's best is phase i+1's start; the final
      phase's best is the landscape's result); the others are deleted when the phase completes;
    * ``"none"``: only what the next phase still needs to start (the best trial's checkpoints of the last completed
      phase, deleted when the following phase completes); after the final phase nothing is kept.
    """

    keep: str = "all"

    def __post_init__(self) -> None:
        if self.keep not in CHECKPOINT_KEEP:
            raise _invalid("keep", self.keep, f"must be one of {', '.join(_show(k) for k in CHECKPOINT_KEEP)}")

    def to_dict(self) -> dict[str, Any]:
        return {"keep": self.keep}


# ---------------------------------------------------------------------------------------------------------------------
# Agent overrides: [agent_config] fields checked against AgentConfig's field types, then through AgentConfig itself.

_AGENT_FIELDS: dict[str, Any] = typing.get_type_hints(AgentConfig)
# The sampler's discount is always the agent's (AgentConfig sets it), so it is not a sampling override.
_SAMPLING_FIELDS: dict[str, Any] = {
    k: v for k, v in typing.get_type_hints(GoalSamplingConfig).items() if k != "discount"
}


def _check_typed(name: str, value: Any, kind: Any) -> Any:
    """``value`` checked against the field type ``kind`` and converted to its JSON form (tuples → lists)."""
    if kind is bool:
        return _check_bool(name, value)
    if kind is int:
        if not _is_int(value):
            raise _invalid(name, value, "must be an integer")
        return value
    if kind is float:
        return _check_float(name, value)
    if kind is str:
        if not isinstance(value, str):
            raise _invalid(name, value, "must be a string")
        return value
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, (list, tuple)) or not value or not all(_is_int(v) and v >= 1 for v in value):
            raise _invalid(name, value, "must be a non-empty list of positive integer layer widths, e.g. [256, 256]")
        return list(value)
    raise _invalid(name, value, f"has unsupported type {kind}")  # pragma: no cover - AgentConfig has no other types


def _sampling_overrides(value: Any, default: GoalSamplingConfig) -> dict[str, Any]:
    path = "agent_config.sampling"
    allowed = list(_SAMPLING_FIELDS)
    if not isinstance(value, Mapping):
        raise _invalid(path, value, f"must be a table ([{path}]) with keys {', '.join(allowed)}")
    if "discount" in value:
        raise _invalid(
            f"{path}.discount", value["discount"], "not settable: the sampler uses the agent's γ (set discount)"
        )
    _check_keys(value, path, allowed)
    out = {key: _check_typed(f"{path}.{key}", v, _SAMPLING_FIELDS[key]) for key, v in value.items()}
    try:
        dataclasses.replace(default, **out)
    except ValueError as err:
        named = [k for k in allowed if f"GoalSamplingConfig.{k}" in str(err)]
        raise SpecError(f"{path}.{named[0]}" if named else path, f"invalid goal sampling: {err}") from None
    return out


def _agent_overrides(agent: str, overrides: Any) -> dict[str, Any]:
    """Validate the ``[agent_config]`` table for ``agent``; returns it in JSON form (tuples as lists)."""
    allowed = list(_AGENT_FIELDS)
    if not isinstance(overrides, Mapping):
        raise _invalid("agent_config", overrides, f"must be a table of AgentConfig fields: {', '.join(allowed)}")
    _check_keys(overrides, "agent_config", allowed)
    default = default_agent_config(agent)
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if key == "sampling":
            out[key] = _sampling_overrides(value, default.sampling)
            continue
        out[key] = _check_typed(f"agent_config.{key}", value, _AGENT_FIELDS[key])
        try:
            _apply_overrides(default, {key: out[key]})
        except ValueError as err:
            # AgentConfig says "agent config field <key>=<value> is invalid: must be ..."; keep the rule.
            rule = re.split(r"(?: is invalid)?: (?=must)", str(err))[-1]
            raise _invalid(f"agent_config.{key}", value, rule) from None
    try:
        config = _apply_overrides(default, out)
    except ValueError as err:
        raise SpecError("agent_config", f"the overrides together are invalid: {err}") from None
    if config.extractor != "awr" and agent == "gcivl":
        raise _invalid(
            "agent_config.extractor",
            config.extractor,
            "must be 'awr' for gcivl: it learns no Q function, so DDPG+BC has nothing to climb (use gciql, qrl or crl)",
        )
    return out


def _apply_overrides(config: AgentConfig, overrides: Mapping[str, Any]) -> AgentConfig:
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in ("actor_hidden", "value_hidden"):
            changes[key] = tuple(value)
        elif key == "sampling":
            changes[key] = dataclasses.replace(config.sampling, **value)
        else:
            changes[key] = value
    return config.replace(**changes)


# ---------------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class LandscapeSpec:
    """One landscape: agent × dataset × search space × Sobol design × phases (see the module docstring for the file).

    Attributes:
        name: the landscape's name; its phase studies are ``<name>/phase-<i>``.
        agent: ``gciql``, ``gcivl``, ``qrl`` or ``crl`` (stored lower-case).
        dataset: an OGBench dataset name, e.g. ``cube-single-play-v0``.
        dataset_dir: where the dataset files are (relative paths resolve against the working directory of the process
            that loads the data, not the spec file); ``None``: OGBench's default ``~/.ogbench/data``.
        search_space: the domain: η, α and any extra axes.
        design: the Sobol design's size N = 2^m and seed.
        seeds: training seeds per configuration (members per trial).
        phases: the phase end steps t_ls(i), given or calibrated.
        evaluation: episodes per task and the evaluation seed.
        agent_overrides: the ``[agent_config]`` table: AgentConfig fields over the agent's defaults (JSON form).
        device: the torch device members train on (``cpu``, ``cuda``, ``cuda:1``, ``mps``, ``xpu``).
        precision: ``float32``, ``bfloat16`` or ``tf32`` (:mod:`gcrl_hpo.agents.precision`). It changes the numbers a
            trial produces, so it is part of the landscape's identity (unlike ``device``).
        worker: how many members a worker trains as one batch.
        checkpoints: which member checkpoints are kept.
        tuning: ``[tuning]`` (:class:`TuningSpec`): a tuning study for ``gcrl-hpo tune`` (a sampler proposes the
            configurations; ``[design]`` is unused), or ``None`` for a landscape.
    """

    name: str
    agent: str
    dataset: str
    phases: PhaseSpec
    dataset_dir: str | None = None
    search_space: SearchSpace = field(default_factory=SearchSpace)
    design: DesignSpec = field(default_factory=DesignSpec)
    seeds: int = 5
    evaluation: EvaluationSpec = field(default_factory=EvaluationSpec)
    agent_overrides: Mapping[str, Any] = field(default_factory=dict, hash=False)
    device: str = "cpu"
    precision: str = "float32"
    worker: WorkerSpec = field(default_factory=WorkerSpec)
    checkpoints: CheckpointSpec = field(default_factory=CheckpointSpec)
    diagnostics: DiagnosticsSpec = field(default_factory=DiagnosticsSpec)
    tuning: TuningSpec | None = None

    def __post_init__(self) -> None:
        if (
            not isinstance(self.name, str)
            or len(self.name) > _MAX_NAME_LENGTH
            or not _NAME_PATTERN.fullmatch(self.name)
        ):
            raise _invalid(
                "name",
                self.name,
                f"must be 1–{_MAX_NAME_LENGTH} characters of letters, digits, '-', '_' and '.', starting with a "
                "letter or digit (it prefixes the study names '<name>/phase-<i>')",
            )
        agents = ", ".join(sorted(AGENT_NAMES))
        if not isinstance(self.agent, str) or self.agent.lower() not in AGENT_NAMES:
            raise _invalid("agent", self.agent, f"must be one of {agents}")
        object.__setattr__(self, "agent", self.agent.lower())
        if not isinstance(self.dataset, str):
            raise _invalid("dataset", self.dataset, "must be an OGBench dataset name, e.g. 'cube-single-play-v0'")
        try:
            parse_dataset_name(self.dataset)
        except UnknownDatasetError as err:
            raise SpecError("dataset", str(err)) from None
        if self.dataset_dir is not None and (not isinstance(self.dataset_dir, str) or not self.dataset_dir):
            raise _invalid("dataset_dir", self.dataset_dir, "must be a non-empty path string (or left out)")
        for name, kind in (
            ("search_space", SearchSpace),
            ("design", DesignSpec),
            ("phases", PhaseSpec),
            ("evaluation", EvaluationSpec),
            ("worker", WorkerSpec),
            ("checkpoints", CheckpointSpec),
            ("diagnostics", DiagnosticsSpec),
        ):
            if not isinstance(getattr(self, name), kind):
                raise _invalid(name, getattr(self, name), f"must be a {kind.__name__}")
        _check_int("seeds", self.seeds, 1)
        _check_device(self.device)
        try:
            if not isinstance(self.precision, str):
                raise PrecisionError(self.precision)
            object.__setattr__(self, "precision", check_precision(self.precision))
        except PrecisionError:
            raise _invalid("precision", self.precision, f"must be one of {', '.join(PRECISIONS)}") from None
        if self.worker.members_per_worker < self.seeds:
            raise _invalid(
                "worker.members_per_worker",
                self.worker.members_per_worker,
                f"must be ≥ seeds = {self.seeds}: a worker trains all seeds of a configuration in one batch",
            )
        if self.tuning is not None and not isinstance(self.tuning, TuningSpec):
            raise _invalid("tuning", self.tuning, "must be a TuningSpec (a [tuning] table)")
        object.__setattr__(self, "agent_overrides", _agent_overrides(self.agent, self.agent_overrides))
        _check_axes(self)

    # -- derived ------------------------------------------------------------------------------------------------------

    @property
    def dataset_name(self) -> DatasetName:
        """The parsed OGBench dataset name (environment, family, …)."""
        return parse_dataset_name(self.dataset)

    @property
    def num_phases(self) -> int:
        """P, the number of phases (studies)."""
        return self.phases.num_phases

    @property
    def trials_per_claim(self) -> int:
        """The most trials (configurations) a worker claims at once: ⌊members_per_worker / seeds⌋ ≥ 1."""
        return self.worker.members_per_worker // self.seeds

    def agent_config(self) -> AgentConfig:
        """The agent's default :class:`AgentConfig` with the ``[agent_config]`` overrides applied."""
        return _apply_overrides(default_agent_config(self.agent), self.agent_overrides)

    def study_name(self, phase_index: int) -> str:
        """The Optuna study of phase ``phase_index`` (1-based): ``<name>/phase-<i>``."""
        if not _is_int(phase_index) or not 1 <= phase_index <= self.num_phases:
            raise ValueError(f"phase index {phase_index!r}: must be an integer in 1..{self.num_phases} (1-based)")
        return f"{self.name}/phase-{phase_index}"

    # -- serialisation ------------------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The spec as a JSON-able dict in the file's layout, every default written out; :func:`spec_from_dict`
        reads it back to an equal spec."""
        out: dict[str, Any] = {"name": self.name, "agent": self.agent, "dataset": self.dataset}
        if self.dataset_dir is not None:
            out["dataset_dir"] = self.dataset_dir
        out.update(
            {
                "seeds": self.seeds,
                "device": self.device,
                "precision": self.precision,
                "numerics": NUMERICS,  # the code's numerics revision (gcrl_hpo.landscape.numerics), a record only
                "search_space": self.search_space.to_dict(),
                "design": self.design.to_dict(),
                "phases": self.phases.to_dict(),
                "evaluation": self.evaluation.to_dict(),
                "agent_config": _json_copy(self.agent_overrides),
                "worker": self.worker.to_dict(),
                "checkpoints": self.checkpoints.to_dict(),
                "diagnostics": self.diagnostics.to_dict(),
            }
        )
        if self.tuning is not None:  # only then: a landscape's stored spec is what it always was
            out["tuning"] = self.tuning.to_dict()
        return out


def _check_axes(spec: LandscapeSpec) -> None:
    """The extra axes against the spec's agent, [agent_config] and phases (what SearchSpace alone cannot check)."""
    base = spec.agent_config()
    overrides = spec.agent_overrides
    for name, dim in spec.search_space.extra:
        path = f"search_space.{name}"
        if name.startswith("sampling."):
            key = name.removeprefix("sampling.")
            overlap = key in (overrides.get("sampling") or {})
            where = f"agent_config.sampling.{key}"
        else:
            overlap = name in overrides
            where = f"agent_config.{name}"
        if overlap:
            raise SpecError(
                path,
                f"is an axis and also set in [agent_config] ({where}); which one applies is ambiguous: remove "
                f"{where} (the axis sets it per configuration)",
            )
        own_checkpoints = spec.tuning is not None and spec.tuning.promotion == "halving"
        if name in SHAPE_FIELDS and spec.num_phases > 1 and not own_checkpoints and not dim.pinned:
            raise SpecError(
                path,
                f"changes parameter shapes, but the spec has {spec.num_phases} phases: every phase after the first "
                "continues all configurations from the best configuration's checkpoint, which has one shape. Fix: "
                "use one phase (phases.steps = [t]), set it in [agent_config], or tune it (gcrl-hpo tune with "
                "[tuning] promotion = 'halving': each configuration continues its own checkpoints)",
            )
        if name.startswith("sampling."):
            partners = sampling_partners(name)
            if all(axis_value(base, n) == 0 for n in partners):
                raise SpecError(
                    path,
                    f"cannot be swept: {partners[0]} and {partners[1]} are both 0 in the {spec.agent} configuration, "
                    "so there is no ratio to rescale them by (they must sum to 1 − p). Fix: set one of them "
                    f"> 0 in [agent_config.sampling], or sweep one of them instead",
                )
        for bound in ("low", "high"):
            value = getattr(dim, bound)
            try:
                apply_point(base, {name: value})
            except ValueError as err:
                rule = re.split(r"(?: is invalid)?: (?=must)", str(err))[-1]
                raise _invalid(
                    f"{path}.{bound}", value, f"gives an invalid {spec.agent} configuration: {rule}"
                ) from None


def _json_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _json_copy(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_copy(v) for v in value]
    return value


def _check_device(device: Any) -> None:
    allowed = "must be a torch device: cpu, cuda, cuda:<index>, mps or xpu"
    if not isinstance(device, str):
        raise _invalid("device", device, allowed)
    kind, _, index = device.partition(":")
    if kind not in _DEVICE_TYPES or (index and (not index.isdigit() or kind in ("cpu", "mps"))) or device.endswith(":"):
        raise _invalid("device", device, allowed)


# ---------------------------------------------------------------------------------------------------------------------
# Parsing: tables and keys (unknown keys, missing required fields) here; values are checked by the dataclasses.

_TOP_KEYS = (
    "name",
    "agent",
    "dataset",
    "dataset_dir",
    "seeds",
    "device",
    "precision",
    "numerics",
    "search_space",
    "design",
    "phases",
    "evaluation",
    "agent_config",
    "worker",
    "checkpoints",
    "diagnostics",
    "tuning",
)
_DIMENSION_KEYS = ("low", "high", "log", "type", "step")
_PHASE_KEYS = ("steps", "calibrate", "count", "max_steps", "threshold", "eval_steps")
_CALIBRATION_KEYS = ("count", "max_steps", "threshold", "eval_steps")


def _search_space_tables(data: Mapping[str, Any]) -> dict[str, Any]:
    """``[search_space]`` flattened to ``{axis name: table}``: ``[search_space.sampling.<p>]`` and the stored form
    ``"sampling.<p>"`` both become ``sampling.<p>``; unknown names are refused with a suggestion."""
    value = data.get("search_space", {})
    if not isinstance(value, Mapping):
        raise SpecError(
            "search_space",
            f"{_show(value)} is invalid: must be a table ([search_space]) of axes {', '.join(SEARCHABLE_FIELDS)}",
        )
    flat: dict[str, Any] = {}
    for key, table in value.items():
        if key == "sampling" and isinstance(table, Mapping):
            for sub, entry in table.items():
                flat[f"sampling.{sub}"] = entry
        else:
            flat[str(key)] = table
    for key in flat:
        if key not in SEARCHABLE_FIELDS:
            raise _unknown_key("search_space", key, SEARCHABLE_FIELDS)
    return flat


def _parse_search_space(data: Mapping[str, Any]) -> SearchSpace:
    table = _search_space_tables(data)
    dims: dict[str, Dimension] = {}
    for name in SEARCHABLE_FIELDS:
        if name not in table and name not in PARAM_NAMES:
            continue
        path = f"search_space.{name}"
        entries = _table(table, name, "search_space", _DIMENSION_KEYS)
        kind = field_type(name)
        if entries.get("type", "float") != kind or (kind == "int" and "type" not in entries):
            shown = entries.get("type")
            if shown is None:
                raise SpecError(f"{path}.type", f"missing: {_TYPE_RULE[kind].format(name=name)}")
            raise _invalid(f"{path}.type", shown, _TYPE_RULE[kind].format(name=name))
        if name in PARAM_NAMES:
            entries = {**_DEFAULT_DIMENSIONS[name].to_dict(), **entries}
        else:
            missing = [key for key in ("low", "high") if key not in entries]
            if missing:
                raise SpecError(
                    f"{path}.{missing[0]}", "missing: an extra axis needs both bounds (low = ..., high = ...)"
                )
        with _under(path):
            dims[name] = Dimension(**entries)
    with _under("search_space"):
        return SearchSpace.from_dimensions(dims)


def _parse_phases(data: Mapping[str, Any]) -> PhaseSpec:
    if "phases" not in data:
        raise SpecError(
            "phases",
            "missing: give a [phases] table with steps = [t_1, …, t_P] (e.g. the paper's table) or calibrate = true",
        )
    table = _table(data, "phases", "", _PHASE_KEYS)
    if "steps" in table and table.get("calibrate") is not True:
        for key in _CALIBRATION_KEYS:
            if key in table:
                raise _invalid(
                    f"phases.{key}",
                    table[key],
                    "only used with calibrate = true (with steps, P = len(steps) and the steps are given)",
                )
    if "steps" in table and isinstance(table["steps"], list):
        table["steps"] = tuple(table["steps"])
    if "eval_steps" in table and isinstance(table["eval_steps"], list):
        table["eval_steps"] = tuple(table["eval_steps"])
    with _under("phases"):
        return PhaseSpec(**table)


def spec_from_dict(data: Mapping[str, Any], *, source: str | None = None) -> LandscapeSpec:
    """Validate a spec dict (a parsed TOML file, or :meth:`LandscapeSpec.to_dict` read back from storage).

    ``source`` (e.g. the file name) prefixes error messages. Raises :class:`SpecError`.
    """
    try:
        return _parse(data)
    except SpecError as err:
        raise (err.with_source(source) if source else err) from None


def _parse(data: Mapping[str, Any]) -> LandscapeSpec:
    if not isinstance(data, Mapping):
        raise SpecError(None, f"a landscape spec must be a table (dict), got {type(data).__name__}")
    _check_keys(data, "", _TOP_KEYS)
    for key in ("name", "agent", "dataset"):
        if key not in data:
            raise SpecError(key, f"missing: every landscape spec needs {key} = ... ({_REQUIRED_HINT[key]})")
    sections: dict[str, Any] = {"search_space": _parse_search_space(data), "phases": _parse_phases(data)}
    for key, kind in (
        ("design", DesignSpec),
        ("evaluation", EvaluationSpec),
        ("worker", WorkerSpec),
        ("checkpoints", CheckpointSpec),
        ("diagnostics", DiagnosticsSpec),
    ):
        table = _table(data, key, "", [f.name for f in dataclasses.fields(kind)])
        with _under(key):
            sections[key] = kind(**table)
    if "tuning" in data:
        table = _table(data, "tuning", "", [f.name for f in dataclasses.fields(TuningSpec)])
        with _under("tuning"):
            sections["tuning"] = TuningSpec(**table)
    if "numerics" in data:  # the revision a stored spec was written with: checked on resume, not part of a spec
        try:
            check_numerics_value(data["numerics"])
        except ValueError as err:
            raise _invalid("numerics", data["numerics"], str(err)) from None
    scalars = {
        k: data[k] for k in ("name", "agent", "dataset", "dataset_dir", "seeds", "device", "precision") if k in data
    }
    return LandscapeSpec(**scalars, **sections, agent_overrides=data.get("agent_config", {}))


_REQUIRED_HINT = {
    "name": "letters, digits, '-', '_', '.'",
    "agent": f"one of {', '.join(sorted(AGENT_NAMES))}",
    "dataset": "an OGBench dataset name, e.g. 'cube-single-play-v0'",
}


def load_spec(path: str | Path) -> LandscapeSpec:
    """Read and validate a landscape spec TOML file. Raises :class:`SpecError` naming the file (and line for TOML
    syntax errors)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(None, f"spec file {source} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError(None, f"cannot read spec file {source}: {err}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(None, f"malformed TOML: {err}", source=source) from None
    return spec_from_dict(data, source=source)
