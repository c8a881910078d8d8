"""The phase manager: creates phase studies, enqueues the design, completes phases and chains them.

Everything it decides is written to the storage first, so re-running it on any machine resumes where the storage says
the work stands (DESIGN.md "Phases"):

1. Phase i's study ``<landscape>/phase-<i>`` is created with its user attributes (spec, resolved agent config,
   design, phase boundaries, lineage) and one WAITING trial per design point (params and config index set), unless it
   already holds them; points already queued, running or complete are never queued again.
2. Workers (local or remote) claim and complete the trials; the manager returns stale trials to the queue.
3. When every configuration has a COMPLETE trial, the best one is chosen — highest mean success, ties broken by mean
   R_dist, then by the lowest config index — and recorded as the phase's ``best``; phase i+1's lineage points at its
   per-seed checkpoints.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from typing import Any

import optuna
from optuna.samplers import QMCSampler
from optuna.trial import FrozenTrial, TrialState

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.design import DesignPoint, landscape_design
from gcrl_hpo.landscape.execution import identity_differences
from gcrl_hpo.landscape.numerics import check_numerics
from gcrl_hpo.landscape.provenance import provenance
from gcrl_hpo.landscape.spec import LandscapeSpec, spec_from_dict
from gcrl_hpo.storage.locks import landscape_lock
from gcrl_hpo.storage.schema import (
    STATUS_COMPLETE,
    STATUS_RUNNING,
    BestTrial,
    StudyAttr,
    TrialAttr,
    completed_configs,
    enqueue_config,
    name_objective,
    pick_best,
    study_name,
    write_study_attrs,
)

#: Called with a phase study once its best and status are recorded, e.g. the dashboard note of
#: :func:`gcrl_hpo.analysis.publish.write_phase_note` (the CLI hands it down); it must not raise.
PhaseCompleted = Callable[[optuna.Study], object]


class LandscapeConflictError(GcrlHpoError):
    """The storage holds a landscape of this name with a different spec."""


class DatasetMismatchError(GcrlHpoError):
    """The dataset files this machine loaded are not the ones the landscape was created with."""


def phase_steps(spec: LandscapeSpec, storage: Any) -> list[int]:
    """The phases' end steps: the spec's, or those its calibration stored."""
    if spec.phases.steps:
        return list(spec.phases.steps)
    from gcrl_hpo.orchestration.calibration import stored_phase_steps

    steps = stored_phase_steps(storage, spec.name)
    if steps is None:
        raise GcrlHpoError(
            f"landscape {spec.name!r} asks for calibrated phases and has not been calibrated yet: run "
            "`gcrl-hpo calibrate SPEC` (or `gcrl-hpo run SPEC`, which calibrates first), or give [phases] steps"
        )
    return steps


def phase_size(spec: LandscapeSpec, phase: int) -> int:
    """How many configurations phase ``phase`` trains: the design's size, or a tuning study's budget for it."""
    return spec.tuning.phase_size(phase) if spec.tuning is not None else spec.design.size


def check_same_landscape(stored: dict[str, Any], spec: LandscapeSpec) -> None:
    """Refuse ``spec`` when its identity differs from the stored spec's, naming every differing field with both
    values (execution fields, :data:`~gcrl_hpo.landscape.execution.EXECUTION_FIELDS`, never count), or when this code
    computes its trials differently from the code that stored it (:func:`~gcrl_hpo.landscape.numerics.check_numerics`;
    ``stored`` is the raw stored dict, whose ``numerics`` says which code wrote it)."""
    check_numerics(stored, spec)
    differences = identity_differences(stored, spec)
    if differences:
        listed = "; ".join(f"{key}: stored {_show(old)}, given {_show(new)}" for key, old, new in differences)
        raise LandscapeConflictError(
            f"the storage already holds a landscape named {spec.name!r} whose identity differs from this spec in "
            f"{len(differences)} field(s): {listed}. Fix: run it with the spec it was created with (only dataset_dir, "
            "device and [worker] settings may differ per machine), or choose another name"
        )


def _show(value: Any) -> str:
    return "(absent)" if value is None else json.dumps(value)


def check_fingerprint(stored: dict[str, Any] | None, found: dict[str, Any], where: str) -> None:
    """Refuse data whose fingerprint differs from the landscape's (``stored`` ``None``: an old landscape, accepted)."""
    if stored is None:
        return
    for split in ("train", "val"):
        old, new = stored.get(split, {}), found.get(split, {})
        if stored.get("algorithm") != found.get("algorithm") or old.get("sha256") != new.get("sha256"):
            raise DatasetMismatchError(
                f"the dataset file {where}/{new.get('file')} is not the data this landscape was created with: its "
                f"fingerprint is {new.get('sha256')} ({found.get('algorithm')}), the landscape's {split} split has "
                f"{old.get('sha256')} ({stored.get('algorithm')}, file {old.get('file')}). Training on it would mix "
                "results of different data in one landscape. Fix: point --dataset-dir at a copy of the landscape's "
                "files (copy them from the machine that created it), or start a new landscape under another name"
            )


def stored_fingerprint(storage: Any, landscape: str) -> tuple[bool, dict[str, Any] | None]:
    """``(exists, fingerprint)`` of the landscape's phase 1 (``(True, None)``: a landscape stored without one)."""
    try:
        study = optuna.load_study(study_name=study_name(landscape, 1), storage=storage)
    except KeyError:
        return False, None
    attrs = study.user_attrs
    if StudyAttr.SPEC not in attrs:
        return False, None
    return True, attrs.get(StudyAttr.DATASET_FINGERPRINT)


def ensure_phase_study(
    storage: Any,
    spec: LandscapeSpec,
    phase: int,
    design: list[DesignPoint],
    lineage: dict[str, Any] | None,
    fingerprint: dict[str, Any] | None = None,
) -> optuna.Study:
    """Create (or find) phase ``phase``'s study with its attributes and the design enqueued; idempotent.

    ``fingerprint`` (:func:`gcrl_hpo.data.fingerprint.dataset_fingerprint`) is written on a new study."""
    steps = phase_steps(spec, storage)
    with warnings.catch_warnings():
        # Attached for the record only (DESIGN.md): the design is enqueued, the sampler never samples.
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = QMCSampler(qmc_type="sobol", scramble=True, seed=spec.design.sobol_seed)
    try:
        study = optuna.load_study(study_name=spec.study_name(phase), storage=storage, sampler=sampler)
    except KeyError:
        study = optuna.create_study(
            study_name=spec.study_name(phase),
            storage=storage,
            direction="maximize",
            sampler=sampler,
            load_if_exists=True,
        )
    attrs = study.user_attrs
    if StudyAttr.SPEC in attrs:
        check_same_landscape(attrs[StudyAttr.SPEC], spec)
    else:
        write_phase_attrs(study, spec, phase, steps, design, lineage, fingerprint)
    _enqueue_missing(study, spec, design)
    return study


def write_phase_attrs(
    study: optuna.Study,
    spec: LandscapeSpec,
    phase: int,
    steps: list[int],
    design: list[DesignPoint],
    lineage: dict[str, Any] | None,
    fingerprint: dict[str, Any] | None = None,
) -> None:
    """A new phase study's attributes (status running), the spec last: its presence marks a fully initialised study."""
    if fingerprint is not None:
        write_study_attrs(study, dataset_fingerprint=fingerprint)
    write_study_attrs(
        study,
        landscape=spec.name,
        phase=phase,
        num_phases=spec.num_phases,
        agent_config=spec.agent_config().to_dict(),
        design=[point.to_dict() for point in design],
        phase_steps=steps,
        start_step=steps[phase - 2] if phase > 1 else 0,
        end_step=steps[phase - 1],
        lineage=lineage,
        status=STATUS_RUNNING,
        provenance=provenance(str(spec.device)),
    )
    name_objective(study)
    write_study_attrs(study, spec=spec.to_dict())


def _enqueue_missing(study: optuna.Study, spec: LandscapeSpec, design: list[DesignPoint]) -> None:
    """Enqueue every design point that has no WAITING, RUNNING or COMPLETE trial (idempotent)."""
    live = (TrialState.WAITING, TrialState.RUNNING, TrialState.COMPLETE)
    present = {
        int(t.user_attrs[TrialAttr.CONFIG_INDEX])
        for t in study.get_trials(deepcopy=False, states=live)
        if TrialAttr.CONFIG_INDEX in t.user_attrs
    }
    distributions = spec.search_space.distributions()
    seeds = list(range(spec.seeds))
    for point in design:
        if point.index not in present:
            enqueue_config(study, point.index, point.params, distributions, seeds)


def completed_by_config(study: optuna.Study) -> dict[int, FrozenTrial]:
    """config index → its COMPLETE trial (the first, if the storage somehow holds two)."""
    return completed_configs(study, strict=False)


def phase_counts(study: optuna.Study) -> dict[str, int]:
    counts = {"complete": 0, "running": 0, "waiting": 0, "failed": 0}
    for trial in study.get_trials(deepcopy=False):
        name = {
            TrialState.COMPLETE: "complete",
            TrialState.RUNNING: "running",
            TrialState.WAITING: "waiting",
        }.get(trial.state, "failed")
        counts[name] += 1
    counts["configs_done"] = len(completed_by_config(study))
    return counts


def _remove_checkpoints(store: Any, records: list[dict[str, Any]] | None) -> None:
    for record in records or []:
        try:
            store.remove(record["artifact_id"])
        except (FileNotFoundError, KeyError, OSError):
            pass  # already removed (a manager re-running the same transition)


def apply_retention(study: optuna.Study, spec: LandscapeSpec, store: Any, best: FrozenTrial) -> None:
    """Delete the checkpoints that ``[checkpoints] keep`` does not keep once this phase is complete.

    ``best``: every trial's but the best's; ``none``: also the start checkpoints this phase used (the previous phase's
    best), and after the final phase the best's too. Records stay in the trial attributes; a download of a removed
    checkpoint is a clear "missing artifact" error. Diagnostics artifacts are never removed.
    """
    keep = spec.checkpoints.keep
    if keep == "all":
        return
    for trial in completed_by_config(study).values():
        if trial.number != best.number:
            _remove_checkpoints(store, trial.user_attrs.get(TrialAttr.CHECKPOINTS))
    if keep == "none":
        lineage = study.user_attrs.get(StudyAttr.LINEAGE)
        if lineage:
            _remove_checkpoints(store, lineage.get("checkpoints"))
        if int(study.user_attrs[StudyAttr.PHASE]) == spec.num_phases:
            _remove_checkpoints(store, best.user_attrs.get(TrialAttr.CHECKPOINTS))


def try_complete_phase(
    study: optuna.Study,
    design_size: int,
    spec: LandscapeSpec | None = None,
    store: Any = None,
    on_complete: PhaseCompleted | None = None,
) -> FrozenTrial | None:
    """If every configuration has a COMPLETE trial, record the best and mark the phase complete; return the best.

    With ``store``, checkpoint retention is applied first (so a crash in between only keeps more, never less).
    ``on_complete(study)`` runs once the record is written, when this call completes the phase.
    """
    if study.user_attrs.get(StudyAttr.STATUS) == STATUS_COMPLETE:
        best_number = study.user_attrs[StudyAttr.BEST]["trial_number"]
        return next(t for t in study.get_trials(deepcopy=False) if t.number == best_number)
    done = completed_by_config(study)
    if len(done) < design_size:
        return None
    best = pick_best(list(done.values()))
    if store is not None and spec is not None:
        apply_retention(study, spec, store, best)
    r_dist = best.user_attrs.get(TrialAttr.R_DIST) or [0.0]
    best_record = BestTrial(
        trial_number=best.number,
        config_index=int(best.user_attrs[TrialAttr.CONFIG_INDEX]),
        value=float(best.value),
        r_dist=sum(r_dist) / len(r_dist),
    )
    write_study_attrs(study, best=best_record, status=STATUS_COMPLETE)
    if on_complete is not None:  # e.g. optuna-dashboard's note: after the record, never blocking completion
        on_complete(study)
    return best


def lineage_from(best: FrozenTrial, phase: int) -> dict[str, Any]:
    return {
        "from_phase": phase,
        "trial_number": best.number,
        "config_index": int(best.user_attrs[TrialAttr.CONFIG_INDEX]),
        "checkpoints": best.user_attrs[TrialAttr.CHECKPOINTS],
    }


def advance(
    storage: Any,
    spec: LandscapeSpec,
    store: Any = None,
    fingerprint: dict[str, Any] | None = None,
    on_phase_complete: PhaseCompleted | None = None,
) -> tuple[int, bool]:
    """Bring the storage up to date: create/enqueue the open phase, complete finished phases, chain the next.

    ``store`` (the artifact store) lets phase completion apply the spec's checkpoint retention. ``fingerprint``, the
    fingerprint of the data this machine loaded, is stored when the landscape is created; later phases carry phase 1's
    (a landscape stored without one keeps none). ``on_phase_complete`` is handed to :func:`try_complete_phase`.

    One manager at a time does this per landscape (:func:`~gcrl_hpo.storage.locks.landscape_lock`): two managers
    started together enqueue each configuration once.

    Returns ``(open_phase, finished)``: the phase workers should work on, and whether the whole landscape is done.
    """
    if spec.tuning is not None:
        raise GcrlHpoError(
            f"{spec.name!r} is a tuning study (its spec has [tuning]): its phases are driven by `gcrl-hpo tune SPEC` "
            "(run it on every machine that should help), not by the landscape manager (run, submit)"
        )
    design = landscape_design(spec)
    with landscape_lock(storage, spec.name):
        exists, stored = stored_fingerprint(storage, spec.name)
        if exists:
            fingerprint = stored
        lineage = None
        for phase in range(1, spec.num_phases + 1):
            study = ensure_phase_study(storage, spec, phase, design, lineage, fingerprint)
            best = try_complete_phase(study, len(design), spec, store, on_phase_complete)
            if best is None:
                return phase, False
            lineage = lineage_from(best, phase)
    return spec.num_phases, True


def load_landscape_spec(storage: Any, landscape: str) -> LandscapeSpec:
    """The spec stored with a landscape's first phase; a clear error if there is no such landscape."""
    return spec_from_dict(stored_spec_dict(storage, landscape))


def stored_spec_dict(storage: Any, landscape: str) -> dict[str, Any]:
    """The spec dict stored with a landscape's first phase, as stored (its ``numerics`` included)."""
    try:
        study = optuna.load_study(study_name=f"{landscape}/phase-1", storage=storage)
    except KeyError:
        names = sorted({s.study_name.rsplit("/phase-", 1)[0] for s in optuna.get_all_study_summaries(storage)})
        listed = ", ".join(names) if names else "none"
        raise GcrlHpoError(f"no landscape named {landscape!r} in this storage (landscapes: {listed})") from None
    return dict(study.user_attrs[StudyAttr.SPEC])


def open_phase(storage: Any, landscape: str) -> int | None:
    """The first phase of ``landscape`` whose study exists and is not complete (``None``: none to work on)."""
    phase = 1
    while True:
        try:
            study = optuna.load_study(study_name=study_name(landscape, phase), storage=storage)
        except KeyError:
            return None
        attrs = study.user_attrs
        if StudyAttr.SPEC not in attrs:
            return None  # still being initialised by the manager
        if attrs.get(StudyAttr.STATUS) != STATUS_COMPLETE:
            return phase
        if phase >= int(attrs[StudyAttr.NUM_PHASES]):
            return None
        phase += 1


def landscape_complete(storage: Any, landscape: str) -> bool:
    """Whether the landscape's last phase is complete."""
    try:
        first = optuna.load_study(study_name=study_name(landscape, 1), storage=storage)
        last = optuna.load_study(
            study_name=study_name(landscape, int(first.user_attrs[StudyAttr.NUM_PHASES])), storage=storage
        )
    except KeyError:
        return False
    return last.user_attrs.get(StudyAttr.STATUS) == STATUS_COMPLETE
