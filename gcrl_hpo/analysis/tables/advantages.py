"""Tables 4, 8 and 9, read from the raw arrays (the matched-goal advantages A⁺ per seed and the oracle advantage).

* :func:`advantage_rank_table` (table 4, ``advantage_rank``): seed Spearman r and oracle Spearman r of the best
  configuration of T;
* :func:`wmax_table` (table 8, ``wmax``): ESS and Top-5 of the AWR weights for each clipping ceiling w_max, averaged
  over the configurations of T;
* :func:`normalization_table` (table 9, ``normalization``): ESS under raw, z-score, clipped-std and rank advantages.

Tables 8 and 9 share one builder (:func:`_advantage_sensitivity`): a DDPG+BC landscape's row is n/a, an AWR one's
is the measure over the concatenated A⁺ of every configuration with raw arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from gcrl_hpo.analysis.loading import LandscapeData, best_config
from gcrl_hpo.analysis.tables.core import NOT_APPLICABLE, Table, TableContext, make_table, no_target
from gcrl_hpo.analysis.tables.formatting import (
    awr_footnote,
    fmt,
    ident,
    ident_display,
    sorted_targets,
    value_footnote,
)
from gcrl_hpo.metrics.awr_concentration import PAPER_W_MAX
from gcrl_hpo.metrics.rank_stability import oracle_rank_alignment, seed_rank_stability
from gcrl_hpo.metrics.sensitivity import NORMALIZATIONS, normalization_sensitivity, wmax_sensitivity

__all__ = ["advantage_rank_table", "normalization_table", "wmax_table"]

#: What a sensitivity table computes from the A⁺ vectors and α of the configurations: (frame values, display texts).
_Measure = Callable[[list[np.ndarray], np.ndarray], tuple[dict[str, float], dict[str, str]]]


# -- 4 -----------------------------------------------------------------------------------------------------------------


def advantage_rank_table(ctx: TableContext) -> Table:
    """Table 4: one row per landscape whose best configuration of T has raw arrays."""
    rows, display, missing = [], [], no_target(ctx)
    for land, phase in sorted_targets(ctx.with_target()):
        best = best_config(land, phase)
        if best is None:  # no finite result (target_phase rules this out)
            continue
        if not land.has_value:  # no advantage to rank (GCBC)
            rows.append({**ident(land, phase), "config": int(best["config_index"]), "seed_spearman": math.nan,
                         "oracle_spearman": math.nan, "n_transitions": 0})  # fmt: skip
            display.append({**ident_display(land, phase), "Seed r": NOT_APPLICABLE, "Oracle r": NOT_APPLICABLE})
            continue
        raw = ctx.raw_arrays(land, phase, best)
        if raw is None:
            missing.append(
                f"{land.name}: raw arrays (matched-goal advantages per seed) of config {int(best['config_index'])} "
                f"phase {phase} are not available"
            )
            continue
        seed_r = seed_rank_stability(raw.adv_matched) if raw.adv_matched.shape[0] >= 2 else math.nan
        if raw.adv_matched.shape[0] < 2:
            missing.append(f"{land.name}: seed r needs ≥ 2 seeds in the raw arrays")
        oracle_r = math.nan
        if raw.oracle_adv is None:
            missing.append(f"{land.name}: the raw arrays hold no oracle advantage (oracle r)")
        else:
            oracle_r = oracle_rank_alignment(raw.adv_matched, raw.oracle_adv)
        rows.append(
            {
                **ident(land, phase),
                "config": int(best["config_index"]),
                "seed_spearman": seed_r,
                "oracle_spearman": oracle_r,
                "n_transitions": int(raw.adv_matched.shape[1]),
            }
        )
        display.append({**ident_display(land, phase), "Seed r": fmt(seed_r, 3), "Oracle r": fmt(oracle_r, 3)})
    return make_table("advantage_rank", rows, display, missing=missing, caption_extra=value_footnote(ctx.landscapes))


# -- 8, 9 --------------------------------------------------------------------------------------------------------------


def wmax_table(ctx: TableContext) -> Table:
    """Table 8: ESS, Top-5 (and, in the frame, the saturation) for every w_max of the options' grid."""
    grid = ctx.options.w_max_grid
    measures = (("ess", "ESS"), ("top5", "Top-5"), ("saturation", "Sat"))

    def measure(vectors: list[np.ndarray], alphas: np.ndarray) -> tuple[dict[str, float], dict[str, str]]:
        result = wmax_sensitivity(vectors, alphas, w_max_values=grid)
        values, texts = {}, {}
        for column, label in measures:
            for w in grid:
                value = float(result.loc[float(w), column])
                values[f"{column}_w{w:g}"] = value
                if column != "saturation":
                    texts[f"{label} w_max={w:g}"] = fmt(value, 3)
        return values, texts

    columns = [f"{column}_w{w:g}" for column, _ in measures for w in grid]
    labels = [f"{label} w_max={w:g}" for _, label in measures if label != "Sat" for w in grid]
    return _advantage_sensitivity(ctx, "wmax", columns, labels, measure)


def normalization_table(ctx: TableContext) -> Table:
    """Table 9: the ESS of the AWR weights (w_max = 100) under each advantage normalisation."""
    labels = {"raw": "Raw ESS", "zscore": "Z-score ESS", "clipped_std": "Clipped-std ESS", "rank": "Rank ESS"}
    methods = ("raw", "zscore", "clipped_std", "rank")
    assert set(methods) == set(NORMALIZATIONS)

    def measure(vectors: list[np.ndarray], alphas: np.ndarray) -> tuple[dict[str, float], dict[str, str]]:
        result = normalization_sensitivity(vectors, alphas, methods=methods, w_max=PAPER_W_MAX)
        values = {f"ess_{m}": float(result.loc[m, "ess"]) for m in methods}
        return values, {labels[m]: fmt(result.loc[m, "ess"], 3) for m in methods}

    columns = [f"ess_{m}" for m in methods]
    return _advantage_sensitivity(ctx, "normalization", columns, [labels[m] for m in methods], measure)


def _advantage_sensitivity(
    ctx: TableContext, key: str, columns: Sequence[str], labels: Sequence[str], measure: _Measure
) -> Table:
    """Table ``key`` (8 or 9): per landscape, ``measure`` of the A⁺ of its configurations of T, or NaN in the frame
    ``columns`` and n/a in the display ``labels`` for a landscape without AWR weights."""
    rows, display, missing = [], [], no_target(ctx)
    for land, phase in sorted_targets(ctx.with_target()):
        if not land.awr:  # the AWR weights' ESS and Top-5: not applicable to a DDPG+BC landscape
            n = len(land.phase_results(phase))
            rows.append({**ident(land, phase), "n_configs": n, **dict.fromkeys(columns, math.nan)})
            display.append({**ident_display(land, phase), **dict.fromkeys(labels, NOT_APPLICABLE)})
            continue
        found = _configuration_advantages(ctx, land, phase, missing)
        if found is None:
            continue
        vectors, alphas = found
        values, texts = measure(vectors, alphas)
        rows.append({**ident(land, phase), "n_configs": len(vectors), **values})
        display.append({**ident_display(land, phase), **texts})
    return make_table(key, rows, display, missing=missing, caption_extra=awr_footnote(ctx.landscapes))


def _configuration_advantages(
    ctx: TableContext, land: LandscapeData, phase: int, missing: list[str]
) -> tuple[list[np.ndarray], np.ndarray] | None:
    """The flattened A⁺ and the α of every configuration of ``phase`` with raw arrays (``None`` when none has any);
    appends to ``missing`` what is not there."""
    results = land.phase_results(phase)
    vectors, alphas = [], []
    for _, row in results.iterrows():
        raw = ctx.raw_arrays(land, phase, row)
        if raw is not None:
            vectors.append(raw.adv_matched.reshape(-1))
            alphas.append(float(row["awr_temperature"]))
    n = len(results)
    if not vectors:
        missing.append(f"{land.name}: no raw arrays (A⁺ per configuration) for phase {phase}")
        return None
    if len(vectors) < n:
        missing.append(f"{land.name}: raw arrays of {n - len(vectors)}/{n} configurations missing (left out)")
    return vectors, np.asarray(alphas)
