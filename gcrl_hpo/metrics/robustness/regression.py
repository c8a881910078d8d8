"""Sampled-space sensitivity: R² of OLS fits with bootstrap margins and random-forest partial dependence.

* R² decomposition (:func:`log_linear_r2`, :data:`R2_MODELS`, :class:`R2Estimate`): R²_η, R²_α, R²_main, R²_full of
  log-linear OLS fits of S̄_T(λ) on ℓ = z(log η), a = z(log α) and ℓ·a, with 2000-bootstrap percentile margins.
* Partial dependence (:func:`partial_dependence_ranges`, :class:`PartialDependence`): PD_η, PD_α and their ranges
  from a random forest on (log η, log α) (500 trees, √p features, 40 grid points).
* :func:`sampled_space_sensitivity` (:class:`SampledSpaceSensitivity`): both for one (algorithm, environment).

For a landscape with more axes than (η, α): :func:`axis_r2` (one R² per axis, R²_main over all, R²_full with every
pairwise product) and :func:`axis_partial_dependence` (:class:`AxisPartialDependence`, one PD curve and range per
axis); for (η, α), both logged, each equals its two-axis counterpart (:func:`partial_dependence_ranges` is
:func:`axis_partial_dependence` over ``{"eta", "alpha"}``).

Inputs are S̄_T(λ) ``[N_configs]`` (a ``[N_configs, N_seeds]`` matrix is averaged over seeds first) and the
configurations' hyperparameters ``[N_configs]`` per axis, prepared by :mod:`gcrl_hpo.metrics.robustness.inputs`
(:func:`~.inputs.seed_means`, :func:`~.inputs.log_predictors`). scikit-learn is imported inside the forest's function.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from gcrl_hpo.metrics.robustness.inputs import log_predictors, seed_means

__all__ = [
    "R2_MODELS",
    "AxisPartialDependence",
    "PartialDependence",
    "R2Estimate",
    "SampledSpaceSensitivity",
    "axis_partial_dependence",
    "axis_r2",
    "log_linear_r2",
    "partial_dependence_ranges",
    "sampled_space_sensitivity",
]

#: The four OLS models of the R² decomposition: their predictors among ℓ = z(log η), a = z(log α), ℓ·a.
R2_MODELS: dict[str, tuple[str, ...]] = {
    "eta": ("l",),
    "alpha": ("a",),
    "main": ("l", "a"),
    "full": ("l", "a", "la"),
}


def _zscore(values: np.ndarray) -> np.ndarray:
    sigma = values.std()
    return np.zeros_like(values) if sigma == 0 else (values - values.mean()) / sigma


@dataclass(frozen=True)
class R2Estimate:
    """R² of one OLS model: the full-data point estimate, the bootstrap percentile interval and its half-width.

    ``margin`` = (high − low)/2 of the [2.5 %, 97.5 %] percentile interval (the paper's ± value).
    """

    r2: float
    margin: float
    low: float
    high: float


def _batched_r2(design: np.ndarray, y: np.ndarray) -> np.ndarray:
    """R² of OLS fits y ~ design for stacked problems: design ``[..., n, p]``, y ``[..., n]``."""
    beta = np.linalg.pinv(design) @ y[..., None]
    residual = y - (design @ beta)[..., 0]
    total = np.sum((y - y.mean(axis=-1, keepdims=True)) ** 2, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r2 = 1.0 - np.sum(residual**2, axis=-1) / total
    return np.where(total > 0, r2, np.nan)


def log_linear_r2(
    eta: object, alpha: object, success: object, n_boot: int = 2000, seed: int = 0
) -> dict[str, R2Estimate]:
    """R² decomposition ``R²_η = R²(S̄_T ~ ℓ)``, ``R²_α = R²(S̄_T ~ a)``, ``R²_main = R²(S̄_T ~ ℓ + a)``,
    ``R²_full = R²(S̄_T ~ ℓ + a + ℓ·a)`` with ℓ = z(log η), a = z(log α) (OLS with an intercept).

    The bootstrap resamples the configurations with replacement ``n_boot`` times (``np.random.default_rng(seed)``;
    the paper gives no seed, we default to 0) and refits each model; all bootstraps are solved at once with a
    batched pseudo-inverse. R² is invariant to affine maps of the predictors (ℓ·a included, since the intercept and
    main effects absorb the cross terms of a shift), so the resamples are not re-standardised. A resample whose
    success is constant has no R² and is left out of the percentiles (NaN-aware). A constant predictor standardises
    to 0 (it explains nothing). If the full-data success is constant, every R² is NaN.

    Args:
        eta: ``[N_configs]`` η(λ) > 0. alpha: ``[N_configs]`` α(λ) > 0. success: ``[N_configs]`` S̄_T(λ) or
            ``[N_configs, N_seeds]``.
        n_boot: bootstrap resamples (paper: 2000). seed: the bootstrap seed.

    Returns:
        ``{"eta", "alpha", "main", "full": R2Estimate}``.
    """
    y = seed_means(success)
    logged = log_predictors({"eta": eta, "alpha": alpha}, y.size, log=("eta", "alpha"))
    ell, a = _zscore(logged["eta"]), _zscore(logged["alpha"])
    columns = {"l": ell, "a": a, "la": ell * a}
    models = {model: [columns[p] for p in predictors] for model, predictors in R2_MODELS.items()}
    return _bootstrap_r2(models, y, n_boot, seed)


def _bootstrap_r2(models: dict[str, list[np.ndarray]], y: np.ndarray, n_boot: int, seed: int) -> dict[str, R2Estimate]:
    """Each model's OLS R² (intercept + its predictors) with a percentile bootstrap over configurations; one
    resampling index for all models."""
    index = np.random.default_rng(seed).integers(0, y.size, size=(n_boot, y.size))
    out = {}
    for model, predictors in models.items():
        design = np.column_stack([np.ones_like(y), *predictors])
        point = float(_batched_r2(design, y))
        boot = _batched_r2(design[index], y[index]) if n_boot > 0 else np.array([np.nan])
        if np.isfinite(boot).any():
            low, high = (float(v) for v in np.nanpercentile(boot, [2.5, 97.5]))
        else:
            low = high = float("nan")
        out[model] = R2Estimate(r2=point, margin=(high - low) / 2.0, low=low, high=high)
    return out


def axis_r2(
    columns: Mapping[str, object],
    success: object,
    log: Iterable[str] = (),
    n_boot: int = 2000,
    seed: int = 0,
) -> dict[str, R2Estimate]:
    """The d-dimensional R² decomposition: one OLS fit per axis, all axes together, and with their pairwise products.

    With x_k = z(log value) for an axis in ``log`` and z(value) otherwise: ``R²_k = R²(S̄_T ~ x_k)`` for every axis,
    ``R²_main = R²(S̄_T ~ Σ_k x_k)`` and ``R²_full = R²(S̄_T ~ Σ_k x_k + Σ_{k<l} x_k·x_l)`` (OLS with an intercept).
    For the two axes (η, α), both logged, this is :func:`log_linear_r2` (``R²_η``, ``R²_α``, ``R²_main``, ``R²_full``)
    with the same bootstrap (``np.random.default_rng(seed)``, resampling configurations with replacement).

    Args:
        columns: ``{axis: [N_configs] values}``. success: ``[N_configs]`` or ``[N_configs, N_seeds]``.
        log: the axes entered as their log (values > 0). n_boot: bootstrap resamples. seed: the bootstrap seed.

    Returns:
        ``{axis: R2Estimate, …, "main": R2Estimate, "full": R2Estimate}`` (axes in the order of ``columns``).
    """
    y = seed_means(success)
    if not columns:
        raise ValueError("axis_r2 needs at least one axis")
    if {"main", "full"} & set(columns):
        raise ValueError("an axis may not be called 'main' or 'full' (the names of the joint models)")
    x = {name: _zscore(values) for name, values in log_predictors(columns, y.size, log).items()}
    names = list(x)
    models: dict[str, list[np.ndarray]] = {name: [x[name]] for name in names}
    models["main"] = [x[name] for name in names]
    models["full"] = models["main"] + [x[a] * x[b] for a, b in combinations(names, 2)]
    return _bootstrap_r2(models, y, n_boot, seed)


@dataclass(frozen=True)
class PartialDependence:
    """Random-forest partial dependence over (log η, log α).

    Attributes:
        eta_range, alpha_range: PD range = max_v PD(v) − min_v PD(v).
        eta_grid, alpha_grid: ``[grid_points]`` the grids, in log η and log α (natural log).
        pd_eta, pd_alpha: ``[grid_points]`` PD_η(v), PD_α(v).
    """

    eta_range: float
    alpha_range: float
    eta_grid: np.ndarray
    alpha_grid: np.ndarray
    pd_eta: np.ndarray
    pd_alpha: np.ndarray


@dataclass(frozen=True)
class AxisPartialDependence:
    """Random-forest partial dependence over every axis (the d-dimensional :class:`PartialDependence`).

    Attributes:
        ranges: ``{axis: max_v PD_k(v) − min_v PD_k(v)}``.
        grids: ``{axis: [grid_points]}`` the grid, on the axis's fitted scale (natural log where logged).
        curves: ``{axis: [grid_points]}`` PD_k(v).
    """

    ranges: dict[str, float]
    grids: dict[str, np.ndarray]
    curves: dict[str, np.ndarray]


def axis_partial_dependence(
    columns: Mapping[str, object],
    success: object,
    log: Iterable[str] = (),
    n_trees: int = 500,
    grid_points: int = 40,
    seed: int = 0,
    n_jobs: int = 1,
) -> AxisPartialDependence:
    """``PD_k(v) = |C|⁻¹ Σ_{λ∈C} f(x(λ) with x_k := v)`` and its range, for every axis k.

    f is a :class:`sklearn.ensemble.RandomForestRegressor` with ``n_trees`` trees (500), √p of the p = d inputs per
    split (``max_features="sqrt"``), bootstrap sampling and ``random_state=seed`` (the paper's seed is not given;
    default 0), fit on all axes x(λ) (natural log where in ``log``, :func:`~.inputs.log_predictors`) → S̄_T. Each
    grid is ``grid_points`` (40) uniform points over the observed range of its axis. Point estimates, no bootstrap
    (as in the paper). For (η, α), both logged, it is :func:`partial_dependence_ranges`.

    Args:
        columns: ``{axis: [N_configs] values}``. success: ``[N_configs]`` or ``[N_configs, N_seeds]``.
        log: the axes fitted on a log scale. n_trees, grid_points, seed: as above. n_jobs: forest parallelism (1 or 2
            on a small machine).
    """
    from sklearn.ensemble import RandomForestRegressor

    y = seed_means(success)
    predictors = log_predictors(columns, y.size, log)
    names = list(predictors)
    x = np.column_stack([predictors[name] for name in names])
    forest = RandomForestRegressor(
        n_estimators=n_trees, max_features="sqrt", bootstrap=True, random_state=seed, n_jobs=n_jobs
    ).fit(x, y)
    ranges, grids, curves = {}, {}, {}
    for column, name in enumerate(names):
        grid = np.linspace(x[:, column].min(), x[:, column].max(), grid_points)
        # One predict call for all (v, λ) pairs: row g·N + i is x_i with column ``column`` set to grid[g].
        probe = np.tile(x, (grid_points, 1))
        probe[:, column] = np.repeat(grid, y.size)
        curve = forest.predict(probe).reshape(grid_points, y.size).mean(axis=1)
        ranges[name], grids[name], curves[name] = float(np.ptp(curve)), grid, curve
    return AxisPartialDependence(ranges=ranges, grids=grids, curves=curves)


def partial_dependence_ranges(
    eta: object,
    alpha: object,
    success: object,
    n_trees: int = 500,
    grid_points: int = 40,
    seed: int = 0,
    n_jobs: int = 1,
) -> PartialDependence:
    """``PD_η(v) = |C|⁻¹ Σ_{λ∈C} f(v, log α(λ))`` and ``PD range_η = max_v PD_η(v) − min_v PD_η(v)``; likewise α.

    This is :func:`axis_partial_dependence` over the axes ``{"eta": η, "alpha": α}``, both logged: f is its random
    forest (``n_trees`` = 500 trees, √p features per split: 1 of the p = 2 inputs, bootstrap, ``random_state=seed``)
    fit on (log η, log α) → S̄_T, and each grid is ``grid_points`` (40) uniform points spanning the observed range of
    its input. Point estimates, no bootstrap (as in the paper).

    Args:
        eta, alpha: ``[N_configs]`` (> 0). success: ``[N_configs]`` or ``[N_configs, N_seeds]``.
        n_trees, grid_points, seed: as above. n_jobs: forest parallelism (1 or 2 on a small machine).
    """
    axes = axis_partial_dependence(
        {"eta": eta, "alpha": alpha},
        success,
        log=("eta", "alpha"),
        n_trees=n_trees,
        grid_points=grid_points,
        seed=seed,
        n_jobs=n_jobs,
    )
    return PartialDependence(
        eta_range=axes.ranges["eta"],
        alpha_range=axes.ranges["alpha"],
        eta_grid=axes.grids["eta"],
        alpha_grid=axes.grids["alpha"],
        pd_eta=axes.curves["eta"],
        pd_alpha=axes.curves["alpha"],
    )


@dataclass(frozen=True)
class SampledSpaceSensitivity:
    """One row of the sensitivity table: the four R² estimates and the two PD ranges (with curves)."""

    r2: dict[str, R2Estimate]
    partial_dependence: PartialDependence


def sampled_space_sensitivity(
    eta: object,
    alpha: object,
    success: object,
    n_boot: int = 2000,
    n_trees: int = 500,
    grid_points: int = 40,
    seed: int = 0,
    n_jobs: int = 1,
) -> SampledSpaceSensitivity:
    """:func:`log_linear_r2` and :func:`partial_dependence_ranges` of one (algorithm, environment) at phase T."""
    return SampledSpaceSensitivity(
        r2=log_linear_r2(eta, alpha, success, n_boot=n_boot, seed=seed),
        partial_dependence=partial_dependence_ranges(
            eta, alpha, success, n_trees=n_trees, grid_points=grid_points, seed=seed, n_jobs=n_jobs
        ),
    )
