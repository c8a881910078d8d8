"""Robustness and sensitivity analyses of the paper's appendix, as pure functions of arrays.

* Phase-resolved correlation (:func:`phase_resolved_correlation`, :func:`pearson`): mean/std of a per-(λ, k)
  diagnostic such as ESS_t(λ, k) and its Pearson r with two-sided p against R̃_t(λ, k) = R_t(λ, k)/max_λ' R_t(λ', k).
* Phase mobility (:func:`top_set`, :func:`jaccard`, :func:`unit_coordinates`, :func:`centroid_drift`,
  :func:`phase_mobility`): J_t = |T_t ∩ T_{t+1}|/|T_t ∪ T_{t+1}| of the top-10 % sets and the drift d_t of their
  centroids in min–max normalised (log η, α) coordinates.
* Subsampling stability (:func:`subsampling_stability`): agreement of method orderings on q ∈ {32, 48}
  configuration subsamples (1000 without replacement, ``np.random.default_rng(42)``).
* Sampled-space sensitivity (:func:`log_linear_r2`, :func:`partial_dependence_ranges`,
  :func:`sampled_space_sensitivity`): R² of log-linear OLS fits with 2000-bootstrap margins and random-forest
  partial-dependence ranges (500 trees, √p features, 40 grid points).
* fANOVA (:func:`fanova_importances`, :func:`cosine_distance`, :func:`phase_importance_distances`): per-phase
  importances with Optuna's :class:`optuna.importance.FanovaImportanceEvaluator` and the cosine distance between
  phases' importance vectors.

For a landscape with more axes than (η, α): :func:`axis_unit_coordinates` (the drift's coordinates over every axis),
:func:`axis_r2` and :func:`axis_partial_dependence` (one R² and PD range per axis, R²_main over all, R²_full with every
pairwise product) and :func:`fanova_decomposition` (main effects and pairwise interactions of every axis, on Optuna's
fANOVA forest); for (η, α) each equals its two-axis counterpart.

Inputs are seed-mean success vectors S̄_t(λ) ``[N_configs]`` (a ``[N_configs, N_seeds]`` matrix is averaged over
seeds first), per-configuration hyperparameters η(λ), α(λ) ``[N_configs]``, and for phase-indexed functions a
leading phase axis.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import pandas as pd
from scipy import stats

__all__ = [
    "PAPER_SUBSAMPLE_SIZES",
    "R2_MODELS",
    "AxisPartialDependence",
    "FanovaDecomposition",
    "PartialDependence",
    "PhaseCorrelation",
    "PhaseMobility",
    "R2Estimate",
    "SampledSpaceSensitivity",
    "axis_partial_dependence",
    "axis_r2",
    "axis_unit_coordinates",
    "centroid_drift",
    "cosine_distance",
    "fanova_decomposition",
    "fanova_importances",
    "jaccard",
    "log_linear_r2",
    "partial_dependence_ranges",
    "pearson",
    "phase_importance_distances",
    "phase_mobility",
    "phase_resolved_correlation",
    "sampled_space_sensitivity",
    "subsampling_stability",
    "top_set",
    "unit_coordinates",
]

#: Subsample sizes q of the subsampling-stability check.
PAPER_SUBSAMPLE_SIZES: tuple[int, ...] = (32, 48)
#: The four OLS models of the R² decomposition: their predictors among ℓ = z(log η), a = z(log α), ℓ·a.
R2_MODELS: dict[str, tuple[str, ...]] = {
    "eta": ("l",),
    "alpha": ("a",),
    "main": ("l", "a"),
    "full": ("l", "a", "la"),
}


def _means(success: object, name: str = "success") -> np.ndarray:
    """S̄(λ) from ``[N_configs]`` (as is) or ``[N_configs, N_seeds]`` (seed mean); finite values only."""
    array = np.asarray(success, dtype=float)
    if array.ndim == 2:
        array = array.mean(axis=1)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"{name} must be [N_configs] or [N_configs, N_seeds], got shape {np.shape(success)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds non-finite values")
    return array


def _hyper(values: object, n: int, name: str, positive: bool = False) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size != n:
        raise ValueError(f"{name} has {array.size} values for {n} configurations")
    if not np.all(np.isfinite(array)) or (positive and np.any(array <= 0)):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}")
    return array


# ---------------------------------------------------------------------------------------------------------------------
# Phase-resolved correlation


def pearson(x: object, y: object) -> tuple[float, float]:
    """Pearson correlation r of ``x [n]`` and ``y [n]`` with its two-sided p-value (:func:`scipy.stats.pearsonr`).

    Returns ``(nan, nan)`` when n < 3 or either input is constant (r undefined).
    """
    a, b = np.asarray(x, dtype=float).reshape(-1), np.asarray(y, dtype=float).reshape(-1)
    if a.size != b.size:
        raise ValueError(f"x and y differ in length: {a.size} vs {b.size}")
    if a.size < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return float("nan"), float("nan")
    result = stats.pearsonr(a, b)
    return float(result.statistic), float(result.pvalue)


@dataclass(frozen=True)
class PhaseCorrelation:
    """One (algorithm, phase) cell: mean ± std of the diagnostic over the (λ, k) pairs, Pearson r and p, n pairs."""

    mean: float
    std: float
    r: float
    p: float
    n: int


def phase_resolved_correlation(diagnostic: object, returns: object, ddof: int = 0) -> PhaseCorrelation:
    """``r^(a,t) = corr({ESS_t(λ, k)}_{λ,k}, {R̃_t(λ, k)}_{λ,k})`` with ``R̃_t(λ, k) = R_t(λ, k)/max_λ' R_t(λ', k)``.

    The return is normalised per seed k by the best configuration's return with that seed; the correlation is the
    Pearson r over all N_configs·N_seeds pairs, with its two-sided p-value. A seed whose returns are all 0 has no
    normalised return (0/0); its pairs, and any pair with a non-finite value, are left out (the paper is silent).
    ``mean``/``std`` are over the same pairs (std with ``ddof``, default 0 = population; the paper does not say).

    Args:
        diagnostic: ``[N_configs, N_seeds]`` per-(configuration, seed) diagnostic, e.g. ESS_t(λ, k).
        returns: ``[N_configs, N_seeds]`` R_t(λ, k), the normalised goal-distance return of each cell.
        ddof: the delta degrees of freedom of ``std``.
    """
    d, r = np.asarray(diagnostic, dtype=float), np.asarray(returns, dtype=float)
    if d.ndim != 2 or d.shape != r.shape:
        raise ValueError(f"diagnostic and returns must share a [N_configs, N_seeds] shape, got {d.shape}, {r.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        normalised = r / np.nanmax(r, axis=0, keepdims=True)
    keep = np.isfinite(d) & np.isfinite(normalised)
    x, y = d[keep], normalised[keep]
    if x.size == 0:
        return PhaseCorrelation(float("nan"), float("nan"), float("nan"), float("nan"), 0)
    corr, p = pearson(x, y)
    std = float(x.std(ddof=ddof)) if x.size > ddof else float("nan")
    return PhaseCorrelation(mean=float(x.mean()), std=std, r=corr, p=p, n=int(x.size))


# ---------------------------------------------------------------------------------------------------------------------
# Phase mobility


def top_set(success: object, fraction: float = 0.10) -> np.ndarray:
    """``T_t = arg top-q_{λ∈C} S̄_t(λ)`` with ``q = ⌈fraction · |C|⌉`` (7 of 64 for the paper's 10 %).

    Ties at the cut-off (the paper is silent) go to the configuration with the lower index, so the set always has
    exactly q members and is deterministic.

    Args:
        success: ``[N_configs]`` seed means or ``[N_configs, N_seeds]``. fraction: the top fraction.

    Returns:
        The q configuration indices, sorted ascending.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    means = _means(success)
    q = max(1, math.ceil(round(fraction * means.size, 12)))
    order = np.argsort(-means, kind="stable")
    return np.sort(order[:q])


def jaccard(a: object, b: object) -> float:
    """``J = |A ∩ B| / |A ∪ B|`` of two index sets (any iterables of hashable labels); 1 for two empty sets."""
    set_a, set_b = set(np.asarray(a).reshape(-1).tolist()), set(np.asarray(b).reshape(-1).tolist())
    union = set_a | set_b
    return 1.0 if not union else len(set_a & set_b) / len(union)


def unit_coordinates(eta: object, alpha: object) -> np.ndarray:
    """``(u_η(λ), u_α(λ)) ∈ [0, 1]²``: min–max scaled log η and (linear) α over the configuration set.

    ``u_η = (log η − min log η)/(max log η − min log η)``, ``u_α = (α − min α)/(max α − min α)``. A coordinate that is
    constant over C maps to 0 (its range is 0).

    Args:
        eta: ``[N_configs]`` learning rates (> 0). alpha: ``[N_configs]`` AWR temperatures.

    Returns:
        ``[N_configs, 2]``.
    """
    log_eta = np.log(_hyper(eta, np.size(eta), "eta", positive=True))
    lin_alpha = _hyper(alpha, log_eta.size, "alpha")
    columns = []
    for column in (log_eta, lin_alpha):
        span = column.max() - column.min()
        columns.append(np.zeros_like(column) if span == 0 else (column - column.min()) / span)
    return np.stack(columns, axis=1)


def axis_unit_coordinates(columns: Mapping[str, object], log: Iterable[str] = ()) -> np.ndarray:
    """``u(λ) ∈ [0, 1]^d``: each axis min–max scaled over the configuration set, after log where the axis is log.

    The d-dimensional form of :func:`unit_coordinates` (which is this with η log and α linear):
    ``u_k = (x_k − min x_k)/(max x_k − min x_k)`` with x_k = log of the value for an axis named in ``log``, the value
    itself otherwise. A coordinate that is constant over C maps to 0.

    Args:
        columns: ``{axis: [N_configs] values}`` in axis order (the column order of the result).
        log: the axes sampled on a log scale (their values must be > 0).

    Returns:
        ``[N_configs, d]``.
    """
    logged = set(log)
    names = list(columns)
    if not names:
        raise ValueError("axis_unit_coordinates needs at least one axis")
    n = np.size(columns[names[0]])
    out = []
    for name in names:
        column = _hyper(columns[name], n, name, positive=name in logged)
        column = np.log(column) if name in logged else column
        span = column.max() - column.min()
        out.append(np.zeros_like(column) if span == 0 else (column - column.min()) / span)
    return np.stack(out, axis=1)


def centroid_drift(coords: object, set_a: object, set_b: object) -> float:
    """``d = ‖ |T_a|⁻¹ Σ_{λ∈T_a} u(λ) − |T_b|⁻¹ Σ_{λ∈T_b} u(λ) ‖₂``: distance between two sets' centroids.

    Args:
        coords: ``[N_configs, d]`` coordinates u(λ) (:func:`unit_coordinates`, :func:`axis_unit_coordinates`).
            set_a, set_b: non-empty index sets.
    """
    points = np.asarray(coords, dtype=float)
    index_a, index_b = np.asarray(set_a, dtype=int).reshape(-1), np.asarray(set_b, dtype=int).reshape(-1)
    if index_a.size == 0 or index_b.size == 0:
        raise ValueError("centroid_drift needs two non-empty sets")
    return float(np.linalg.norm(points[index_a].mean(axis=0) - points[index_b].mean(axis=0)))


@dataclass(frozen=True)
class PhaseMobility:
    """Phase mobility of one (algorithm, environment).

    Attributes:
        top_sets: T_t per phase (index arrays).
        jaccard: ``[N_phases − 1]`` J_t for t → t + 1.
        drift: ``[N_phases − 1]`` d_t for t → t + 1.
        mean_jaccard, mean_drift: their means over the transitions (what the paper's table averages).
    """

    top_sets: list[np.ndarray]
    jaccard: np.ndarray
    drift: np.ndarray
    mean_jaccard: float
    mean_drift: float


def phase_mobility(success_by_phase: object, eta: object, alpha: object, fraction: float = 0.10) -> PhaseMobility:
    """Jaccard overlap J_t and centroid drift d_t of the top-``fraction`` sets of adjacent phases.

    Args:
        success_by_phase: ``[N_phases, N_configs]`` seed means S̄_t(λ), or ``[N_phases, N_configs, N_seeds]``.
        eta, alpha: ``[N_configs]`` the configurations' η and α (the same design in every phase).
        fraction: the top fraction (10 % in the paper, q = ⌈0.1·|C|⌉).
    """
    array = np.asarray(success_by_phase, dtype=float)
    if array.ndim == 3:
        array = array.mean(axis=2)
    if array.ndim != 2 or array.shape[0] < 2:
        raise ValueError(f"success_by_phase must be [N_phases ≥ 2, N_configs(, N_seeds)], got {array.shape}")
    coords = unit_coordinates(_hyper(eta, array.shape[1], "eta", positive=True), _hyper(alpha, array.shape[1], "alpha"))
    sets = [top_set(row, fraction) for row in array]
    j = np.array([jaccard(a, b) for a, b in zip(sets[:-1], sets[1:], strict=True)])
    d = np.array([centroid_drift(coords, a, b) for a, b in zip(sets[:-1], sets[1:], strict=True)])
    return PhaseMobility(top_sets=sets, jaccard=j, drift=d, mean_jaccard=float(j.mean()), mean_drift=float(d.mean()))


# ---------------------------------------------------------------------------------------------------------------------
# Subsampling stability


def subsampling_stability(
    success_by_algorithm: Mapping[str, object],
    sizes: Sequence[int] = PAPER_SUBSAMPLE_SIZES,
    n_boot: int = 1000,
    seed: int = 42,
    close_only: bool = True,
) -> pd.DataFrame:
    """``Agreement_q(a₁, a₂) = N_boot⁻¹ Σ_b 1[μ̂^(a₁,b) > μ̂^(a₂,b)] · 100 %`` for each method pair.

    μ^(a) = |C|⁻¹ Σ_λ S̄_T(λ) is the full-grid mean; each pair is oriented so that the full grid declares a₁ ≻ a₂
    (μ^(a₁) > μ^(a₂)); a pair with exactly equal full-grid means keeps the mapping's order. For each q the
    subsamples C^(b) ⊂ C, b = 1..N_boot, are drawn without replacement as ``rng.choice(|C|, q, replace=False)``
    from a generator ``np.random.default_rng(seed)`` created afresh for each q (so a size's result does not depend on
    which other sizes are asked for — the paper does not say whether one stream serves both sizes). The same index
    set serves every algorithm (the design is matched).

    "Close pairs" (the paper's table) are those that do not agree in 100 % of subsamples at some q; with
    ``close_only`` the pairs that agree in 100 % of subsamples at every q are omitted, as in the paper.

    Args:
        success_by_algorithm: ``{algorithm: S̄_T [N_configs]}`` (or ``[N_configs, N_seeds]``), equal N_configs.
        sizes: subsample sizes q (paper: 32 and 48). n_boot: subsamples per size (1000). seed: 42.
        close_only: keep only close pairs.

    Returns:
        One row per (pair, q): ``better``, ``worse``, ``q``, ``agreement`` (percent), ``full_gap`` = μ^(a₁) − μ^(a₂),
        ``close`` (whether the pair is close at some q).
    """
    names = list(success_by_algorithm)
    if len(names) < 2:
        raise ValueError("subsampling_stability needs at least two algorithms")
    matrix = np.stack([_means(success_by_algorithm[name], f"success[{name}]") for name in names])
    n = matrix.shape[1]
    full = matrix.mean(axis=1)
    subsample_means = {}
    for q in sizes:
        if not 1 <= q <= n:
            raise ValueError(f"subsample size {q} outside [1, {n}]")
        rng = np.random.default_rng(seed)
        index = np.stack([rng.choice(n, size=q, replace=False) for _ in range(n_boot)])
        subsample_means[q] = matrix[:, index].mean(axis=2)  # [N_algorithms, n_boot]
    rows = []
    for i, j in combinations(range(len(names)), 2):
        first, second = (j, i) if full[j] > full[i] else (i, j)
        for q in sizes:
            agreement = 100.0 * float(np.mean(subsample_means[q][first] > subsample_means[q][second]))
            rows.append(
                {
                    "better": names[first],
                    "worse": names[second],
                    "q": int(q),
                    "agreement": agreement,
                    "full_gap": float(full[first] - full[second]),
                }
            )
    frame = pd.DataFrame(rows, columns=["better", "worse", "q", "agreement", "full_gap"])
    frame["close"] = frame.groupby(["better", "worse"])["agreement"].transform(lambda s: bool((s < 100.0).any()))
    frame["close"] = frame["close"].astype(bool)
    if close_only:
        frame = frame[frame["close"]].reset_index(drop=True)
    return frame


# ---------------------------------------------------------------------------------------------------------------------
# Sampled-space sensitivity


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
    y = _means(success)
    ell = _zscore(np.log(_hyper(eta, y.size, "eta", positive=True)))
    a = _zscore(np.log(_hyper(alpha, y.size, "alpha", positive=True)))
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

    f is a :class:`sklearn.ensemble.RandomForestRegressor` with ``n_trees`` trees (500), √p features per split
    (``max_features="sqrt"``: 1 of the p = 2 inputs), bootstrap sampling and ``random_state=seed`` (the paper's seed
    is not given; default 0), fit on (log η, log α) → S̄_T. The grid is ``grid_points`` (40) uniform points spanning
    the observed range of each input. Point estimates, no bootstrap (as in the paper).

    Args:
        eta, alpha: ``[N_configs]`` (> 0). success: ``[N_configs]`` or ``[N_configs, N_seeds]``.
        n_trees, grid_points, seed: as above. n_jobs: forest parallelism (1 or 2 on a small machine).
    """
    from sklearn.ensemble import RandomForestRegressor

    y = _means(success)
    x = np.column_stack(
        [np.log(_hyper(eta, y.size, "eta", positive=True)), np.log(_hyper(alpha, y.size, "alpha", positive=True))]
    )
    forest = RandomForestRegressor(
        n_estimators=n_trees, max_features="sqrt", bootstrap=True, random_state=seed, n_jobs=n_jobs
    ).fit(x, y)
    grids, curves = [], []
    for column in range(2):
        grid = np.linspace(x[:, column].min(), x[:, column].max(), grid_points)
        # One predict call for all (v, λ) pairs: row g·N + i is x_i with column ``column`` set to grid[g].
        probe = np.tile(x, (grid_points, 1))
        probe[:, column] = np.repeat(grid, y.size)
        curves.append(forest.predict(probe).reshape(grid_points, y.size).mean(axis=1))
        grids.append(grid)
    return PartialDependence(
        eta_range=float(np.ptp(curves[0])),
        alpha_range=float(np.ptp(curves[1])),
        eta_grid=grids[0],
        alpha_grid=grids[1],
        pd_eta=curves[0],
        pd_alpha=curves[1],
    )


def _log_predictors(columns: Mapping[str, object], n: int, log: Iterable[str]) -> dict[str, np.ndarray]:
    logged = set(log)
    out = {}
    for name, values in columns.items():
        column = _hyper(values, n, name, positive=name in logged)
        out[str(name)] = np.log(column) if name in logged else column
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
    y = _means(success)
    if not columns:
        raise ValueError("axis_r2 needs at least one axis")
    if {"main", "full"} & set(columns):
        raise ValueError("an axis may not be called 'main' or 'full' (the names of the joint models)")
    x = {name: _zscore(values) for name, values in _log_predictors(columns, y.size, log).items()}
    names = list(x)
    models: dict[str, list[np.ndarray]] = {name: [x[name]] for name in names}
    models["main"] = [x[name] for name in names]
    models["full"] = models["main"] + [x[a] * x[b] for a, b in combinations(names, 2)]
    return _bootstrap_r2(models, y, n_boot, seed)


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

    f is :func:`partial_dependence_ranges`' random forest (``n_trees`` trees, √p of the p = d inputs per split,
    bootstrap, ``random_state=seed``) fit on all axes (log where in ``log``) → S̄_T; each grid is ``grid_points``
    uniform points over the observed range of its axis. For (η, α), both logged, it is
    :func:`partial_dependence_ranges`.

    Args:
        columns: ``{axis: [N_configs] values}``. success: ``[N_configs]`` or ``[N_configs, N_seeds]``.
        log: the axes fitted on a log scale. n_trees, grid_points, seed, n_jobs: as :func:`partial_dependence_ranges`.
    """
    from sklearn.ensemble import RandomForestRegressor

    y = _means(success)
    predictors = _log_predictors(columns, y.size, log)
    names = list(predictors)
    x = np.column_stack([predictors[name] for name in names])
    forest = RandomForestRegressor(
        n_estimators=n_trees, max_features="sqrt", bootstrap=True, random_state=seed, n_jobs=n_jobs
    ).fit(x, y)
    ranges, grids, curves = {}, {}, {}
    for column, name in enumerate(names):
        grid = np.linspace(x[:, column].min(), x[:, column].max(), grid_points)
        probe = np.tile(x, (grid_points, 1))
        probe[:, column] = np.repeat(grid, y.size)
        curve = forest.predict(probe).reshape(grid_points, y.size).mean(axis=1)
        ranges[name], grids[name], curves[name] = float(np.ptp(curve)), grid, curve
    return AxisPartialDependence(ranges=ranges, grids=grids, curves=curves)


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


# ---------------------------------------------------------------------------------------------------------------------
# fANOVA


def fanova_importances(
    params_df: pd.DataFrame,
    values: object,
    seed: int = 0,
    *,
    log_params: Sequence[str] = ("learning_rate",),
    normalize: bool = True,
    n_trees: int = 64,
    max_depth: int = 64,
) -> dict[str, float]:
    """fANOVA importances of the columns of ``params_df`` for ``values``, with Optuna's FanovaImportanceEvaluator.

    A throwaway in-memory study gets one COMPLETE trial per row (a ``FloatDistribution`` spanning each column's
    observed range). Optuna's evaluator works on the raw parameter values and its marginals integrate uniformly over
    the distribution's range, so a column named in ``log_params`` (default ``learning_rate``, which the design samples
    on a log scale) enters as log10 of its value: the variance decomposition is then uniform over the log-scaled
    range, as in the design and as ConfigSpace/DeepCAVE (the paper's tool) treat log hyperparameters.

    With ``normalize`` (default) the importances are Optuna's normalised ones and sum to 1; without it they are the
    raw fractions of variance explained by each single parameter's main effect, and 1 − Σ is the interaction mass
    (the share of variance in higher-order effects). A column that is constant gets 0.

    Args:
        params_df: ``[N, n_params]`` one row per configuration, columns = parameter names.
        values: ``[N]`` the objective (e.g. S̄_t(λ)).
        seed: the evaluator's forest seed (deterministic for a fixed seed).
        log_params: columns to log10-transform. normalize: see above. n_trees, max_depth: Optuna's defaults.

    Returns:
        ``{name: importance}`` in the column order of ``params_df``.
    """
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.importance import FanovaImportanceEvaluator, get_param_importances
    from optuna.trial import create_trial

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
    distributions = {name: FloatDistribution(float(data.min()), float(data.max())) for name, data in columns.items()}
    previous = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study()
        study.add_trials(
            [
                create_trial(
                    params={name: float(columns[name][i]) for name in names},
                    distributions=distributions,
                    value=float(y[i]),
                )
                for i in range(y.size)
            ]
        )
        evaluator = FanovaImportanceEvaluator(n_trees=n_trees, max_depth=max_depth, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            raw = get_param_importances(study, evaluator=evaluator, normalize=normalize)
    finally:
        optuna.logging.set_verbosity(previous)
    return {name: float(raw.get(name, 0.0)) for name in names}


def _as_vectors(a: Mapping[str, float] | object, b: Mapping[str, float] | object) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        keys = list(dict.fromkeys([*a.keys(), *b.keys()]))
        return (np.array([float(a.get(k, 0.0)) for k in keys]), np.array([float(b.get(k, 0.0)) for k in keys]))
    if isinstance(a, Mapping) or isinstance(b, Mapping):
        raise TypeError("cosine_distance takes two mappings or two arrays")
    u, v = np.asarray(a, dtype=float).reshape(-1), np.asarray(b, dtype=float).reshape(-1)
    if u.shape != v.shape:
        raise ValueError(f"vectors differ in length: {u.size} vs {v.size}")
    return u, v


def cosine_distance(a: Mapping[str, float] | object, b: Mapping[str, float] | object) -> float:
    """``1 − a·b / (‖a‖ ‖b‖)`` between two importance vectors (0 for the same direction, 1 for orthogonal ones).

    Mappings ``{name: importance}`` are aligned by name (a name missing on one side counts as 0); arrays must have
    equal length. NaN if either vector is zero.
    """
    u, v = _as_vectors(a, b)
    norm = np.linalg.norm(u) * np.linalg.norm(v)
    if norm == 0:
        return float("nan")
    return float(max(0.0, 1.0 - float(u @ v) / norm))


def phase_importance_distances(importances: Sequence[Mapping[str, float]]) -> np.ndarray:
    """``[N_phases, N_phases]`` cosine distances between the phases' importance vectors.

    The adjacent-phase changes t → t + 1 are ``np.diag(matrix, 1)``.
    """
    n = len(importances)
    matrix = np.zeros((n, n))
    for i, j in combinations(range(n), 2):
        matrix[i, j] = matrix[j, i] = cosine_distance(importances[i], importances[j])
    return matrix


@dataclass(frozen=True)
class FanovaDecomposition:
    """fANOVA variance fractions of one objective over the axes: main effects and pairwise interactions.

    Attributes:
        main: ``{axis: V_k / V}``, the fraction of the variance explained by axis k alone (Optuna's unnormalised
            fANOVA importance).
        pairs: ``{(axis_k, axis_l): V_kl / V}`` for k < l in axis order, the fraction explained by the pure pairwise
            interaction (the variance of the two-axis marginal minus both main effects).
    """

    main: dict[str, float]
    pairs: dict[tuple[str, str], float]

    @property
    def interaction(self) -> float:
        """The whole interaction mass 1 − Σ_k V_k/V (pairwise and higher-order), as the (η, α) table reports it."""
        return max(0.0, 1.0 - sum(self.main.values()))

    @property
    def pairwise(self) -> float:
        """Σ_{k<l} V_kl/V."""
        return float(sum(self.pairs.values()))

    @property
    def higher_order(self) -> float:
        """What neither the main effects nor the pairwise interactions explain: max(0, 1 − Σ V_k/V − Σ V_kl/V)."""
        return max(0.0, 1.0 - sum(self.main.values()) - self.pairwise)

    def vector(self) -> dict[str, float]:
        """The whole importance vector: every main effect, every pair (``"a×b"``) and the higher-order rest."""
        return {
            **self.main,
            **{f"{a}×{b}": value for (a, b), value in self.pairs.items()},
            "higher_order": self.higher_order,
        }


def _tree_leaves(tree: object, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leaves of a fitted sklearn tree as boxes within ``bounds [p, 2]``: ``lo [L, p]``, ``hi [L, p]``,
    ``value [L]``."""
    feature, threshold = tree.feature, tree.threshold
    left, right, value = tree.children_left, tree.children_right, tree.value[:, 0, 0]
    los, his, values = [], [], []
    stack = [(0, bounds[:, 0].copy(), bounds[:, 1].copy())]
    while stack:
        node, lo, hi = stack.pop()
        f = feature[node]
        if f < 0:
            los.append(lo)
            his.append(hi)
            values.append(float(value[node]))
            continue
        t = threshold[node]
        left_hi, right_lo = hi.copy(), lo.copy()
        left_hi[f], right_lo[f] = min(hi[f], t), max(lo[f], t)
        stack.append((int(left[node]), lo, left_hi))
        stack.append((int(right[node]), right_lo, hi))
    return np.array(los), np.array(his), np.array(values)


def _marginal_variance(
    lo: np.ndarray, hi: np.ndarray, value: np.ndarray, bounds: np.ndarray, splits: list[np.ndarray], axes: Sequence[int]
) -> float:
    """Var over uniform x_S of the marginal f_S(x_S) = E_{x_rest}[f(x)] of a tree's piecewise-constant f (S = ``axes``,
    one or two features): f_S is constant on the cells between the tree's split points of S."""
    span = bounds[:, 1] - bounds[:, 0]
    rest = [d for d in range(lo.shape[1]) if d not in axes]
    share = value * np.prod((hi[:, rest] - lo[:, rest]) / span[rest], axis=1)  # v_l × its non-S volume fraction
    members, sizes = [], []
    for d in axes:
        points = np.concatenate([[bounds[d, 0]], splits[d], [bounds[d, 1]]])
        mids = 0.5 * (points[1:] + points[:-1])
        members.append(((lo[:, d, None] < mids) & (mids < hi[:, d, None])).astype(float))
        sizes.append(np.diff(points) / span[d])
    if len(axes) == 1:
        marginal, weight = share @ members[0], sizes[0]
    else:
        marginal = np.einsum("l,li,lj->ij", share, members[0], members[1])
        weight = np.outer(sizes[0], sizes[1])
    mean = float(np.sum(weight * marginal))
    return float(np.sum(weight * (marginal - mean) ** 2))


def fanova_decomposition(
    params_df: pd.DataFrame,
    values: object,
    seed: int = 0,
    *,
    log_params: Sequence[str] = ("learning_rate",),
    n_trees: int = 64,
    max_depth: int = 64,
    pairs: bool = True,
) -> FanovaDecomposition:
    """fANOVA over every column of ``params_df``: main effects and pairwise interactions (Hutter et al. 2014).

    The forest is Optuna's :class:`~optuna.importance.FanovaImportanceEvaluator`'s (scikit-learn's
    RandomForestRegressor with ``n_trees`` trees, ``max_depth``, min_samples_split 2, min_samples_leaf 1,
    ``random_state=seed``, the columns in Optuna's order, by name) on the same inputs as :func:`fanova_importances`
    (``log_params`` as log10, each column's range its observed [min, max]), so the main effects equal
    :func:`fanova_importances` ``(normalize=False)``. Per tree, with V its variance over the uniform box and V_S the
    variance of the marginal over the features S, the main effect is V_k/V and the pairwise interaction
    (V_kl − V_k − V_l)/V (clipped at 0); each is the mean over the trees with V > 0. A constant column gets 0.

    Args:
        params_df: ``[N, d]`` one row per configuration, columns = axis names (in axis order).
        values: ``[N]`` the objective. seed: the forest seed. log_params: columns to log10-transform.
        n_trees, max_depth: Optuna's defaults. pairs: also compute the pairwise interactions.

    Returns:
        :class:`FanovaDecomposition` (axes in the column order of ``params_df``).
    """
    from sklearn.ensemble import RandomForestRegressor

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
    active = sorted(name for name in names if np.ptp(columns[name]) > 0)  # Optuna's order; constant columns: 0
    main = dict.fromkeys(names, 0.0)
    pair_names = list(combinations(names, 2)) if pairs else []
    pair_values = dict.fromkeys(pair_names, 0.0)
    if not active:
        return FanovaDecomposition(main, pair_values)
    x = np.column_stack([columns[name] for name in active])
    bounds = np.column_stack([x.min(axis=0), x.max(axis=0)])
    forest = RandomForestRegressor(
        n_estimators=n_trees, max_depth=max_depth, min_samples_split=2, min_samples_leaf=1, random_state=seed
    ).fit(x, y)
    position = {name: i for i, name in enumerate(active)}
    fractions_main: dict[str, list[float]] = {name: [] for name in active}
    fractions_pair: dict[tuple[str, str], list[float]] = {
        pair: [] for pair in pair_names if pair[0] in position and pair[1] in position
    }
    for estimator in forest.estimators_:
        tree = estimator.tree_
        lo, hi, leaf_values = _tree_leaves(tree, bounds)
        volume = np.prod((hi - lo) / (bounds[:, 1] - bounds[:, 0]), axis=1)
        total = float(np.sum(volume * (leaf_values - np.sum(volume * leaf_values)) ** 2))
        if not total > 0:
            continue
        split = tree.feature >= 0
        splits = [np.unique(tree.threshold[split & (tree.feature == d)]) for d in range(len(active))]
        own = {name: _marginal_variance(lo, hi, leaf_values, bounds, splits, [position[name]]) for name in active}
        for name in active:
            fractions_main[name].append(own[name] / total)
        for a, b in fractions_pair:
            joint = _marginal_variance(lo, hi, leaf_values, bounds, splits, [position[a], position[b]])
            fractions_pair[(a, b)].append(max(0.0, joint - own[a] - own[b]) / total)
    if not any(fractions_main.values()):
        raise RuntimeError("Encountered zero total variance in all trees.")
    for name, fractions in fractions_main.items():
        main[name] = float(np.mean(fractions))
    for pair, fractions in fractions_pair.items():
        pair_values[pair] = float(np.mean(fractions))
    return FanovaDecomposition(main, pair_values)
