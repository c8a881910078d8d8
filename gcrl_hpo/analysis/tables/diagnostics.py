"""Tables 2 and 3, read from the stored per-seed scalar diagnostics.

* :func:`compact_diagnostics_table` (table 2, ``compact_diagnostics``): FR-AUC, Gap, MRR, ESS, Top-5, Sat and max
  success at the best-success configuration of T, with the probe's negatives each was ranked against;
* :func:`phase_ess_table` (table 3, ``phase_ess``): per phase ESS mean ± std over configurations × seeds and its
  Pearson r with R̃_t, from the best ESS source a phase holds (training-time on B = 256, the full training minibatch,
  or the validation probe), with the batch each was computed on.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcrl_hpo.analysis.diagnostic_sources import Probe
from gcrl_hpo.analysis.loading import LandscapeData, best_config, diagnostic_matrix, per_seed_matrix
from gcrl_hpo.analysis.tables.core import (
    DIAGNOSTIC_LABELS,
    LEVELS_FOOTNOTE,
    NOT_APPLICABLE,
    Table,
    TableContext,
    make_table,
    no_target,
    partial_note,
)
from gcrl_hpo.analysis.tables.formatting import (
    awr_footnote,
    awr_only,
    fmt,
    fmt_p,
    fmt_pm,
    ident,
    ident_display,
    join_text,
    sorted_landscapes,
    sorted_targets,
)
from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES, LEVEL_DIAGNOSTIC_NAMES, TRAIN_ESS, TRAIN_ESS_256
from gcrl_hpo.metrics.goal_discrimination import random_mrr
from gcrl_hpo.metrics.robustness import phase_resolved_correlation
from gcrl_hpo.storage.schema import TrialAttr

__all__ = ["compact_diagnostics_table", "phase_ess_table"]


# -- 2 -----------------------------------------------------------------------------------------------------------------


def compact_diagnostics_table(ctx: TableContext) -> Table:
    """Table 2: the seed means of the best configuration's diagnostics, one row per landscape."""
    rows, display, missing, inputs = [], [], no_target(ctx), []
    probes: list[Probe] = []
    # HIQL's two levels get columns of their own where one of the landscapes is HIQL's (n/a for the others).
    levels = LEVEL_DIAGNOSTIC_NAMES if any(land.hierarchical for land, _ in ctx.with_target()) else ()
    for land, phase in sorted_targets(ctx.with_target()):
        best = best_config(land, phase, land.phase_results(phase))
        if best is None:  # no finite result (target_phase rules this out)
            continue
        values, absent = _seed_means(land, best["diagnostics"] or {}, levels)
        if absent:
            missing.append(
                f"{land.name}: diagnostics {', '.join(absent)} of trial {int(best['trial_number'])} (config "
                f"{int(best['config_index'])}, phase {phase}) are not stored (trial attribute "
                f"{TrialAttr.DIAGNOSTICS!r})"
            )
        probe = best["probe"]
        probes.append(probe)
        inputs.append(_probe_input(land, probe))
        rows.append(
            {
                **ident(land, phase),
                "best_config": int(best["config_index"]),
                **values,
                "max_success": float(best["value"]),
                "negatives": probe.negatives,
                "num_negatives": probe.num_negatives,
                "probe_source": probe.source,
            }
        )
        display.append(_display_row(land, phase, values, best["value"], probe, levels))
    extra = _negatives_caption(display, probes)
    extra = join_text(extra, awr_footnote(land for land, _ in ctx.with_target()))
    if levels:
        extra = join_text(extra, LEVELS_FOOTNOTE)
    return make_table("compact_diagnostics", rows, display, missing=missing, inputs=inputs, caption_extra=extra)


def _seed_means(land, diag: dict, levels: tuple[str, ...]) -> tuple[dict[str, float], list[str]]:
    """Each diagnostic's mean over the finite seeds (NaN where it does not apply to the landscape), and the names
    that apply but have no finite value stored."""
    values, absent = {}, []
    for name in DIAGNOSTIC_NAMES + levels:
        if awr_only(name, land) or (name in LEVEL_DIAGNOSTIC_NAMES and not land.hierarchical):
            values[name] = math.nan
            continue
        finite = [v for v in (diag.get(name) or ()) if math.isfinite(v)]
        values[name] = float(np.mean(finite)) if finite else math.nan
        if not finite:
            absent.append(name)
    return values, absent


def _display_row(land, phase: int, values: dict[str, float], success: float, probe: Probe, levels) -> dict[str, str]:
    """One landscape's row as shown: n/a where a diagnostic does not apply."""
    return {
        **ident_display(land, phase),
        **{DIAGNOSTIC_LABELS[n]: NOT_APPLICABLE if awr_only(n, land) else fmt(values[n], 3) for n in DIAGNOSTIC_NAMES},
        **{DIAGNOSTIC_LABELS[n]: fmt(values[n], 3) if land.hierarchical else NOT_APPLICABLE for n in levels},
        "Max success": fmt(success),
        "Negatives": f"{probe.negatives} (K = {probe.num_negatives})",
    }


def _negatives_caption(display: list[dict[str, str]], probes: list[Probe]) -> str:
    """What FR-AUC, Gap and MRR ranked against, and random MRR; one probe for all drops the Negatives column."""
    described = [probe.describe() for probe in probes]
    if len(set(described)) == 1:
        for shown in display:
            del shown["Negatives"]
        extra = f"FR-AUC, Gap and MRR rank each matched goal against {described[0]}."
    elif described:
        extra = "FR-AUC, Gap and MRR rank each matched goal against the negatives named in the column Negatives."
    else:
        extra = ""
    return join_text(extra, _random_mrr_text(sorted({probe.num_negatives for probe in probes})))


def _random_mrr_text(negatives: list[int]) -> str:
    """The MRR of a random score for each negative count K of the probes (K + 1 candidates), the caption's scale."""
    parts = [f"over {k + 1} candidates (K = {k}) ≈ {random_mrr(k):.3f}" for k in negatives]
    return f"Random MRR {' and '.join(parts)}." if parts else ""


def _probe_input(land: LandscapeData, probe: Probe) -> str:
    """Table 2's input line of ``land``: which probe (negatives, K) its diagnostics come from."""
    where = "recomputed by gcrl-hpo diagnose" if probe.source == "recomputed" else "the landscape's probe"
    line = f"{land.name}: {probe.describe()}, {where}"
    if probe.negatives == "random" and probe.source == "spec":
        line += (
            " (as stored with the landscape; landscapes created before the paper's cross-goal negatives became "
            f"the default read as random: `gcrl-hpo diagnose {land.name}` recomputes them with cross-goal ones)"
        )
    return line


# -- 3 -----------------------------------------------------------------------------------------------------------------


#: Table 3's sources of ESS_t(λ, k), in order of preference: (diagnostic, frame label, display marker).
_PHASE_ESS_SOURCES: tuple[tuple[str, str, str], ...] = (
    (TRAIN_ESS_256, "training-256", ""),
    (TRAIN_ESS, "training-full", " ‡"),
    ("ess", "probe", " †"),
)
#: Table 3's frame columns (the frame of a suite without ESS has them too).
_PHASE_ESS_COLUMNS: tuple[str, ...] = (
    "environment",
    "algorithm",
    "landscape",
    "phase",
    "ess_mean",
    "ess_std",
    "r",
    "p",
    "n",
    "source",
    "batch",
)


def _per_configuration_batch(land: LandscapeData, source: str) -> bool:
    """Whether table 3's ESS of ``source`` was computed on each configuration's own B: a training-time ESS of a
    landscape that sweeps ``batch_size``."""
    return source.startswith("training") and "batch_size" in land.axis_names


def _ess_batch(land: LandscapeData, source: str) -> int | None:
    """The B that table 3's ESS of ``source`` was computed on (``None`` where it is each configuration's own, or
    where the stored agent config names none)."""
    if _per_configuration_batch(land, source):
        return None
    if source == "training-256":
        return min(256, land.train_batch_size) if land.train_batch_size else 256
    if source == "training-full":
        return land.train_batch_size
    return land.probe.batch_size


def phase_ess_table(ctx: TableContext) -> Table:
    """Table 3: one frame row per landscape and phase with results; one display row per landscape (phases as
    columns)."""
    rows, missing, partial, inputs = [], [], [], []
    wide: dict[str, dict[str, Any]] = {}
    for land in sorted_landscapes(ctx.landscapes):
        entry = wide.setdefault(land.name, {"Environment": land.environment, "Algorithm": land.algorithm})
        entry["Landscape"] = land.name
        used: dict[str, list[int]] = {}
        for phase in land.phases_with_results():
            row = _phase_ess_row(land, phase, entry, used, missing, partial)
            if row is not None:
                rows.append(row)
        inputs.extend(_ess_input(land, source, phases) for source, phases in used.items())
    display = [entry for entry in wide.values() if len(entry) > 3]
    return make_table(
        "phase_ess",
        rows,
        display,
        missing=missing,
        notes=_phase_ess_notes(rows, partial),
        columns=list(_PHASE_ESS_COLUMNS),
        inputs=inputs,
        caption_extra=awr_footnote(ctx.landscapes),
    )


def _phase_ess_row(
    land: LandscapeData,
    phase: int,
    entry: dict[str, Any],
    used: dict[str, list[int]],
    missing: list[str],
    partial: list[str],
) -> dict[str, Any] | None:
    """Table 3's frame row of ``phase`` of ``land`` (``None`` where the phase holds no ESS); fills the phase's columns
    of the display ``entry``, records the ESS source in ``used`` and appends to ``missing`` and ``partial``."""
    results = land.phase_results(phase)
    if not land.awr:  # ESS of AWR weights: not applicable to a DDPG+BC landscape
        nan = math.nan
        for column in ("ESS", "r", "p"):
            entry[f"P{phase} {column}"] = NOT_APPLICABLE
        return {
            **ident(land, phase),
            **{"ess_mean": nan, "ess_std": nan, "r": nan, "p": nan, "n": 0},
            **{"source": NOT_APPLICABLE, "batch": None},
        }
    # The paper's table reads the training-time advantages (the actor minibatch of the phase's last step) on
    # B = 256; landscapes stored before the 256-sample subset fall back to the full minibatch, and those
    # before training-time advantages to the validation probe's ESS.
    chosen = next((c for c in _PHASE_ESS_SOURCES if diagnostic_matrix(results, c[0])[1].any()), None)
    if chosen is None:
        missing.append(f"{land.name} phase {phase}: no configuration has the per-seed diagnostic 'ess'")
        return None
    name, source, marker = chosen
    ess, has = diagnostic_matrix(results, name)
    used.setdefault(source, []).append(phase)
    unevaluated = int(np.sum(~np.isfinite(ess[has])))
    if unevaluated:
        partial.append(
            f"{land.name} phase {phase}: {unevaluated} (configuration, seed) cells without ESS (not evaluated) left out"
        )
    if not has.all():
        missing.append(
            f"{land.name} phase {phase}: '{name}' missing for {int((~has).sum())}/{len(has)} configurations (left out)"
        )
    r_dist = per_seed_matrix(results["r_dist"], f"{land.name} phase {phase} r_dist")
    corr = phase_resolved_correlation(ess[has], r_dist[has])
    partial.extend(partial_note(land, phase, len(results)))
    entry[f"P{phase} ESS"] = fmt_pm(corr.mean, corr.std) + marker
    entry[f"P{phase} r"] = fmt(corr.r)
    entry[f"P{phase} p"] = fmt_p(corr.p)
    return {
        **ident(land, phase),
        "ess_mean": corr.mean,
        "ess_std": corr.std,
        "r": corr.r,
        "p": corr.p,
        "n": corr.n,
        "source": source,
        "batch": _ess_batch(land, source),
    }


def _ess_input(land: LandscapeData, source: str, phases: list[int]) -> str:
    """Table 3's input line of ``land``: the batch its ESS of ``source`` (in ``phases``) was computed on."""
    batch = _ess_batch(land, source)
    at = f"phase{'s' if len(phases) > 1 else ''} {', '.join(map(str, phases))}"
    if _per_configuration_batch(land, source):
        return (
            f"{land.name} ({at}): ESS on each configuration's own last training minibatch (its batch_size "
            "axis value B"
            + (", capped at its first 256 samples)" if source == "training-256" else ", read as stored ‡)")
        )
    if source == "training-256" and land.train_batch_size and land.train_batch_size <= 256:
        return (
            f"{land.name} ({at}): ESS on B = {batch}, the whole last training minibatch (the paper's B = 256 "
            "is a fixed subset of the first 256 samples of a larger one)"
        )
    if source == "training-256":
        return (
            f"{land.name} ({at}): ESS on B = {batch}, a fixed subset of the first 256 samples of the last "
            f"training minibatch (of {land.train_batch_size or '?'})"
        )
    if source == "training-full":
        return (
            f"{land.name} ({at}): ESS on the full last training minibatch, B = {batch or '?'} ‡ (stored before "
            "the 256-sample ESS was recorded; read as stored)"
        )
    return (
        f"{land.name} ({at}): ESS of the validation probe's matched-goal advantages, B = {batch} per "
        "batch † (no training-time ESS stored)"
    )


def _phase_ess_notes(rows: list[dict[str, Any]], partial: list[str]) -> list[str]:
    """Table 3's notes: the std's ddof, the ``partial`` lines, and what the markers ‡ and † mean where shown."""
    computed = any(row["source"] != NOT_APPLICABLE for row in rows)
    notes = (["std over (configuration, seed) pairs with ddof = 0"] if computed else []) + partial
    if any(row["source"] == "training-full" for row in rows):
        notes.append("‡ ESS on the full training minibatch (no 256-sample ESS stored)")
    if any(row["source"] == "probe" for row in rows):
        notes.append("† ESS of the validation probe's matched-goal advantages (no training-time ESS stored)")
    return notes
