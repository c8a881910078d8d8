"""The Gaussian-process fits the landscape figures draw (visualisation only: every number of the analysis comes from
the raw configuration evaluations): a surface over (log₁₀ η, α), a 2-D slice of a d-dimensional landscape, and a
1-D curve with its standard deviation."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["GP_MAX_ITER", "GPCurve", "GPSurface", "fit_gp_curve", "fit_gp_slice", "fit_gp_surface"]


@dataclass(frozen=True)
class GPSurface:
    """A fitted surface on a grid: ``x [g]`` (log₁₀ η), ``y [g]`` (α), ``z [g, g]`` the GP mean (rows follow y)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray


@dataclass(frozen=True)
class GPCurve:
    """A fitted 1-D curve on a grid: ``x [g]`` (the axis on its plotted scale), the GP ``mean [g]`` and ``std [g]``."""

    x: np.ndarray
    mean: np.ndarray
    std: np.ndarray


#: L-BFGS-B iterations of the GP's marginal-likelihood fit (a visual surface needs no tighter optimum).
GP_MAX_ITER = 60


def _capped_lbfgs(objective: Any, theta: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, float]:
    """sklearn's default optimiser (L-BFGS-B on the log-marginal likelihood) with at most :data:`GP_MAX_ITER` steps."""
    from scipy.optimize import minimize

    result = minimize(objective, theta, method="L-BFGS-B", jac=True, bounds=bounds, options={"maxiter": GP_MAX_ITER})
    return result.x, float(result.fun)


def fit_gp_surface(
    log_eta: np.ndarray,
    alpha: np.ndarray,
    values: np.ndarray,
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
    grid: int = 60,
    seed: int = 0,
) -> GPSurface:
    """A GP regressor (constant × Matérn-5/2 + white noise, ``normalize_y``, hyperparameters by L-BFGS-B capped at
    :data:`GP_MAX_ITER` steps) over min–max scaled (log₁₀ η, α).

    Args:
        log_eta, alpha, values: ``[N]`` the configurations and their values. bounds: the plotted ranges
            ``((x_lo, x_hi), (y_lo, y_hi))`` (default: the data's). grid: points per axis. seed: optimiser restarts.
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
    from threadpoolctl import threadpool_limits

    points = np.column_stack([log_eta, alpha]).astype(float)
    if bounds is None:
        bounds = ((points[:, 0].min(), points[:, 0].max()), (points[:, 1].min(), points[:, 1].max()))
    lo = np.array([bounds[0][0], bounds[1][0]])
    span = np.array([bounds[0][1] - bounds[0][0], bounds[1][1] - bounds[1][0]])
    span[span == 0] = 1.0
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(
        length_scale=[0.3, 0.3], length_scale_bounds=(0.05, 10.0), nu=2.5
    ) + WhiteKernel(1e-2, (1e-6, 1.0))
    model = GaussianProcessRegressor(
        kernel=kernel, normalize_y=True, optimizer=_capped_lbfgs, n_restarts_optimizer=0, random_state=seed
    )
    xs = np.linspace(bounds[0][0], bounds[0][1], grid)
    ys = np.linspace(bounds[1][0], bounds[1][1], grid)
    mesh_x, mesh_y = np.meshgrid(xs, ys)
    probe = (np.column_stack([mesh_x.ravel(), mesh_y.ravel()]) - lo) / span
    # One BLAS thread: the matrices are N × N with N ≈ 64, where threads only contend (10× slower on a busy CPU).
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit((points - lo) / span, np.asarray(values, dtype=float))
        z = model.predict(probe).reshape(grid, grid)
    return GPSurface(x=xs, y=ys, z=z)


def fit_gp_slice(
    points: np.ndarray,
    values: np.ndarray,
    bounds: np.ndarray,
    axes: tuple[int, int],
    fixed: np.ndarray,
    grid: int = 60,
    seed: int = 0,
) -> GPSurface:
    """:func:`fit_gp_surface`'s GP fitted over all d axes, drawn on the 2-D slice through ``axes`` = (i, j) with every
    other axis k held at ``fixed[k]``.

    Args:
        points: ``[N, d]`` the configurations on their plotted scales (log₁₀ where an axis is log). values: ``[N]``.
        bounds: ``[d, 2]`` each axis's (low, high) on that scale (inputs are min–max scaled by them).
        axes: the slice's x and y axes. fixed: ``[d]`` the held values (entries i and j are ignored).
        grid: points per slice axis. seed: the optimiser's seed.

    Returns:
        :class:`GPSurface` with ``x`` on axis i, ``y`` on axis j, ``z [grid, grid]`` (rows follow y).
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
    from threadpoolctl import threadpool_limits

    points = np.asarray(points, dtype=float)
    bounds = np.asarray(bounds, dtype=float)
    d = points.shape[1]
    lo, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    span = np.where(span == 0, 1.0, span)
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(
        length_scale=[0.3] * d, length_scale_bounds=(0.05, 10.0), nu=2.5
    ) + WhiteKernel(1e-2, (1e-6, 1.0))
    model = GaussianProcessRegressor(
        kernel=kernel, normalize_y=True, optimizer=_capped_lbfgs, n_restarts_optimizer=0, random_state=seed
    )
    i, j = axes
    xs = np.linspace(bounds[i, 0], bounds[i, 1], grid)
    ys = np.linspace(bounds[j, 0], bounds[j, 1], grid)
    mesh_x, mesh_y = np.meshgrid(xs, ys)
    probe = np.tile(np.asarray(fixed, dtype=float), (grid * grid, 1))
    probe[:, i], probe[:, j] = mesh_x.ravel(), mesh_y.ravel()
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit((points - lo) / span, np.asarray(values, dtype=float))
        z = model.predict((probe - lo) / span).reshape(grid, grid)
    return GPSurface(x=xs, y=ys, z=z)


def fit_gp_curve(
    x: np.ndarray, values: np.ndarray, bounds: tuple[float, float], grid: int = 60, seed: int = 0
) -> GPCurve:
    """:func:`fit_gp_surface`'s GP over one axis (min–max scaled by ``bounds``): its mean and standard deviation on
    ``grid`` points of [``bounds[0]``, ``bounds[1]``].

    Args:
        x: ``[N]`` the configurations on the axis's plotted scale (log₁₀ where it is log). values: ``[N]``.
        bounds: the plotted (low, high). grid: points. seed: the optimiser's seed.
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
    from threadpoolctl import threadpool_limits

    x = np.asarray(x, dtype=float).reshape(-1, 1)
    lo, span = float(bounds[0]), float(bounds[1] - bounds[0])
    span = span if span != 0 else 1.0
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(
        length_scale=[0.3], length_scale_bounds=(0.05, 10.0), nu=2.5
    ) + WhiteKernel(1e-2, (1e-6, 1.0))
    model = GaussianProcessRegressor(
        kernel=kernel, normalize_y=True, optimizer=_capped_lbfgs, n_restarts_optimizer=0, random_state=seed
    )
    xs = np.linspace(bounds[0], bounds[1], grid)
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit((x - lo) / span, np.asarray(values, dtype=float))
        mean, std = model.predict(((xs - lo) / span).reshape(-1, 1), return_std=True)
    return GPCurve(x=xs, mean=np.asarray(mean, dtype=float), std=np.asarray(std, dtype=float))
