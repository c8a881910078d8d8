"""What ``gcrl-hpo diagnose`` runs: the probe settings of one landscape, the recomputation, the score-geometry figure.

A :class:`DiagnoseRequest` holds what the command was asked; :func:`diagnose_settings` resolves its probe against the
landscape's stored spec (:meth:`DiagnoseSettings.from_spec`), :func:`run_diagnose` recomputes the diagnostics
(:func:`~gcrl_hpo.analysis.diagnose.diagnose_landscape`, which writes them into the phase studies), and
:func:`draw_score_geometry` draws the phases' score geometry
(:func:`~gcrl_hpo.analysis.score_geometry.score_geometry_plot`) as PNG and PDF and attaches the PNG to the phase
studies. Nothing here prints.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcrl_hpo.analysis.diagnose import diagnose_landscape
from gcrl_hpo.analysis.diagnose_settings import DiagnoseSettings, DiagnoseSummary
from gcrl_hpo.analysis.publish import publish_landscape
from gcrl_hpo.analysis.score_geometry import score_geometry_plot
from gcrl_hpo.orchestration.manager import load_landscape_spec

__all__ = [
    "DiagnoseRequest",
    "ScoreGeometryFiles",
    "default_diagnose_folder",
    "diagnose_settings",
    "draw_score_geometry",
    "run_diagnose",
]


@dataclass(frozen=True)
class DiagnoseRequest:
    """One ``gcrl-hpo diagnose`` run of ``landscape``.

    The probe: ``num_batches``, ``batch_size`` and ``num_negatives`` override the spec's ``[diagnostics]`` (``None``:
    the spec's); ``negatives`` (``"cross"`` or ``"random"``), ``seed`` and ``geometry_size`` are
    :class:`DiagnoseSettings`'. The rest are :func:`diagnose_landscape`'s arguments (``phases``: ``None`` or empty for
    every phase)."""

    landscape: str
    phases: Sequence[int] | None = None
    num_batches: int | None = None
    batch_size: int | None = None
    num_negatives: int | None = None
    negatives: str = "cross"
    seed: int = 0
    geometry_size: int = 256
    device: str = "cpu"
    dataset_dir: str | None = None
    members_per_call: int = 64
    force: bool = False
    geometry_only: bool = False


def diagnose_settings(storage: Any, request: DiagnoseRequest) -> DiagnoseSettings:
    """The probe of ``request``: its landscape's stored ``[diagnostics]`` with the request's overrides (a missing
    landscape or an invalid setting: a :class:`~gcrl_hpo.errors.GcrlHpoError`)."""
    return DiagnoseSettings.from_spec(
        load_landscape_spec(storage, request.landscape),
        num_batches=request.num_batches,
        batch_size=request.batch_size,
        num_negatives=request.num_negatives,
        negatives=request.negatives,
        seed=request.seed,
        geometry_size=request.geometry_size,
    )


def run_diagnose(
    storage: Any,
    store: Any,
    request: DiagnoseRequest,
    settings: DiagnoseSettings,
    on_progress: Callable[[int, int, str], None] | None = None,
) -> DiagnoseSummary:
    """Recompute ``request``'s diagnostics with probe ``settings`` (:func:`diagnose_settings`) and write them into
    the phase studies; ``on_progress``: ``(members done, members total, phase label)``."""
    return diagnose_landscape(
        storage,
        store,
        request.landscape,
        settings,
        phases=request.phases or None,
        device=request.device,
        dataset_dir=request.dataset_dir,
        members_per_call=request.members_per_call,
        force=request.force,
        geometry_only=request.geometry_only,
        on_progress=on_progress,
    )


def default_diagnose_folder(landscape: str) -> Path:
    """Where the score-geometry figure goes by default: ``reports/<landscape>/diagnose``."""
    return Path("reports") / landscape / "diagnose"


@dataclass(frozen=True)
class ScoreGeometryFiles:
    """The score-geometry figure as written: ``png`` (also attached to the phase studies) and ``pdf``."""

    png: Path
    pdf: Path


def draw_score_geometry(storage: Any, store: Any, summary: DiagnoseSummary, folder: Path) -> ScoreGeometryFiles | None:
    """Draw ``summary``'s score geometries, one panel per phase, into ``folder`` (created) as
    ``score_geometry_<landscape>.png`` and ``.pdf``, and attach the PNG to the landscape's phase studies.

    ``None`` when there is nothing to draw: no score geometry, or none with finite scores (the folder is created all
    the same when there are geometries)."""
    if not summary.geometries:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    landscape = summary.landscape
    result = score_geometry_plot(landscape, summary.agent, summary.dataset, summary.geometries)
    if result.figure is None:
        return None
    files = ScoreGeometryFiles(
        png=folder / f"score_geometry_{landscape}.png", pdf=folder / f"score_geometry_{landscape}.pdf"
    )
    for path in (files.png, files.pdf):
        result.figure.savefig(path, dpi=150)
    publish_landscape(storage, store, landscape, [files.png])
    return files
