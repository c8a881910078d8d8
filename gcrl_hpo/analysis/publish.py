"""Put a landscape's headline metrics, a readable note and the report's figures where optuna-dashboard shows them.

Each phase study gets

* its objective named ``success`` (:data:`~gcrl_hpo.storage.schema.OBJECTIVE_NAMES`; optuna-dashboard otherwise
  says "Objective 0");
* the user attribute ``landscape_metrics`` (max and mean of the seed-mean success S̄_t, ρ_0.9, ρ_0.8, configurations
  done), next to Optuna's own contour and importance plots;
* a study note (optuna-dashboard's :func:`optuna_dashboard.save_note`, Markdown): the phase's landscape table (every
  configuration's η, α, any further axis, seed-mean success and R_dist, the best starred ★), ρ_0.9 / ρ_0.8 / max /
  mean success, the lineage (which trial of which phase it continues) and the names of the figures attached to the
  study;
* every PNG figure of the report as an artifact; ``landscape_metrics["figures"]`` records each figure's sha256, so
  re-publishing the same figure uploads nothing and a changed figure is attached anew.

The manager writes the note when a phase completes (``run``, ``submit`` and ``tune`` hand it :func:`write_phase_note`
as their ``on_phase_complete``; it runs after ``best`` and ``status``: the storage is the record, the note a view of
it); ``gcrl-hpo report`` refreshes it with the figures
(:func:`publish_landscape`).
"""

from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.artifacts import get_all_artifact_meta

from gcrl_hpo.analysis.curves import CURVES_PREFIX, curves_figure_name
from gcrl_hpo.metrics.breadth import landscape_breadth
from gcrl_hpo.storage.artifacts import open_artifact_store, sha256_hex, upload_bytes
from gcrl_hpo.storage.schema import (
    PARAM_NAMES,
    PhaseRecord,
    StudyAttr,
    completed_configs,
    name_objective,
    study_name,
    trial_record,
)
from gcrl_hpo.storage.urls import StorageError, resolve_artifact_uri

__all__ = [
    "attach_figures",
    "phase_curves_png",
    "phase_metrics",
    "phase_note",
    "PhasePublisher",
    "publish_landscape",
    "write_phase_note",
]


def phase_metrics(study: optuna.Study) -> dict[str, Any] | None:
    """The headline metrics of one phase study, or ``None`` if no configuration is complete yet."""
    values = [float(trial.value) for trial in completed_configs(study, strict=False).values()]
    if not values:
        return None
    breadth = landscape_breadth(values)
    return {
        "max_success": breadth.max_success,
        "mean_success": breadth.mean_success,
        "rho_0.9": breadth.rho[0.9],
        "rho_0.8": breadth.rho[0.8],
        "configs_done": breadth.n_configs,
    }


def _cell(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _param(value: Any) -> str:
    """An extra axis's value in the note's table: an integer as is, a float with three significant digits."""
    if value is None:
        return "–"
    return str(value) if isinstance(value, int) else f"{float(value):.3g}"


def phase_note(study: optuna.Study, figures: list[str] | None = None) -> str:
    """The Markdown note of one phase study (see the module docstring).

    ``figures``: the figure file names to list (default: the PNG/PDF artifacts attached to the study).
    """
    record = PhaseRecord.from_study(study.study_name, study.user_attrs)
    spec = record.spec or {}
    trials = [trial_record(t) for t in completed_configs(study, strict=False).values()]
    lines = [*_note_heading(record, spec, len(trials)), *_note_metrics(study)]
    if trials:
        lines += _note_trial_table(study, record, spec, trials)
    if figures is None:
        metas = get_all_artifact_meta(study)
        figures = sorted({m.filename for m in metas if m.filename.endswith((".png", ".pdf"))})
    if figures:
        lines.append("Figures attached to this study (Artifacts): " + ", ".join(f"`{name}`" for name in figures) + ".")
    else:
        lines.append(f"No figures attached yet: `gcrl-hpo report {record.landscape} --out DIR` draws and attaches.")
    return "\n".join(lines) + "\n"


def _note_heading(record: PhaseRecord, spec: dict[str, Any], done: int) -> list[str]:
    """The note's title, the phase's progress line and its lineage."""
    design_size = len(record.design or []) or done
    phases = f" of {record.num_phases}" if record.num_phases else ""
    lines = [f"## {record.landscape}: phase {record.phase}{phases}", ""]
    lines.append(
        f"{str(spec.get('agent', '?')).upper()} on {spec.get('dataset', '?')}; steps {record.start_step} → "
        f"{record.end_step}; {done}/{design_size} configurations complete"
        + (" (phase complete)." if record.complete else " (phase running).")
    )
    lines.append("")
    if record.lineage is None:
        lines.append("Lineage: every configuration trains from scratch (the first phase).")
    else:
        lineage = record.lineage
        lines.append(
            f"Lineage: every configuration continues, seed by seed, trial {lineage.trial_number} (configuration "
            f"{lineage.config_index}) of phase {lineage.from_phase}, the best of that phase."
        )
    lines.append("")
    return lines


def _note_metrics(study: optuna.Study) -> list[str]:
    """Breadth and success of the phase so far (nothing before any configuration is done)."""
    metrics = phase_metrics(study)
    if metrics is None:
        return []
    return [
        f"ρ0.9 = {_cell(metrics['rho_0.9'], 3)}, ρ0.8 = {_cell(metrics['rho_0.8'], 3)}, max success = "
        f"{_cell(metrics['max_success'], 3)}, mean success = {_cell(metrics['mean_success'], 3)} (over the "
        f"{metrics['configs_done']} configurations' seed-mean success).",
        "",
    ]


def _note_trial_table(study: optuna.Study, record: PhaseRecord, spec: dict[str, Any], trials: list) -> list[str]:
    """One row per complete configuration (η, α, any other axis, success, R_dist, trial), the best starred."""
    best = record.best.config_index if record.best is not None else None
    extra = [name for name in (spec.get("search_space") or {}) if name not in PARAM_NAMES]
    head = "".join(f" {name} |" for name in extra)
    lines = [
        f"| config | η | α |{head} success | R_dist | trial | |",
        "|---:|---:|---:|" + "---:|" * len(extra) + "---:|---:|---:|:---|",
    ]
    params = {t.number: t.params for t in completed_configs(study, strict=False).values()}
    for trial in sorted(trials, key=lambda t: t.config_index or 0):
        star = "★ best" if trial.config_index == best else ""
        cells = "".join(f" {_param(params.get(trial.number, {}).get(name))} |" for name in extra)
        lines.append(
            f"| {trial.config_index} | {trial.learning_rate:.2e} | {trial.awr_temperature:.2f} |{cells} "
            f"{_cell(trial.value)} | {_cell(trial.mean_r_dist)} | {trial.number} | {star} |"
        )
    lines.append("")
    return lines


def write_phase_note(study: optuna.Study, figures: list[str] | None = None) -> bool:
    """Name the objective and (re)write the study's optuna-dashboard note; ``False`` (with a warning) when the
    dashboard package is missing or the note cannot be written. The storage's attributes are the record and are
    written first by the callers, so a failure here never loses or blocks anything."""
    try:
        from optuna_dashboard import save_note
    except ImportError as err:
        warnings.warn(f"no optuna-dashboard note for {study.study_name}: {err}", stacklevel=2)
        return False
    try:
        name_objective(study)
        save_note(study, phase_note(study, figures))
    except Exception as err:  # noqa: BLE001 - a view of the storage, never a reason to stop the manager
        warnings.warn(f"no optuna-dashboard note for {study.study_name}: {err}", stacklevel=2)
        return False
    return True


def attach_figures(study: optuna.Study, store: Any, storage: Any, figures: dict[str, bytes]) -> None:
    """Attach ``figures`` (file name → PNG bytes) to ``study`` and record their sha256 in ``landscape_metrics``
    (refreshed too); a figure already attached with the same bytes is not uploaded again."""
    metrics = phase_metrics(study) or {}
    published = dict((study.user_attrs.get(StudyAttr.LANDSCAPE_METRICS) or {}).get("figures", {}))
    attached = {meta.filename for meta in get_all_artifact_meta(study, storage=storage)}
    for name, data in figures.items():
        digest = sha256_hex(data)
        if name in attached and published.get(name) == digest:
            continue
        upload_bytes(study, store, data, name, storage)
        published[name] = digest
    study.set_user_attr(StudyAttr.LANDSCAPE_METRICS, {**metrics, "figures": published})


def phase_curves_png(storage: Any, store: Any, landscape: str, phase: int) -> bytes | None:
    """The PNG of ``phase``'s learning curves (:func:`~gcrl_hpo.analysis.curves.curves_figure`), ``None`` when no
    trial of it has curves."""
    from gcrl_hpo.analysis.curves import curves_figure, load_phase_curves
    from gcrl_hpo.analysis.loading import load_landscape

    figure = curves_figure(load_phase_curves(load_landscape(storage, landscape), phase, store))
    if figure is None:
        return None
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


@dataclass(frozen=True)
class PhasePublisher:
    """The ``on_phase_complete`` of ``run``, ``submit`` and ``tune``: attach the completed phase's learning-curves
    figure to its study (read from the artifact store ``artifact_uri``), then write its note
    (:func:`write_phase_note`). A failure only warns: the storage's records are written before, and a view of them
    never stops the manager. Plain data, so a SLURM manager job can carry it."""

    artifact_uri: str | None = None

    def __post_init__(self) -> None:
        # Resolved where the command runs: a SLURM manager job may start in another folder than the default store's.
        try:
            object.__setattr__(self, "artifact_uri", resolve_artifact_uri(self.artifact_uri))
        except StorageError:
            pass  # the command refuses the URI itself, with its own message

    def __call__(self, study: optuna.Study) -> None:
        record = PhaseRecord.from_study(study.study_name, study.user_attrs)
        storage = study._storage  # the manager's storage (Optuna has no public accessor)
        try:
            store = open_artifact_store(self.artifact_uri)
            png = phase_curves_png(storage, store, record.landscape, record.phase)
            if png is not None:
                attach_figures(study, store, storage, {curves_figure_name(record.landscape, record.phase): png})
        except Exception as err:  # noqa: BLE001 - a view of the storage, never a reason to stop the manager
            warnings.warn(f"no learning-curves figure for {study.study_name}: {err}", stacklevel=2)
        write_phase_note(study)


def publish_landscape(storage: Any, store: Any, landscape: str, figures: list[Path]) -> list[str]:
    """Write ``landscape_metrics`` and the note into every phase study of ``landscape`` and attach ``figures`` (PNG
    paths).

    Returns the names of the studies updated.
    """
    updated = []
    phase = 1
    while True:
        try:
            study = optuna.load_study(study_name=study_name(landscape, phase), storage=storage)
        except KeyError:
            break
        # Every figure of the report, but of the per-phase learning curves only this phase's.
        mine = [
            f for f in figures if not f.name.startswith(CURVES_PREFIX) or f.name == curves_figure_name(landscape, phase)
        ]
        attach_figures(study, store, storage, {figure.name: figure.read_bytes() for figure in mine})
        write_phase_note(study)
        updated.append(study.study_name)
        phase += 1
    return updated
