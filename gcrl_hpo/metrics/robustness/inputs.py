"""The one preparation of configuration values and coordinates that the robustness statistics share.

* Seed means and hyperparameter columns (:func:`seed_means`, :func:`hyper_values`): S̄(λ) ``[N_configs]`` from a
  ``[N_configs]`` or ``[N_configs, N_seeds]`` success array, and a validated ``[N_configs]`` hyperparameter column.
* Axis predictors (:func:`log_predictors`): every axis as floats, natural log where the axis is sampled on a log scale
  — the inputs of the regressions (:mod:`.regression`) and of the unit coordinates.
* Unit coordinates (:func:`unit_coordinates`, :func:`axis_unit_coordinates`): u(λ) ∈ [0, 1]^d, each axis min–max
  scaled over the configuration set, the coordinates of the phase-mobility centroid drift (:mod:`.stability`).
* fANOVA inputs (:func:`fanova_inputs`, :class:`FanovaInputs`): the objective y ``[N]`` and every parameter column of
  a ``[N, d]`` frame, log10 where named in ``log_params`` — what both fANOVA estimators (:mod:`.fanova`) fit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FanovaInputs",
    "axis_unit_coordinates",
    "fanova_inputs",
    "hyper_values",
    "log_predictors",
    "seed_means",
    "unit_coordinates",
]


def seed_means(success: object, name: str = "success") -> np.ndarray:
    """S̄(λ) from ``[N_configs]`` (as is) or ``[N_configs, N_seeds]`` (seed mean); finite values only.

    Args:
        success: ``[N_configs]`` or ``[N_configs, N_seeds]``. name: what error messages call it.

    Returns:
        ``[N_configs]``.
    """
    array = np.asarray(success, dtype=float)
    if array.ndim == 2:
        array = array.mean(axis=1)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"{name} must be [N_configs] or [N_configs, N_seeds], got shape {np.shape(success)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds non-finite values")
    return array


def hyper_values(values: object, n: int, name: str, positive: bool = False) -> np.ndarray:
    """One hyperparameter's values over the n configurations, flattened to ``[n]`` floats.

    Raises ``ValueError`` unless there are exactly n values, all finite (and all > 0 with ``positive``).
    """
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size != n:
        raise ValueError(f"{name} has {array.size} values for {n} configurations")
    if not np.all(np.isfinite(array)) or (positive and np.any(array <= 0)):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}")
    return array


def log_predictors(columns: Mapping[str, object], n: int, log: Iterable[str]) -> dict[str, np.ndarray]:
    """``{axis: x_k [n]}`` with x_k = log of the axis's values (natural log, values > 0) for an axis named in ``log``
    and the values themselves otherwise, each validated by :func:`hyper_values`; axes in the order of ``columns``."""
    logged = set(log)
    out = {}
    for name, values in columns.items():
        column = hyper_values(values, n, name, positive=name in logged)
        out[str(name)] = np.log(column) if name in logged else column
    return out


def axis_unit_coordinates(columns: Mapping[str, object], log: Iterable[str] = ()) -> np.ndarray:
    """``u(λ) ∈ [0, 1]^d``: each axis min–max scaled over the configuration set, after log where the axis is log.

    ``u_k = (x_k − min x_k)/(max x_k − min x_k)`` with x_k the axis's :func:`log_predictors` column (log of the value
    for an axis named in ``log``, the value itself otherwise). A coordinate that is constant over C maps to 0 (its
    range is 0). :func:`unit_coordinates` is this over (η, α) with η log and α linear.

    Args:
        columns: ``{axis: [N_configs] values}`` in axis order (the column order of the result).
        log: the axes sampled on a log scale (their values must be > 0).

    Returns:
        ``[N_configs, d]``.
    """
    names = list(columns)
    if not names:
        raise ValueError("axis_unit_coordinates needs at least one axis")
    out = []
    for column in log_predictors(columns, np.size(columns[names[0]]), log).values():
        span = column.max() - column.min()
        out.append(np.zeros_like(column) if span == 0 else (column - column.min()) / span)
    return np.stack(out, axis=1)


def unit_coordinates(eta: object, alpha: object) -> np.ndarray:
    """``(u_η(λ), u_α(λ)) ∈ [0, 1]²``: min–max scaled log η and (linear) α over the configuration set.

    ``u_η = (log η − min log η)/(max log η − min log η)``, ``u_α = (α − min α)/(max α − min α)``. A coordinate that is
    constant over C maps to 0 (its range is 0). This is :func:`axis_unit_coordinates` over ``{"eta", "alpha"}``
    with η logged.

    Args:
        eta: ``[N_configs]`` learning rates (> 0). alpha: ``[N_configs]`` AWR temperatures.

    Returns:
        ``[N_configs, 2]``.
    """
    return axis_unit_coordinates({"eta": eta, "alpha": alpha}, log=("eta",))


class FanovaInputs(NamedTuple):
    """What both fANOVA estimators fit (a named tuple: ``names, columns, y = fanova_inputs(...)``).

    Attributes:
        names: the column names of ``params_df`` as strings, in its column order.
        columns: ``{name: [N]}`` each column as floats, log10 of it for a name in ``log_params``.
        values: ``[N]`` the objective y (e.g. S̄_t(λ)), finite.
    """

    names: list[str]
    columns: dict[str, np.ndarray]
    values: np.ndarray


def fanova_inputs(params_df: pd.DataFrame, values: object, log_params: Sequence[str]) -> FanovaInputs:
    """The objective and parameter columns of a fANOVA over ``params_df``.

    y = ``values`` flattened to ``[N]`` floats; it must have one entry per row of ``params_df``, N ≥ 2, all finite.
    Each column becomes ``[N]`` floats, and a column named in ``log_params`` enters as log10 of its values (which must
    be > 0), so fANOVA's uniform marginals integrate over the log-scaled range.

    Args:
        params_df: ``[N, d]`` one row per configuration, columns = parameter names.
        values: ``[N]`` the objective. log_params: the columns to log10-transform.
    """
    y = np.asarray(values, dtype=float).reshape(-1)
    if len(params_df) != y.size or y.size < 2:
        raise ValueError(f"params_df has {len(params_df)} rows for {y.size} values (need ≥ 2)")
    if not np.all(np.isfinite(y)):
        raise ValueError("values hold non-finite entries")
    names = [str(c) for c in params_df.columns]
    columns = {}
    for name, column in zip(names, params_df.columns, strict=True):
        data = params_df[column].to_numpy(dtype=float)
        if name in log_params:
            if np.any(data <= 0):
                raise ValueError(f"{name} must be > 0 to be log-transformed")
            data = np.log10(data)
        columns[name] = data
    return FanovaInputs(names=names, columns=columns, values=y)
