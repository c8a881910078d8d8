"""Policy-extraction diagnostics over advantage arrays (paper, "Analysis Protocol" and appendix "Robustness").

Goal discrimination:

* :func:`future_random_separation` — ΔA^FR_ij = A(s_i, a_i, g_i⁺) − A(s_i, a_i, g_ij⁻); FR-AUC = Pr(ΔA^FR > 0) and
  Gap = E[ΔA^FR];
* :func:`mean_reciprocal_rank` — MRR = B⁻¹ Σ_i 1/r_i, r_i the rank of g_i⁺ among the K + 1 candidates
  G_i = {g_i⁺} ∪ {g_ij⁻}_{j=1..K} (K = 255 in the paper); :func:`split_cross_goal_matrix` turns a B × B cross-goal
  advantage matrix (diagonal = matched goals) into exactly these inputs, with K = B − 1.

AWR concentration, for matched-goal advantages A_i = A(s_i, a_i, g_i⁺) of a batch of B transitions:

* :func:`awr_weights` — w_i = min{exp(α A_i), w_max} (w_max = 100 in the paper);
* :func:`effective_sample_size` — ESS = (Σ_i w_i)² / (B Σ_i w_i²);
* :func:`top_mass` — Top5 = Σ_{i∈T_0.05} w_i / Σ_i w_i;
* :func:`saturation_mass` — Sat = Σ_i w_i 1[exp(α A_i) ≥ w_max] / Σ_i w_i.

Sensitivity (appendix): :func:`wmax_sensitivity` (w_max ∈ {20, 50, 100, 200}), :func:`normalize_advantages` and
:func:`normalization_sensitivity` (raw, z-score, rank, clipped-std), and advantage-rank stability
(:func:`seed_rank_stability`, :func:`oracle_rank_alignment`). :func:`aggregate_diagnostic` is the per-configuration
mean D̃(λ) = K⁻¹ Σ_k M⁻¹ Σ_m D(λ, k, T, m) used by the diagnostic-success scatter plots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Literal

import numpy as np
import pandas as pd

__all__ = [
    "AWR_ONLY_DIAGNOSTICS",
    "DIAGNOSTIC_NAMES",
    "LEVEL_DIAGNOSTIC_NAMES",
    "TRAINING_DIAGNOSTIC_NAMES",
    "TRAIN_ESS",
    "TRAIN_ESS_256",
    "NORMALIZATIONS",
    "PAPER_K",
    "PAPER_W_MAX",
    "PAPER_W_MAX_GRID",
    "Concentration",
    "FRSeparation",
    "aggregate_diagnostic",
    "awr_concentration",
    "awr_weights",
    "effective_sample_size",
    "effective_temperature",
    "euclidean_progress_oracle",
    "future_random_separation",
    "matched_ranks",
    "mean_reciprocal_rank",
    "normalization_sensitivity",
    "normalize_advantages",
    "oracle_rank_alignment",
    "random_mrr",
    "saturation_mass",
    "seed_rank_stability",
    "split_cross_goal_matrix",
    "top_mass",
    "top_count",
    "wmax_sensitivity",
]

#: The per-member scalar diagnostics, in the order of the paper's table: the keys of the trial attribute
#: ``diagnostics`` (``{name: [value per seed]}``) that the workers write and the analysis reads.
DIAGNOSTIC_NAMES: tuple[str, ...] = ("fr_auc", "gap", "mrr", "ess", "top5", "saturation")
#: HIQL's diagnostics of each level's AWR weights on the probe: ESS, Top-5 and Sat of w = min{exp(α_l A_l), w_max}
#: (``low_*``: A_l = V(s', w) − V(s, w) towards the anchor's subgoal w) and of min{exp(α_h A_h), w_max} (``high_*``:
#: A_h = V(t, g⁺) − V(s, g⁺) towards the matched goal from its subgoal target t); only HIQL's trials carry them.
LEVEL_DIAGNOSTIC_NAMES: tuple[str, ...] = (
    "low_ess",
    "low_top5",
    "low_saturation",
    "high_ess",
    "high_top5",
    "high_saturation",
)
#: The per-seed training-time ESS: of the AWR weights of the member's last training minibatch of the phase, at its full
#: size (table 3 reads it for landscapes whose trials do not store :data:`TRAIN_ESS_256`).
TRAIN_ESS = "train_ess"
#: The same ESS on a fixed subset of the minibatch's first 256 samples (all of it when smaller): the paper's B = 256.
TRAIN_ESS_256 = "train_ess_256"
#: The diagnostics only a training run can give (``gcrl-hpo diagnose`` recomputes the others from checkpoints).
TRAINING_DIAGNOSTIC_NAMES: tuple[str, ...] = (TRAIN_ESS, TRAIN_ESS_256)
#: The diagnostics of the AWR weights w = min{exp(α A), w_max}: they apply only to AWR policy extraction (a DDPG+BC
#: member weighs no samples; its workers store them as NaN and the tables show "n/a"). FR-AUC, Gap and MRR read the
#: critic's advantages and apply to every extractor.
AWR_ONLY_DIAGNOSTICS: tuple[str, ...] = ("ess", "top5", "saturation", TRAIN_ESS, TRAIN_ESS_256)
#: Number of random goals per anchor in the paper's cross-goal ranking (256 candidates).
PAPER_K = 255
#: The trained AWR weight ceiling.
PAPER_W_MAX = 100.0
#: The clipping ceilings of the w_max sensitivity sweep.
PAPER_W_MAX_GRID: tuple[float, ...] = (20.0, 50.0, 100.0, 200.0)
#: The advantage normalisation maps φ of the normalisation sensitivity check.
NORMALIZATIONS: tuple[str, ...] = ("raw", "zscore", "rank", "clipped_std")

TieRule = Literal["average", "pessimistic", "optimistic", "expected"]
Normalization = Literal["raw", "zscore", "rank", "clipped_std"]


def _vector(values: object, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if np.isnan(array).any():
        raise ValueError(f"{name} holds NaN")
    return array


def _negatives(adv_matched: np.ndarray, adv_negatives: object, name: str) -> np.ndarray:
    negatives = np.asarray(adv_negatives, dtype=float)
    if negatives.ndim == 1:
        negatives = negatives[:, None]
    if negatives.ndim != 2 or negatives.shape[0] != adv_matched.shape[0] or negatives.shape[1] == 0:
        raise ValueError(f"{name} must be [B] or [B, K] with B = {adv_matched.shape[0]}, got {negatives.shape}")
    if np.isnan(negatives).any():
        raise ValueError(f"{name} holds NaN")
    return negatives


# ---------------------------------------------------------------------------------------------------------------------
# Goal discrimination


@dataclass(frozen=True)
class FRSeparation:
    """Future-vs-random separation: ``fr_auc`` = Pr(ΔA^FR > 0), ``gap`` = E[ΔA^FR], over ``n_pairs`` = B·K pairs."""

    fr_auc: float
    gap: float
    n_pairs: int


def future_random_separation(adv_future: object, adv_random: object) -> FRSeparation:
    """FR-AUC and Gap of ``ΔA^FR_ij = A_alg(s_i, a_i, g_i⁺) − A_alg(s_i, a_i, g_ij⁻)``.

    ``FR-AUC = Pr(ΔA^FR > 0)`` and ``Gap = E[ΔA^FR]``, both over all B·K (anchor, random goal) pairs. Each pair
    compares the same anchor (s_i, a_i) under its matched future goal and one of its random goals. Ties
    (ΔA^FR = 0) count as failures, as the strict inequality of the paper says (not as ½ as in a Mann–Whitney AUC).

    Args:
        adv_future: ``[B]`` matched-goal advantages A(s_i, a_i, g_i⁺).
        adv_random: ``[B, K]`` random-goal advantages A(s_i, a_i, g_ij⁻), or ``[B]`` for K = 1.

    Returns:
        :class:`FRSeparation`.
    """
    future = _vector(adv_future, "adv_future")
    random = _negatives(future, adv_random, "adv_random")
    delta = future[:, None] - random
    return FRSeparation(fr_auc=float(np.mean(delta > 0)), gap=float(np.mean(delta)), n_pairs=int(delta.size))


def matched_ranks(adv_matched: object, adv_negatives: object, ties: TieRule = "average") -> np.ndarray:
    """Rank r_i of the matched goal g_i⁺ among the K + 1 candidates G_i, r_i = 1 the highest advantage.

    With n_>_i = #{j : A(g_ij⁻) > A(g_i⁺)} and n_=_i = #{j : A(g_ij⁻) = A(g_i⁺)}, ``ties`` picks
    ``"average"`` r_i = 1 + n_> + n_=/2 (the fractional rank, :func:`scipy.stats.rankdata`'s "average"),
    ``"pessimistic"`` r_i = 1 + n_> + n_=, ``"optimistic"`` r_i = 1 + n_>. (For ``"expected"`` see
    :func:`mean_reciprocal_rank`; its ranks here are the average ones.)

    Args:
        adv_matched: ``[B]``. adv_negatives: ``[B, K]`` (or ``[B]`` for K = 1).

    Returns:
        ``[B]`` float ranks in [1, K + 1].
    """
    matched = _vector(adv_matched, "adv_matched")
    negatives = _negatives(matched, adv_negatives, "adv_negatives")
    greater = np.sum(negatives > matched[:, None], axis=1).astype(float)
    equal = np.sum(negatives == matched[:, None], axis=1).astype(float)
    if ties in ("average", "expected"):
        return 1.0 + greater + equal / 2.0
    if ties == "pessimistic":
        return 1.0 + greater + equal
    if ties == "optimistic":
        return 1.0 + greater
    raise ValueError(f"ties must be one of average, pessimistic, optimistic, expected; got {ties!r}")


def mean_reciprocal_rank(adv_matched: object, adv_negatives: object, ties: TieRule = "average") -> float:
    """``MRR = B⁻¹ Σ_{i=1}^{B} 1/r_i``, r_i the rank of g_i⁺ in G_i = {g_i⁺} ∪ {g_ij⁻}_{j=1..K} by A_alg(s_i, a_i, g).

    The paper uses K = 255 (256 candidates; a random ranking gives MRR ≈ H_256/256 ≈ 0.024, :func:`random_mrr`).
    The paper does not say how ties are ranked; the default ``"average"`` uses the fractional rank (see
    :func:`matched_ranks`). ``"expected"`` gives the expectation of 1/r_i under uniformly random tie-breaking,
    (n_= + 1)⁻¹ Σ_{k=0}^{n_=} 1/(1 + n_> + k), so a constant (goal-blind) advantage scores exactly the random
    baseline H_{K+1}/(K+1). Float advantages of a trained critic rarely tie, so the rules differ only for
    degenerate critics.

    Args:
        adv_matched: ``[B]`` matched-goal advantages. adv_negatives: ``[B, K]`` negative-goal advantages.
        ties: ``"average"`` (default), ``"pessimistic"``, ``"optimistic"`` or ``"expected"``.

    Returns:
        MRR ∈ (0, 1]; 1 for a perfect ranking.
    """
    if ties != "expected":
        return float(np.mean(1.0 / matched_ranks(adv_matched, adv_negatives, ties=ties)))
    matched = _vector(adv_matched, "adv_matched")
    negatives = _negatives(matched, adv_negatives, "adv_negatives")
    greater = np.sum(negatives > matched[:, None], axis=1)
    equal = np.sum(negatives == matched[:, None], axis=1)
    # Σ_{k=0}^{n=} 1/(1 + n> + k) = H_{1 + n> + n=} − H_{n>}, with harmonic numbers from a cumulative sum.
    harmonic = np.concatenate([[0.0], np.cumsum(1.0 / np.arange(1, negatives.shape[1] + 2))])
    return float(np.mean((harmonic[1 + greater + equal] - harmonic[greater]) / (equal + 1)))


def random_mrr(k: int = PAPER_K) -> float:
    """MRR of a uniformly random ranking among K + 1 candidates: H_{K+1}/(K+1) (≈ 0.0239 for K = 255)."""
    if k < 0:
        raise ValueError(f"k must be ≥ 0, got {k}")
    return float(np.sum(1.0 / np.arange(1, k + 2)) / (k + 1))


def split_cross_goal_matrix(adv_matrix: object) -> tuple[np.ndarray, np.ndarray]:
    """Split a B × B cross-goal advantage matrix into matched and negative advantages.

    Entry (i, j) is A_alg(s_i, a_i, g_j) with g_i the matched (future) goal of anchor i, so the diagonal holds
    A(s_i, a_i, g_i⁺) and row i's off-diagonal entries are the K = B − 1 random goals of anchor i (the other anchors'
    goals). With B = 256 this is the paper's K = 255.

    Args:
        adv_matrix: ``[B, B]``.

    Returns:
        ``(adv_matched [B], adv_negatives [B, B−1])`` (the negatives keep their column order, the diagonal removed).
    """
    matrix = np.asarray(adv_matrix, dtype=float)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or matrix.shape[0] < 2:
        raise ValueError(f"adv_matrix must be square [B, B] with B ≥ 2, got {matrix.shape}")
    b = matrix.shape[0]
    off_diagonal = ~np.eye(b, dtype=bool)
    return np.diag(matrix).copy(), matrix[off_diagonal].reshape(b, b - 1)


# ---------------------------------------------------------------------------------------------------------------------
# AWR concentration


def awr_weights(adv: object, alpha: float, w_max: float = PAPER_W_MAX) -> np.ndarray:
    """``w_i = min{exp(α A_i), w_max}``, the clipped AWR weights.

    exp overflows to +inf for huge α A_i and is then clipped to exactly w_max, so a saturated weight equals w_max
    bit for bit (which :func:`saturation_mass` relies on).

    Args:
        adv: advantages A_i, any shape (``[B]`` for one batch). alpha: the AWR temperature α. w_max: the ceiling.

    Returns:
        Weights of the same shape as ``adv``.
    """
    if not w_max > 0:
        raise ValueError(f"w_max must be > 0, got {w_max}")
    values = np.asarray(adv, dtype=float)
    with np.errstate(over="ignore"):
        return np.minimum(np.exp(alpha * values), float(w_max))


def _weights(weights: object) -> np.ndarray:
    array = np.asarray(weights, dtype=float)
    if array.ndim == 0 or array.shape[-1] == 0:
        raise ValueError(f"weights must have a non-empty last axis, got shape {array.shape}")
    if np.isnan(array).any() or (array < 0).any():
        raise ValueError("weights must be non-negative and not NaN")
    return array


def effective_sample_size(weights: object) -> float | np.ndarray:
    """Normalised effective sample size ``ESS = (Σ_i w_i)² / (B Σ_i w_i²)`` over the last axis.

    ESS = 1 for equal weights and 1/B for a single non-zero weight. All-zero weights give NaN.

    Args:
        weights: ``[B]`` (a float comes back) or ``[..., B]`` (an array of ESS over the leading axes).
    """
    w = _weights(weights)
    b = w.shape[-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        ess = np.sum(w, axis=-1) ** 2 / (b * np.sum(w**2, axis=-1))
    return float(ess) if np.ndim(ess) == 0 else ess


def top_count(n: int, fraction: float = 0.05) -> int:
    """|T_fraction| = ⌈fraction · n⌉ (at least 1): the size of the top set of :func:`top_mass`.

    The paper says "the largest 5 % of weights" without a rounding rule; we round up, as its top-10 % configuration
    sets do (q = ⌈0.10 · |C|⌉): 13 of B = 256 weights, 640 of the 12 800 of the w_max sweep. The product is rounded
    to 12 digits first so that e.g. 0.05 · 200 counts as exactly 10.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    return max(1, math.ceil(round(fraction * n, 12)))


def top_mass(weights: object, fraction: float = 0.05) -> float | np.ndarray:
    """Top-5 % weight mass ``Top5 = Σ_{i∈T_0.05} w_i / Σ_i w_i``, T_0.05 the ⌈0.05·B⌉ largest weights (last axis).

    Ties at the cut-off do not matter (the sum of the largest n values is the same whichever tied one is taken).

    Args:
        weights: ``[B]`` or ``[..., B]``. fraction: the top fraction (0.05 in the paper); see :func:`top_count`.

    Returns:
        A float in [fraction-ish, 1] (or an array over the leading axes); NaN for all-zero weights.
    """
    w = _weights(weights)
    n = top_count(w.shape[-1], fraction)
    top = -np.sort(-w, axis=-1)[..., :n]
    with np.errstate(invalid="ignore", divide="ignore"):
        mass = np.sum(top, axis=-1) / np.sum(w, axis=-1)
    return float(mass) if np.ndim(mass) == 0 else mass


def saturation_mass(weights: object, w_max: float = PAPER_W_MAX) -> float | np.ndarray:
    """Saturation mass ``Sat = Σ_i w_i 1[exp(α A_i) ≥ w_max] / Σ_i w_i`` (last axis).

    For weights from :func:`awr_weights` with the same ``w_max``, exp(α A_i) ≥ w_max holds exactly when w_i = w_max
    (w_i = min{exp(α A_i), w_max}), so the indicator is read off the weights as 1[w_i ≥ w_max].

    Args:
        weights: ``[B]`` or ``[..., B]`` clipped AWR weights. w_max: the ceiling they were clipped at.

    Returns:
        Sat ∈ [0, 1] (or an array over the leading axes); NaN for all-zero weights.
    """
    w = _weights(weights)
    with np.errstate(invalid="ignore", divide="ignore"):
        mass = np.sum(np.where(w >= w_max, w, 0.0), axis=-1) / np.sum(w, axis=-1)
    return float(mass) if np.ndim(mass) == 0 else mass


@dataclass(frozen=True)
class Concentration:
    """AWR concentration of one batch: ESS, Top-5 % mass and saturation mass."""

    ess: float
    top5: float
    saturation: float


def awr_concentration(adv: object, alpha: float, w_max: float = PAPER_W_MAX, fraction: float = 0.05) -> Concentration:
    """ESS, Top-5 mass and Sat of w = min{exp(α A), w_max} for matched-goal advantages ``adv [B]``."""
    weights = awr_weights(_vector(adv, "adv"), alpha, w_max)
    return Concentration(
        ess=float(effective_sample_size(weights)),
        top5=float(top_mass(weights, fraction)),
        saturation=float(saturation_mass(weights, w_max)),
    )


def _per_config(advantages: object, alphas: object) -> tuple[list[np.ndarray], np.ndarray]:
    """A⁺(λ) per configuration (a list of 1-D arrays, lengths may differ) and α(λ) as an array."""
    if isinstance(advantages, np.ndarray) and advantages.ndim == 2:
        vectors = [row for row in advantages]
    else:
        vectors = [np.ravel(np.asarray(a, dtype=float)) for a in advantages]  # type: ignore[union-attr]
    alpha = np.asarray(alphas, dtype=float).reshape(-1)
    if len(vectors) != alpha.size or alpha.size == 0:
        raise ValueError(f"{len(vectors)} advantage vectors but {alpha.size} temperatures")
    return [_vector(v, "advantages[λ]") for v in vectors], alpha


def wmax_sensitivity(
    advantages: object,
    alphas: object,
    w_max_values: Sequence[float] = PAPER_W_MAX_GRID,
    fraction: float = 0.05,
    per_config: bool = False,
) -> pd.DataFrame:
    """ESS(λ; w_max) and Top-5(λ; w_max) recomputed for each clipping ceiling, averaged over configurations.

    For each configuration, A⁺(λ) is its matched-goal (diagonal) advantage vector with the seeds' and batches'
    diagonals concatenated (|A⁺(λ)| = B·K·M in the paper); w(λ; w_max)_i = min{exp(α(λ) A⁺(λ)_i), w_max}. Each
    summary cell is the mean over C of the per-configuration values. Sat (saturation mass) is reported too.

    Args:
        advantages: ``[N_configs, n]`` or a sequence of N_configs 1-D arrays (the concatenated A⁺(λ)).
        alphas: ``[N_configs]`` trained temperatures α(λ).
        w_max_values: the ceilings (paper: 20, 50, 100, 200).
        fraction: the top fraction of Top-5.
        per_config: return the per-(configuration, w_max) values instead of the means.

    Returns:
        Index ``w_max`` with columns ``ess``, ``top5``, ``saturation`` (means over C); with ``per_config`` a long
        frame with columns ``config`` (position in ``advantages``), ``w_max``, ``ess``, ``top5``, ``saturation``.
    """
    vectors, alpha = _per_config(advantages, alphas)
    rows = []
    for w_max in w_max_values:
        for index, (vector, a) in enumerate(zip(vectors, alpha, strict=True)):
            c = awr_concentration(vector, float(a), float(w_max), fraction)
            row = {"config": index, "w_max": float(w_max), "ess": c.ess, "top5": c.top5, "saturation": c.saturation}
            rows.append(row)
    frame = pd.DataFrame(rows)
    if per_config:
        return frame
    return frame.groupby("w_max", sort=False)[["ess", "top5", "saturation"]].mean()


# ---------------------------------------------------------------------------------------------------------------------
# Advantage normalisation


def normalize_advantages(adv: object, method: Normalization = "raw") -> np.ndarray:
    """The normalisation maps φ of the sensitivity check, applied to one configuration's A⁺ ``[n]``.

    * ``raw``: φ(A)_i = A_i.
    * ``zscore``: φ(A)_i = (A_i − μ)/σ.
    * ``rank``: φ(A)_i = rank_i(A)/(|A| − 1) ∈ [0, 1], with 0-based ranks (the smallest value 0, the largest
      |A| − 1) and tied values given their average rank (the paper does not say how ties are ranked).
    * ``clipped_std``: φ(A)_i = (clip(A_i, μ − 3σ, μ + 3σ) − μ̃)/σ̃, μ̃, σ̃ computed after the clip.

    μ, σ are the mean and the population standard deviation (ddof = 0; the paper does not say which). If σ (or σ̃)
    is 0 — all advantages equal — the z-score maps return zeros (equal weights), and ``rank`` of a single value
    returns 0.

    Args:
        adv: ``[n]`` advantages. method: ``raw``, ``zscore``, ``rank`` or ``clipped_std``.

    Returns:
        ``[n]`` normalised advantages (a new array).
    """
    values = _vector(adv, "adv")
    if method == "raw":
        return values.copy()
    if method == "rank":
        if values.size == 1:
            return np.zeros(1)
        from scipy import stats  # imported here: the read-only commands load this module

        return (stats.rankdata(values, method="average") - 1.0) / (values.size - 1)
    if method in ("zscore", "clipped_std"):
        mu, sigma = values.mean(), values.std()
        if method == "clipped_std":
            values = np.clip(values, mu - 3.0 * sigma, mu + 3.0 * sigma)
            mu, sigma = values.mean(), values.std()
        if sigma == 0 or not np.isfinite(sigma):
            return np.zeros_like(values)
        return (values - mu) / sigma
    raise ValueError(f"method must be one of {', '.join(NORMALIZATIONS)}; got {method!r}")


def effective_temperature(method: Normalization, alpha: float) -> float:
    """α_eff: the trained α(λ) for ``raw``, 1 for the rescaling maps (they absorb the magnitude)."""
    if method not in NORMALIZATIONS:
        raise ValueError(f"method must be one of {', '.join(NORMALIZATIONS)}; got {method!r}")
    return float(alpha) if method == "raw" else 1.0


def normalization_sensitivity(
    advantages: object,
    alphas: object,
    methods: Sequence[str] = NORMALIZATIONS,
    w_max: float = PAPER_W_MAX,
    per_config: bool = False,
) -> pd.DataFrame:
    """ESS of min{exp(α_eff φ(A⁺(λ))), w_max} for each normalisation φ, averaged over configurations.

    Args:
        advantages: ``[N_configs, n]`` or a sequence of 1-D arrays (A⁺(λ) per configuration).
        alphas: ``[N_configs]`` trained α(λ) (used only by ``raw``; see :func:`effective_temperature`).
        methods: the maps (default all four). w_max: the ceiling (the trained 100).
        per_config: return per-(configuration, method) values instead of the means.

    Returns:
        Index ``method`` with columns ``ess``, ``top5`` (means over C), or the long per-configuration frame.
        (Rank normalisation gives ESS → 2(e − 1)/(e + 1) ≈ 0.924 for large n whatever the advantages.)
    """
    vectors, alpha = _per_config(advantages, alphas)
    rows = []
    for method in methods:
        for index, (vector, a) in enumerate(zip(vectors, alpha, strict=True)):
            phi = normalize_advantages(vector, method)  # type: ignore[arg-type]
            weights = awr_weights(phi, effective_temperature(method, float(a)), w_max)  # type: ignore[arg-type]
            rows.append(
                {
                    "config": index,
                    "method": method,
                    "ess": float(effective_sample_size(weights)),
                    "top5": float(top_mass(weights)),
                }
            )
    frame = pd.DataFrame(rows)
    if per_config:
        return frame
    return frame.groupby("method", sort=False)[["ess", "top5"]].mean()


# ---------------------------------------------------------------------------------------------------------------------
# Advantage-rank stability and oracle alignment


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    if np.all(x == x[0]) or np.all(y == y[0]):
        return float("nan")
    from scipy import stats  # imported here: the read-only commands load this module

    return float(stats.spearmanr(x, y).statistic)


def seed_rank_stability(adv_by_seed: object) -> float:
    """Seed Spearman r: the mean over seed pairs (k, k') of Spearman ρ(A_k, A_k') on the same transitions.

    The paper reports one "seed Spearman r" per algorithm measuring "stability across seeds" without the formula;
    we take the K seeds' advantage vectors A_k = A_alg,k(s_i, a_i, g_i) on one shared batch of B transitions and
    average the Spearman rank correlation over the K(K−1)/2 unordered pairs. A pair with a constant vector has no
    rank correlation and is skipped (NaN if all are).

    Args:
        adv_by_seed: ``[N_seeds, B]``, N_seeds ≥ 2.

    Returns:
        Mean pairwise Spearman r ∈ [−1, 1].
    """
    array = np.asarray(adv_by_seed, dtype=float)
    if array.ndim != 2 or array.shape[0] < 2 or array.shape[1] < 2:
        raise ValueError(f"adv_by_seed must be [N_seeds ≥ 2, B ≥ 2], got {array.shape}")
    values = [_spearman(array[k], array[j]) for k, j in combinations(range(array.shape[0]), 2)]
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def oracle_rank_alignment(adv: object, oracle_adv: object) -> float:
    """Oracle Spearman r: Spearman ρ between learned advantages and an oracle advantage on the same transitions.

    With ``adv`` of shape ``[N_seeds, B]`` the per-seed correlations are averaged (our choice; the paper gives one
    number per algorithm). The paper's oracle is a Euclidean maze-distance advantage, see
    :func:`euclidean_progress_oracle`.

    Args:
        adv: ``[B]`` or ``[N_seeds, B]`` learned advantages. oracle_adv: ``[B]``.
    """
    oracle = _vector(oracle_adv, "oracle_adv")
    array = np.asarray(adv, dtype=float)
    rows = array[None, :] if array.ndim == 1 else array
    if rows.ndim != 2 or rows.shape[1] != oracle.size:
        raise ValueError(f"adv must be [B] or [N_seeds, B] with B = {oracle.size}, got {array.shape}")
    values = [_spearman(row, oracle) for row in rows]
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def euclidean_progress_oracle(position: object, next_position: object, goal: object) -> np.ndarray:
    """Euclidean oracle advantage A*(s, s', g) = ‖p(s) − p(g)‖₂ − ‖p(s') − p(g)‖₂ (one-step distance reduction).

    Args:
        position, next_position, goal: ``[B, d]`` positions (the xy of the agent and of the goal in AntMaze).

    Returns:
        ``[B]``; positive when the transition moves towards the goal.
    """
    p, q, g = (np.asarray(x, dtype=float) for x in (position, next_position, goal))
    if not (p.shape == q.shape == g.shape) or p.ndim != 2:
        raise ValueError(
            f"position, next_position and goal must share one [B, d] shape: {p.shape}, {q.shape}, {g.shape}"
        )
    return np.linalg.norm(p - g, axis=1) - np.linalg.norm(q - g, axis=1)


# ---------------------------------------------------------------------------------------------------------------------
# Aggregation


def aggregate_diagnostic(values: object) -> np.ndarray:
    """``D̃(λ) = K⁻¹ Σ_k M⁻¹ Σ_m D(λ, k, T, m)``: per-configuration mean of a per-batch diagnostic.

    Args:
        values: ``[N_configs, N_seeds, M]`` (or ``[N_configs, N_seeds]`` for one batch per seed).

    Returns:
        ``[N_configs]``. With equal M per seed the nested mean equals the plain mean over the trailing axes.
    """
    array = np.asarray(values, dtype=float)
    if array.ndim not in (2, 3):
        raise ValueError(f"values must be [N_configs, N_seeds(, M)], got {array.shape}")
    return array.reshape(array.shape[0], -1).mean(axis=1)
