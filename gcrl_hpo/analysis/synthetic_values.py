"""The made-up values of a synthetic stored landscape (:mod:`gcrl_hpo.analysis.synthetic`), no training involved.

:func:`synthetic_results` makes the per-seed success, R_dist and scalar diagnostics of a design's unit coordinates;
:func:`raw_arrays_bytes` one trial's made-up raw-array artifact (the matched-goal advantages A⁺ per seed next to an
oracle advantage, see :mod:`gcrl_hpo.storage.raw_arrays`).

The numbers are made up but plausible: the seed-mean success is a bump in the unit (u_η, u_α) plane whose centre
drifts from phase to phase, per-seed successes are multiples of 1/10 (ten evaluation episodes), R_dist follows the
success, and the diagnostics are noisy functions of it. Each axis beyond η and α multiplies the success by a bump of
its own unit coordinate. This module is not used by the analysis itself.
"""

from __future__ import annotations

import numpy as np

from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES
from gcrl_hpo.storage.raw_arrays import RawArrays, encode_raw_arrays

__all__ = ["raw_arrays_bytes", "synthetic_results"]


def _extra_factor(units: np.ndarray) -> np.ndarray:
    """``[N]`` the success factor of the axes beyond η and α (1 for a 2-D design): per extra axis k a bump of u_k,
    0.3 + 0.7 exp(−½ ((u_k − c_k)/0.25)²), with c_k spread over (0.25, 0.75) and the first extra axis the strongest."""
    factor = np.ones(units.shape[0])
    for k in range(2, units.shape[1]):
        centre = 0.25 + 0.5 * (((k - 2) * 0.618034) % 1.0)
        floor = 0.3 + 0.1 * (k - 2)  # later axes matter less
        factor *= min(floor, 0.9) + (1.0 - min(floor, 0.9)) * np.exp(-0.5 * ((units[:, k] - centre) / 0.25) ** 2)
    return factor


def _bump(units: np.ndarray, centre: tuple[float, float], height: float) -> np.ndarray:
    """``[N]`` a Gaussian bump of ``height`` at ``centre`` in the (u_η, u_α) plane (widths 0.2 and 0.45)."""
    d_eta = (units[:, 0] - centre[0]) / 0.2
    d_alpha = (units[:, 1] - centre[1]) / 0.45
    return height * np.exp(-0.5 * (d_eta**2 + d_alpha**2))


def synthetic_results(
    units: np.ndarray, n_phases: int, n_seeds: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Plausible ``success``, ``r_dist`` ``[P, N, K]`` and diagnostics ``{name: [P, N, K]}`` for ``units [N, d]``.

    Per phase t the seed-mean success is a bump (height rising over the phases) whose centre drifts in the
    (u_η, u_α) plane from a landscape-specific start, times a fixed bump per axis beyond η and α (none for d = 2);
    each seed adds noise and rounds to tenths (ten episodes). The
    diagnostics follow the success with landscape-specific slopes (possibly negative) plus configuration-level and
    seed-level noise, so that no diagnostic predicts success exactly.
    """
    n = units.shape[0]
    success = np.zeros((n_phases, n, n_seeds))
    r_dist = np.zeros_like(success)
    diagnostics = {name: np.zeros_like(success) for name in DIAGNOSTIC_NAMES}
    start = (rng.uniform(0.35, 0.75), rng.uniform(0.25, 0.75))
    peak = rng.uniform(0.55, 1.0)
    slopes = {
        "fr_auc": rng.uniform(-0.05, 0.15),
        "gap": rng.uniform(-0.2, 0.5),
        "mrr": rng.uniform(0.0, 0.08),
        "ess": rng.uniform(-0.4, 0.2),
    }
    ess_level = rng.uniform(0.15, 0.6)
    for t in range(n_phases):
        frac = t / max(1, n_phases - 1)
        centre = (start[0] + 0.1 * np.sin(1.7 * t), start[1] + 0.15 * np.cos(1.3 * t) - 0.15)
        base = _bump(units, centre, peak * (0.55 + 0.45 * frac))
        if units.shape[1] > 2:
            base = base * _extra_factor(units)

        def noisy(scale: float) -> np.ndarray:
            return rng.normal(0.0, scale, size=(n, 1)) + rng.normal(0.0, scale / 2, size=(n, n_seeds))

        success[t] = np.clip(np.round((base[:, None] + rng.normal(0.0, 0.05, (n, n_seeds))) * 10.0) / 10.0, 0, 1)
        r_dist[t] = np.clip(0.2 + 0.75 * base[:, None] + rng.normal(0.0, 0.03, size=(n, n_seeds)), 0.0, 1.0)
        ess = ess_level + slopes["ess"] * base[:, None] - 0.1 * units[:, 1:2] + noisy(0.06)
        ess = np.clip(ess, 0.02, 1.0)
        diagnostics["ess"][t] = ess
        diagnostics["top5"][t] = np.clip(0.05 + 0.6 * (1.0 - ess) ** 2 + noisy(0.01), 0.05, 1.0)
        diagnostics["saturation"][t] = np.clip((1.0 - ess) * units[:, 1:2] * 0.3 + noisy(0.01), 0.0, 1.0)
        diagnostics["fr_auc"][t] = np.clip(0.5 + slopes["fr_auc"] * base[:, None] + noisy(0.02), 0.0, 1.0)
        diagnostics["gap"][t] = slopes["gap"] * base[:, None] + noisy(0.06)
        diagnostics["mrr"][t] = np.clip(0.024 + slopes["mrr"] * base[:, None] + noisy(0.01), 0.004, 1.0)
    return success, r_dist, diagnostics


def raw_arrays_bytes(
    success_mean: float, alpha: float, n_seeds: int, batch: int, oracle: np.ndarray, rng: np.random.Generator
) -> bytes:
    """One trial's encoded raw arrays: per seed, A⁺ over ``batch`` transitions (``oracle`` weighted by
    0.3 + 0.6 · ``success_mean``, plus noise shared by the seeds and noise of each seed, all scaled by
    0.2 / (1 + 0.02 · ``alpha``)), with ``oracle`` as the oracle advantage."""
    shared = rng.normal(size=batch)
    weight = 0.3 + 0.6 * success_mean
    scale = 0.2 / (1.0 + 0.02 * alpha)
    adv = np.stack([scale * (weight * oracle + 0.5 * shared + 0.4 * rng.normal(size=batch)) for _ in range(n_seeds)])
    return encode_raw_arrays(RawArrays(seeds=tuple(range(n_seeds)), adv_matched=adv, oracle_adv=oracle))
