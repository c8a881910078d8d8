"""``gcrl-hpo diagnose``: recompute a stored landscape's extraction diagnostics from its checkpoints.

Workers compute the diagnostics at the end of every trial (:mod:`gcrl_hpo.training.diagnostics`). This recomputes them
afterwards, from the checkpoints in the artifact store, for trials stored without diagnostics or
with other probe settings (batches, batch size, K, the negatives' kind, the probe seed), and draws the state–goal
**score geometry** of each phase's best configuration: the agent's state–goal score (:meth:`Agent.goal_score`) over
the ``n × n`` cross-product of the states and goals of one validation batch (the paper: 256 × 256), against their
distance — the agent's xy distance for mazes, ``‖s − g‖₂`` of the full observation otherwise (the paper's appendix
figures; :mod:`gcrl_hpo.analysis.score_geometry`). A distance-aligned score gives a falling trend. What the command
runs around this (the probe from the stored spec, the figure files) is :mod:`gcrl_hpo.analysis.diagnose_report`; its
settings and summaries are :mod:`~gcrl_hpo.analysis.diagnose_settings`, the trials' configurations and checkpoints
:mod:`~gcrl_hpo.analysis.diagnose_trials`, the batched recomputation and its writes
:mod:`~gcrl_hpo.analysis.diagnose_writer`.

Every trial is recomputed with its own configuration, as its worker trained and diagnosed it: the spec's agent config
with the trial's design point (a tuning study, which has no design, with its params). Trials of one network structure
(:func:`~gcrl_hpo.landscape.axes.structure_key`: widths, batch size, latent size) share one agent, so a width axis
loads every checkpoint with its own shapes; each member's AWR weights are clipped at its own ``w_max`` (a w_max axis),
α is the trial's. The probe is one for all, its goals drawn with the spec's base goal sampling (as every phase job's).

Where the results go (a COMPLETE trial's attributes cannot change in Optuna, so nothing is written into trials):

* per phase study, the user attribute ``diagnostics_recomputed`` (:data:`StudyAttr.RECOMPUTED_DIAGNOSTICS`):
  ``{"settings", "fingerprint", "updated", "configs": {config_index: {"trial_number", "diagnostics",
  "artifact"}}, "skipped": {config_index: why}, "score_geometry": {...}}``;
* per configuration, the raw arrays as a study artifact in the trial-time layout
  (:func:`~gcrl_hpo.analysis.diagnose_settings.recomputed_diagnostics_filename`), and per phase the score-geometry
  arrays (:func:`~gcrl_hpo.analysis.score_geometry.score_geometry_filename`).

The analysis (``gcrl-hpo analyze/report``) reads recomputed diagnostics in place of the trial-time ones wherever they
exist (``--diagnostics auto``, the default). A run that stops part-way keeps what it wrote; running again with the
same settings continues, with other settings starts that phase's set afresh. Configurations whose checkpoints were not
retained (``[checkpoints] keep = "best"`` or ``"none"``) are listed as skipped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.agents.config import VALUE_FREE_AGENTS
from gcrl_hpo.analysis.diagnose_settings import DiagnoseSettings, DiagnoseSummary, PhaseDiagnoseSummary
from gcrl_hpo.analysis.diagnose_trials import TrialConfigurations, load_trial_checkpoints
from gcrl_hpo.analysis.diagnose_writer import PhaseWriter, now
from gcrl_hpo.analysis.score_geometry import (
    ScoreGeometry,
    score_geometry,
    score_geometry_filename,
)
from gcrl_hpo.data.fingerprint import dataset_fingerprint
from gcrl_hpo.data.loading import OfflineData, load_offline_data
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.spec import LandscapeSpec, spec_from_dict
from gcrl_hpo.orchestration.manager import check_fingerprint, pick_best, stored_fingerprint
from gcrl_hpo.storage.artifacts import upload_bytes
from gcrl_hpo.storage.schema import (
    StudyAttr,
    completed_configs,
    read_landscape,
    trial_record,
    write_study_attrs,
)
from gcrl_hpo.training.checkpoint import MemberCheckpoint, stack_checkpoints
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches, maze_xy_dims

__all__ = ["diagnose_landscape"]


def diagnose_landscape(
    storage: Any,
    store: Any,
    landscape: str,
    settings: DiagnoseSettings | None = None,
    phases: Sequence[int] | None = None,
    device: str = "cpu",
    dataset_dir: str | None = None,
    members_per_call: int = 64,
    force: bool = False,
    geometry_only: bool = False,
    data: OfflineData | None = None,
    on_progress: Callable[[int, int, str], None] | None = None,
) -> DiagnoseSummary:
    """Recompute the diagnostics of ``landscape``'s stored checkpoints and its phases' score geometry.

    Args:
        storage, store: the Optuna storage and the artifact store of the landscape.
        settings: the probe (default: the landscape spec's ``[diagnostics]``).
        phases: only these phases (default: every phase in the storage).
        device: where the members are evaluated (``cpu``, ``cuda``).
        dataset_dir: where the dataset lies on this machine (default: the spec's, then the usual lookup).
        members_per_call: members evaluated together (bounds the memory; the probe is shared).
        force: recompute configurations already recomputed with the same settings.
        geometry_only: only draw the score geometry (the diagnostics are left as they are).
        data: the loaded dataset (skips loading).
        on_progress: ``(members done, members total, phase label)``.
    """
    record = read_landscape(storage, landscape)
    spec = _diagnosable_spec(record, landscape)
    settings = settings or DiagnoseSettings.from_spec(spec)
    settings.validate()
    if isinstance(members_per_call, bool) or int(members_per_call) < 1:
        raise GcrlHpoError(f"members_per_call = {members_per_call!r} must be a positive integer")
    available = [p.phase for p in record.phases]
    wanted = list(available) if phases is None else list(dict.fromkeys(int(p) for p in phases))
    absent = [p for p in wanted if p not in available]
    if absent:
        raise GcrlHpoError(f"landscape {landscape!r} has no phase {absent} in the storage (phases: {available})")
    data = data if data is not None else _landscape_data(storage, landscape, spec, dataset_dir)
    base = spec.agent_config()
    configurations = TrialConfigurations(spec, data)
    xy_dims = maze_xy_dims(data.name)
    # One probe for every configuration: its goals follow the spec's base sampling, as every phase job's did.
    probe = DiagnosticBatches.build(
        data.val,
        base.sampling,
        batch_size=settings.batch_size,
        num_batches=settings.num_batches,
        num_negatives=settings.num_negatives,
        seed=settings.seed,
        negatives=settings.negatives,  # type: ignore[arg-type]
        xy_dims=xy_dims,
        device=device,
    )
    settings_dict = settings.to_dict(base.w_max)  # the base w_max: a w_max axis gives each member its own
    summary = DiagnoseSummary(
        landscape, settings_dict, probe.fingerprint, [], {}, agent=spec.agent, dataset=spec.dataset
    )
    studies = {p.phase: optuna.load_study(study_name=p.study_name, storage=storage) for p in record.phases}
    plans = [
        _plan_phase(studies[phase], phase, configurations, settings_dict, probe.fingerprint, force, geometry_only)
        for phase in wanted
    ]
    summary.phases.extend(plan.summary for plan in plans)
    total = sum(len(trial_record(t).seeds) for plan in plans for t in plan.todo)
    run = _Run(
        storage, store, landscape, configurations, probe, settings, xy_dims, device, int(members_per_call), summary
    )
    progress = _Progress(total, on_progress)
    for plan in plans:
        _diagnose_phase(run, plan, progress)
    return summary


def _diagnosable_spec(record: Any, landscape: str) -> LandscapeSpec:
    """The landscape's stored spec, refused where there is nothing to diagnose (no spec, an agent without a value)."""
    if record.spec is None:
        raise GcrlHpoError(f"landscape {landscape!r} carries no spec in its phase studies; nothing to diagnose")
    spec = spec_from_dict(record.spec)
    if spec.agent in VALUE_FREE_AGENTS:
        raise GcrlHpoError(
            f"landscape {landscape!r} is of {spec.agent}, which learns no value: it has no advantage and no goal "
            "score, so there is nothing to diagnose (its tables show the diagnostics as n/a)"
        )
    return spec


def _landscape_data(storage: Any, landscape: str, spec: LandscapeSpec, dataset_dir: str | None) -> OfflineData:
    """The landscape's dataset on this machine, checked against the stored fingerprint where there is one: the probe
    must come from the landscape's own validation data."""
    data = load_offline_data(spec.dataset, dataset_dir or spec.dataset_dir, download=False)
    _, fingerprint = stored_fingerprint(storage, landscape)
    if fingerprint is not None:
        found = dataset_fingerprint(data.train_path, data.val_path)
        check_fingerprint(fingerprint, found, str(data.train_path.parent))
    return data


@dataclass
class _Run:
    """What every phase of one :func:`diagnose_landscape` run shares: where to read and write, the configurations,
    the probe and its settings, the device, the member budget per call, and the summary being filled."""

    storage: Any
    store: Any
    landscape: str
    configurations: TrialConfigurations
    probe: DiagnosticBatches
    settings: DiagnoseSettings
    xy_dims: int | None
    device: str
    members_per_call: int
    summary: DiagnoseSummary


@dataclass
class _PhasePlan:
    """One phase of a run: its study, its ``diagnostics_recomputed`` state as it will be written, the trials to
    recompute (``todo``), every COMPLETE trial (``completed``) and its summary."""

    study: optuna.Study
    state: dict[str, Any]
    todo: list[optuna.trial.FrozenTrial]
    completed: list[optuna.trial.FrozenTrial]
    summary: PhaseDiagnoseSummary


def _plan_phase(
    study: optuna.Study,
    phase: int,
    configurations: TrialConfigurations,
    settings_dict: dict[str, Any],
    fingerprint: str,
    force: bool,
    geometry_only: bool,
) -> _PhasePlan:
    """What to recompute in one phase: with the same settings and probe (and no ``force``) the configurations
    already recomputed are kept; ``geometry_only`` keeps the recomputed set as it is and recomputes nothing."""
    configurations.add_design(study)
    previous = study.user_attrs.get(StudyAttr.RECOMPUTED_DIAGNOSTICS) or {}
    same = previous.get("settings") == settings_dict and previous.get("fingerprint") == fingerprint
    trials = completed_configs(study, strict=False)
    if geometry_only:  # the recomputed set (if any) stays as it is
        state = dict(previous)
        state.setdefault("settings", settings_dict)
        state.setdefault("fingerprint", fingerprint)
        state.setdefault("configs", {})
        state.setdefault("skipped", {})
        todo = []
    else:
        state = dict(previous) if same and not force else {}
        state.update(settings=settings_dict, fingerprint=fingerprint)
        state.setdefault("configs", {})
        state["skipped"] = {}
        todo = [
            trial
            for index, trial in sorted(trials.items())
            if (state["configs"].get(str(index)) or {}).get("trial_number") != trial.number
        ]
    summary = PhaseDiagnoseSummary(phase, reused=len(trials) - len(todo))
    return _PhasePlan(study, state, todo, list(trials.values()), summary)


def _diagnose_phase(run: _Run, plan: _PhasePlan, progress: _Progress) -> None:
    """Recompute the diagnostics of ``plan``'s trials, one network structure after another, and its score geometry;
    write them into the phase study."""
    phase_summary, study, state = plan.summary, plan.study, plan.state
    phase = phase_summary.phase
    start = time.perf_counter()
    best = pick_best(plan.completed).number if plan.completed else None
    loaded: dict[int, list[MemberCheckpoint]] = {}  # the best trial's checkpoints, also for the geometry
    # One writer per network structure (its members share one agent), one structure after another.
    groups: dict[Any, list[tuple[optuna.trial.FrozenTrial, AgentConfig, Agent]]] = {}
    for trial in plan.todo:
        try:
            config, structure, agent = run.configurations.of(study, trial)
        except GcrlHpoError as err:
            _skip(phase_summary, state, trial, str(err))
            progress.add(len(trial_record(trial).seeds), phase)
            continue
        groups.setdefault(structure, []).append((trial, config, agent))
    for group in groups.values():
        agent = group[0][2]
        writer = PhaseWriter(
            run.storage, run.store, study, run.landscape, phase, agent, run.probe, run.device, state, phase_summary
        )
        for trial, config, _ in group:
            checkpoints, why = load_trial_checkpoints(run.store, trial, agent, config)
            if trial.number == best:
                loaded[best] = checkpoints
            if not checkpoints:
                _skip(phase_summary, state, trial, why)
                progress.add(len(trial_record(trial).seeds), phase)
                continue
            if writer.members and writer.members + len(checkpoints) > run.members_per_call:
                progress.add(writer.flush(), phase)
            writer.add(trial, checkpoints, config.w_max)
        progress.add(writer.flush(), phase)
    phase_summary.geometry = _phase_geometry(run, study, phase, plan.completed, loaded)
    if phase_summary.geometry is not None:
        state["score_geometry"] = phase_summary.geometry
    state["updated"] = now()
    write_study_attrs(study, **{StudyAttr.RECOMPUTED_DIAGNOSTICS: state})
    phase_summary.seconds = time.perf_counter() - start


def _skip(phase_summary: PhaseDiagnoseSummary, state: dict[str, Any], trial: optuna.trial.FrozenTrial, why: str):
    index = int(trial_record(trial).config_index)
    phase_summary.skipped[index] = why
    state["skipped"][str(index)] = why


class _Progress:
    def __init__(self, total: int, callback: Callable[[int, int, str], None] | None) -> None:
        self.total, self.done, self.callback = total, 0, callback

    def add(self, members: int, phase: int) -> None:
        self.done += members
        if self.callback and members:
            self.callback(self.done, self.total, f"phase {phase}")


def _phase_geometry(
    run: _Run,
    study: optuna.Study,
    phase: int,
    trials: Sequence[optuna.trial.FrozenTrial],
    loaded: dict[int, list[MemberCheckpoint]],
) -> dict[str, Any] | None:
    """The score geometry of the phase's best configuration whose checkpoints are still stored (or ``None``).

    ``trials``: the phase's COMPLETE trials; ``loaded``: checkpoints already read, by trial number; the scores are
    those of the best configuration's own agent (its structure)."""
    trials = list(trials)
    while trials:
        best = pick_best(trials)
        try:
            config, _, agent = run.configurations.of(study, best)
        except GcrlHpoError:
            trials.remove(best)
            continue
        if best.number in loaded:
            checkpoints = loaded[best.number]
        else:
            checkpoints = load_trial_checkpoints(run.store, best, agent, config)[0]
        if checkpoints:
            break
        trials.remove(best)
    else:
        return None
    stacked = stack_checkpoints(checkpoints, run.device)
    distance, score, kind = score_geometry(agent, stacked.params, run.probe, run.settings.geometry_size, run.xy_dims)
    score[(stacked.diverged_at >= 0).cpu().numpy()] = np.nan
    rec = trial_record(best)
    geometry = ScoreGeometry(best.number, int(rec.config_index), tuple(rec.seeds), distance, score, kind)
    run.summary.geometries[phase] = geometry
    artifact_id, digest = upload_bytes(
        study, run.store, geometry.npz_bytes(), score_geometry_filename(run.landscape, phase), run.storage
    )
    return {
        "trial_number": best.number,
        "config_index": int(rec.config_index),
        "size": int(math.isqrt(distance.shape[0])),
        "distance": kind,
        **{k: (v if math.isfinite(v) else None) for k, v in geometry.correlations().items()},
        "artifact": {"artifact_id": artifact_id, "sha256": digest},
    }
