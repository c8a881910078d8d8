"""Where a result row's extraction diagnostics come from: the trial's own (the spec's probe) or those
``gcrl-hpo diagnose`` recomputed and stored on the phase, and the :class:`Probe` behind each."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.metrics.diagnostic_names import TRAINING_DIAGNOSTIC_NAMES
from gcrl_hpo.storage.schema import LandscapeRecord, StudyAttr, recomputed_diagnostics

__all__ = ["DIAGNOSTIC_SOURCES", "Probe", "overlay_recomputed", "spec_probe"]

DIAGNOSTIC_SOURCES = ("auto", "trial", "recomputed")


@dataclass(frozen=True)
class Probe:
    """The probe that produced a row's extraction diagnostics.

    Attributes:
        negatives: ``"cross"`` (the other anchors' matched goals of the batch, the paper's B × B cross-goal matrix)
            or ``"random"`` (uniformly random validation states). num_negatives: K.
        num_batches, batch_size: M_b and B of the anchors.
        source: ``"spec"`` (the landscape's ``[diagnostics]``, what the workers used) or ``"recomputed"``
            (``gcrl-hpo diagnose``'s settings).
    """

    negatives: str
    num_negatives: int
    num_batches: int
    batch_size: int
    source: str

    def describe(self) -> str:
        """E.g. ``cross-goal negatives (K = 255: the other anchors' matched goals; 10 batches × 256 anchors)``."""
        anchors = f"{self.num_batches} batches × {self.batch_size} anchors"
        if self.negatives == "cross":
            return f"cross-goal negatives (K = {self.num_negatives}: the other anchors' matched goals; {anchors})"
        return f"random negatives (K = {self.num_negatives} uniformly random validation states; {anchors})"


def spec_probe(spec: Mapping[str, Any] | None) -> Probe:
    """The probe of a stored spec's ``diagnostics`` section, read by the rule of
    :class:`~gcrl_hpo.landscape.spec.DiagnosticsSpec`: ``negative_goals`` when stored; a section without it that
    carries ``negatives`` = K is random negatives; none at all is the default, cross-goal."""
    section = dict((spec or {}).get("diagnostics") or {})
    batch_size = int(section.get("batch_size", 256))
    kind = section.get("negative_goals") or ("random" if section.get("negatives") is not None else "cross")
    k = section.get("negatives")
    k = batch_size - 1 if kind == "cross" else int(255 if k is None else k)
    return Probe(str(kind), int(k), int(section.get("batches", 10)), batch_size, "spec")


def _recomputed_probe(settings: Mapping[str, Any]) -> Probe:
    return Probe(
        negatives=str(settings.get("negatives", "random")),
        num_negatives=int(settings.get("num_negatives", 0)),
        num_batches=int(settings.get("num_batches", 0)),
        batch_size=int(settings.get("batch_size", 0)),
        source="recomputed",
    )


def overlay_recomputed(results: pd.DataFrame, record: LandscapeRecord, source: str) -> tuple[pd.DataFrame, list[str]]:
    """Put the diagnostics recomputed by ``gcrl-hpo diagnose`` (phase attribute ``diagnostics_recomputed``) in the
    ``diagnostics`` column where ``source`` asks for them; add ``diagnostics_source``, ``diagnostics_artifact`` and
    ``probe`` (the :class:`Probe` behind the row's diagnostics).

    A recomputed entry counts only for the trial it was computed from (same trial number). Recomputed values replace
    the trial's of the same name; the trial-time-only ``train_ess`` and ``train_ess_256`` are kept.
    """
    if source not in DIAGNOSTIC_SOURCES:
        raise GcrlHpoError(f"diagnostics source {source!r}: use one of {', '.join(DIAGNOSTIC_SOURCES)}")
    results = results.copy()
    sources, artifacts, diagnostics, probes, notes = [], [], [], [], []
    own_probe = spec_probe(record.spec)
    recomputed, settings = {}, {}
    for phase in record.phases:
        value = phase.user_attrs.get(StudyAttr.RECOMPUTED_DIAGNOSTICS)
        if value and source != "trial":
            recomputed[phase.phase], settings[phase.phase] = recomputed_diagnostics(value), value.get("settings", {})
    used: dict[int, int] = {}
    for _, row in results.iterrows():
        own = row["diagnostics"] or {}
        trial_only = {k: v for k, v in own.items() if k in TRAINING_DIAGNOSTIC_NAMES}
        entry = recomputed.get(int(row["phase"]), {}).get(int(row["config_index"]))
        if entry is not None and int(entry["trial_number"]) == int(row["trial_number"]):
            diagnostics.append({**trial_only, **entry["diagnostics"]})
            sources.append("recomputed")
            artifacts.append(entry.get("artifact"))
            probes.append(_recomputed_probe(settings[int(row["phase"])]))
            used[int(row["phase"])] = used.get(int(row["phase"]), 0) + 1
        else:
            # --diagnostics recomputed and this configuration has none: only the trial-time-only values remain
            diagnostics.append(trial_only if source == "recomputed" else row["diagnostics"])
            sources.append("none" if source == "recomputed" else ("trial" if own else None))
            artifacts.append(None)
            probes.append(own_probe)
    results["diagnostics"] = diagnostics
    results["probe"] = probes
    results["diagnostics_source"] = sources
    results["diagnostics_artifact"] = artifacts
    for phase, count in sorted(used.items()):
        s = settings[phase]
        total = int((results["phase"] == phase).sum())
        notes.append(
            f"phase {phase}: diagnostics of {count}/{total} configurations recomputed by gcrl-hpo diagnose "
            f"({s.get('num_batches')} × {s.get('batch_size')} anchors, K = {s.get('num_negatives')} "
            f"{s.get('negatives')} negatives)"
        )
    return results, notes
