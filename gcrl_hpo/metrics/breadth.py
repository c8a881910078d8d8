"""Landscape breadth: ε-optimality mass ρ_ε, mean/maximum success and seed variance (paper, "Analysis Protocol").

Everything here is a pure function of a success matrix ``success [N_configs, N_seeds]`` holding S_t(λ, k), the
single-seed success of configuration λ with seed k at one phase t (a 1-D ``[N_configs]`` array is read as the seed
means S̄_t(λ) already). Values must be finite: a missing (failed) seed has to be dropped or imputed by the caller,
because silently averaging over fewer seeds would change what S̄_t(λ) means.

Symbols follow the paper: C is the configuration set (|C| = 64 in the paper), K the number of seeds (5),
S̄_t(λ) = K⁻¹ Σ_k S_t(λ, k) the seed mean.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "LandscapeBreadth",
    "SeedVarianceSummary",
    "config_means",
    "epsilon_mass",
    "landscape_breadth",
    "max_success",
    "mean_seed_variance",
    "mean_success",
    "seed_variance",
    "seed_variance_summary",
    "success_matrix",
]

#: Relative tolerance of the comparison S̄ ≥ ε·max S̄ in :func:`epsilon_mass` (floating-point hygiene only).
EPSILON_MASS_RTOL = 1e-12


def _finite_array(values: object, name: str, ndim: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim not in ndim:
        raise ValueError(f"{name} must have {' or '.join(str(d) for d in ndim)} dimension(s), got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds non-finite values (drop or impute missing seeds first)")
    return array


def config_means(success: object) -> np.ndarray:
    """S̄_t(λ) = K⁻¹ Σ_k S_t(λ, k), the seed mean of each configuration.

    Args:
        success: ``[N_configs, N_seeds]`` single-seed successes, or ``[N_configs]`` seed means (returned as is).

    Returns:
        ``[N_configs]`` float array.
    """
    array = _finite_array(success, "success", (1, 2))
    return array if array.ndim == 1 else array.mean(axis=1)


def max_success(success: object) -> float:
    """max_{λ∈C} S̄_t(λ): the best sampled configuration's seed-mean success. ``success``: ``[N_configs, N_seeds]``."""
    return float(config_means(success).max())


def mean_success(success: object) -> float:
    """μ = |C|⁻¹ Σ_{λ∈C} S̄_t(λ), the full-grid mean success; ``success``: ``[N_configs, N_seeds]`` or ``[N]``."""
    return float(config_means(success).mean())


def epsilon_mass(success: object, epsilon: float) -> float:
    """ε-optimality mass ``ρ_ε(t) = |C|⁻¹ Σ_{λ∈C} 1[S̄_t(λ) ≥ ε · max_{λ'∈C} S̄_t(λ')]``.

    The comparison is inclusive (≥, as in the paper), with a relative tolerance of :data:`EPSILON_MASS_RTOL` ·
    max S̄ so that e.g. S̄ = 0.72 counts for ε = 0.9 and max S̄ = 0.8 although 0.9·0.8 rounds above 0.72.
    If every configuration has zero success, max S̄ = 0 and every configuration satisfies 0 ≥ 0, so ρ_ε = 1
    (the formula's value; read it together with :func:`max_success`, as the paper says).

    Args:
        success: ``[N_configs, N_seeds]`` single-seed successes S_t(λ, k) or ``[N_configs]`` seed means S̄_t(λ).
        epsilon: ε ∈ [0, 1] (the paper reports ρ_0.9 and ρ_0.8).

    Returns:
        ρ_ε ∈ [0, 1] as a float.
    """
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
    means = config_means(success)
    best = means.max()
    threshold = epsilon * best - EPSILON_MASS_RTOL * abs(best)
    return float(np.mean(means >= threshold))


@dataclass(frozen=True)
class LandscapeBreadth:
    """Breadth of one phase's landscape.

    Attributes:
        max_success: max_λ S̄_t(λ).
        mean_success: |C|⁻¹ Σ_λ S̄_t(λ).
        rho: ``{ε: ρ_ε(t)}``.
        n_configs: |C|.
    """

    max_success: float
    mean_success: float
    rho: dict[float, float]
    n_configs: int


def landscape_breadth(success: object, epsilons: Sequence[float] = (0.9, 0.8)) -> LandscapeBreadth:
    """Maximum success, mean success and ρ_ε for each ε of ``epsilons`` (default the paper's ρ_0.9, ρ_0.8).

    Args:
        success: ``[N_configs, N_seeds]`` or ``[N_configs]``.
        epsilons: the ε values.
    """
    means = config_means(success)
    return LandscapeBreadth(
        max_success=float(means.max()),
        mean_success=float(means.mean()),
        rho={float(eps): epsilon_mass(means, eps) for eps in epsilons},
        n_configs=int(means.size),
    )


def seed_variance(success: object) -> np.ndarray:
    """Unbiased seed variance ``σ²(λ) = (K−1)⁻¹ Σ_k (S_T(λ, k) − S̄_T(λ))²`` of each configuration.

    Args:
        success: ``[N_configs, N_seeds]`` with N_seeds = K ≥ 2.

    Returns:
        ``[N_configs]`` float array.
    """
    array = _finite_array(success, "success", (2,))
    if array.shape[1] < 2:
        raise ValueError(f"the unbiased seed variance needs at least 2 seeds, got {array.shape[1]}")
    return array.var(axis=1, ddof=1)


def mean_seed_variance(success: object) -> float:
    """``ν^(a,e) = |C|⁻¹ Σ_{λ∈C} σ²(λ)``, the mean unbiased seed variance. ``success``: ``[N_configs, N_seeds]``."""
    return float(seed_variance(success).mean())


@dataclass(frozen=True)
class SeedVarianceSummary:
    """One environment's row of the seed-variance table: min_a ν^(a,e), max_a ν^(a,e) and ¼ Σ_a ν^(a,e)."""

    min: float
    max: float
    mean: float


def seed_variance_summary(nu_by_algorithm: Mapping[str, float]) -> SeedVarianceSummary:
    """min, max and mean over algorithms of ν^(a,e) (:func:`mean_seed_variance` of each algorithm, one environment)."""
    values = np.asarray(list(nu_by_algorithm.values()), dtype=float)
    if values.size == 0:
        raise ValueError("nu_by_algorithm is empty")
    return SeedVarianceSummary(min=float(values.min()), max=float(values.max()), mean=float(values.mean()))


def success_matrix(
    frame: pd.DataFrame, config: str = "config", seed: str = "seed", value: str = "success"
) -> tuple[np.ndarray, pd.Index, pd.Index]:
    """Pivot a long table (one row per configuration and seed) into ``success [N_configs, N_seeds]``.

    Args:
        frame: columns ``config``, ``seed`` and ``value``; each (config, seed) pair at most once.
        config, seed, value: the column names.

    Returns:
        ``(matrix, config_index, seed_index)``: rows follow the sorted configuration labels, columns the sorted seed
        labels. A missing (config, seed) cell is NaN; the breadth functions refuse NaN, so drop or impute first.
    """
    if frame.duplicated([config, seed]).any():
        raise ValueError(f"duplicate ({config}, {seed}) rows")
    table = frame.pivot(index=config, columns=seed, values=value).sort_index().sort_index(axis=1)
    return table.to_numpy(dtype=float), table.index, table.columns
