"""``gcrl-hpo tune``: phase-wise hyperparameter optimisation with Optuna's samplers, storage-first like a landscape.

A tuning spec is a landscape spec with a ``[tuning]`` table (:class:`~gcrl_hpo.landscape.spec.TuningSpec`). Each
phase is still one Optuna study ``<name>/phase-<i>`` with the landscape's attributes, trial params and per-seed
results, so the dashboard, ``status`` and the analysis read it; what differs is where its configurations come from:

* **Proposals.** A tuner asks the phase's sampler (TPE with constant liar, GP, CMA-ES, random or Sobol) for a batch of
  up to ``members_per_worker / seeds`` configurations at once (``study.ask`` — each asked trial is RUNNING, so the
  constant liar, and GP's handling of running trials, keep the batch's points apart and away from other tuners'
  running ones), and trains the batch as one batched model, exactly as a landscape worker trains claimed trials.
  Each batch's sampler is seeded by (``sampler_seed``, phase, the batch's first trial number): a lone tuner is
  reproducible and two tuners on one storage never draw from the same stream. A proposal whose params equal a live
  trial's (WAITING, RUNNING or COMPLETE) is told PRUNED and recorded as ``duplicate_of``; one beyond the phase's
  budget (two tuners asked at once) is told PRUNED as ``surplus``. Neither ever trains.
* **Promotion.** ``halving`` (successive halving): phase i+1 holds the top ⌈n_i / reduction⌉ configurations of phase i
  (by mean success, ties by mean R_dist, then config index), enqueued as WAITING trials that keep their config index
  and continue their own checkpoints (trial attribute ``start_from``). ``best`` (the paper's rule): phase i+1 asks
  the sampler for ``trials`` new configurations, all starting from phase i's best trial (study attribute
  ``lineage``), so its config indices are its trials' numbers.
* **Lineage.** Every trial of phase i > 1 names what it continues (``start_from``, or the study's ``lineage``);
  with halving, a configuration's path through the phases is its config index.
* **Resume.** A killed tuner's asked trials stop beating and return to the queue as WAITING retry copies (with their
  snapshots); the next tuner (any machine, same storage) trains WAITING trials before it asks for more.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from gcrl_hpo.landscape.execution import Execution
from gcrl_hpo.landscape.spec import LandscapeSpec, TuningSpec
from gcrl_hpo.orchestration.events import Event, EventCallback, PhaseOpened, TrialsProposed
from gcrl_hpo.orchestration.manager import (
    PhaseCompleted,
    check_same_landscape,
    completed_by_config,
    lineage_from,
    phase_steps,
    pick_best,
    stored_fingerprint,
    try_complete_phase,
    write_phase_attrs,
)
from gcrl_hpo.orchestration.worker import WorkerContext, train_held, work_once
from gcrl_hpo.storage.heartbeats import HeartbeatThread, fail_stale
from gcrl_hpo.storage.locks import landscape_lock
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr, enqueue_config, write_trial_attrs
from gcrl_hpo.storage.trial_ids import storage_trial_id

#: Trial user attributes of proposals that never train.
DUPLICATE_OF = "duplicate_of"
SURPLUS = "surplus"
_LIVE = (TrialState.WAITING, TrialState.RUNNING, TrialState.COMPLETE)


def make_sampler(tuning: TuningSpec, seed: int) -> optuna.samplers.BaseSampler:
    """The Optuna sampler of ``tuning.sampler``, seeded by ``seed``."""
    # Optuna's default of 10 random start-up trials would leave a small budget (e.g. 8 configurations) wholly random:
    # half the phase's configurations, at most 10, at least 2.
    startup = max(2, min(10, tuning.trials // 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if tuning.sampler == "tpe":
            return optuna.samplers.TPESampler(
                seed=seed, constant_liar=True, multivariate=True, n_startup_trials=startup
            )
        if tuning.sampler == "gp":
            return optuna.samplers.GPSampler(seed=seed, n_startup_trials=startup)
        if tuning.sampler == "cmaes":
            return optuna.samplers.CmaEsSampler(seed=seed)
        if tuning.sampler == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        # Sobol: one scrambled sequence for the whole study (its seed must not change between batches).
        return optuna.samplers.QMCSampler(qmc_type="sobol", scramble=True, seed=tuning.sampler_seed)


def _batch_seed(tuning: TuningSpec, phase: int, first_number: int) -> int:
    return int(np.random.SeedSequence([tuning.sampler_seed, phase, first_number]).generate_state(1)[0])


def _check_tuning(spec: LandscapeSpec) -> TuningSpec:
    if spec.tuning is None:
        raise ValueError(
            f"spec {spec.name!r} has no [tuning] table: it is a landscape (run it with `gcrl-hpo run`), or add "
            "[tuning] sampler = 'tpe', trials = N to tune it"
        )
    return spec.tuning


def ensure_tuning_phase(
    storage: Any,
    spec: LandscapeSpec,
    phase: int,
    previous: optuna.Study | None,
    fingerprint: dict[str, Any] | None = None,
) -> optuna.Study:
    """Create (or find) phase ``phase``'s study with its attributes; under halving, enqueue its promoted
    configurations (idempotent: a configuration already queued, running or complete is never queued again)."""
    tuning = _check_tuning(spec)
    steps = phase_steps(spec, storage)
    try:
        study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
    except KeyError:
        study = optuna.create_study(
            study_name=spec.study_name(phase), storage=storage, direction="maximize", load_if_exists=True
        )
    attrs = study.user_attrs
    best = pick_best(list(completed_by_config(previous).values())) if previous is not None else None
    if StudyAttr.SPEC in attrs:
        check_same_landscape(attrs[StudyAttr.SPEC], spec)
    else:
        lineage = lineage_from(best, phase - 1) if best is not None and tuning.promotion == "best" else None
        write_phase_attrs(study, spec, phase, steps, [], lineage, fingerprint)
    if previous is not None and tuning.promotion == "halving":
        _enqueue_promoted(study, spec, previous, phase)
    return study


def promoted(previous: optuna.Study, size: int) -> list[FrozenTrial]:
    """The ``size`` best COMPLETE configurations of ``previous`` (mean success; ties by mean R_dist, config index)."""
    remaining = list(completed_by_config(previous).values())
    chosen = []
    while remaining and len(chosen) < size:
        best = pick_best(remaining)
        chosen.append(best)
        remaining.remove(best)
    return chosen


def _enqueue_promoted(study: optuna.Study, spec: LandscapeSpec, previous: optuna.Study, phase: int) -> None:
    present = {
        int(t.user_attrs[TrialAttr.CONFIG_INDEX])
        for t in study.get_trials(deepcopy=False, states=_LIVE)
        if TrialAttr.CONFIG_INDEX in t.user_attrs
    }
    distributions = spec.search_space.distributions()
    for trial in promoted(previous, spec.tuning.phase_size(phase)):
        index = int(trial.user_attrs[TrialAttr.CONFIG_INDEX])
        if index in present:
            continue
        params = {name: trial.params[name] for name in distributions}
        enqueue_config(
            study, index, params, distributions, list(range(spec.seeds)), start_from=lineage_from(trial, phase - 1)
        )


def advance_tuning(
    storage: Any,
    spec: LandscapeSpec,
    store: Any = None,
    fingerprint: dict[str, Any] | None = None,
    on_phase_complete: PhaseCompleted | None = None,
) -> tuple[int, bool]:
    """Bring the tuning study up to date: create the open phase, complete finished ones, promote into the next.

    Returns ``(open_phase, finished)``, like :func:`~gcrl_hpo.orchestration.manager.advance`."""
    tuning = _check_tuning(spec)
    with landscape_lock(storage, spec.name):  # one tuner at a time promotes: each configuration is enqueued once
        exists, stored = stored_fingerprint(storage, spec.name)
        if exists:
            fingerprint = stored
        previous = None
        for phase in range(1, spec.num_phases + 1):
            study = ensure_tuning_phase(storage, spec, phase, previous, fingerprint)
            if try_complete_phase(study, tuning.phase_size(phase), spec, store, on_phase_complete) is None:
                return phase, False
            previous = study
    return spec.num_phases, True


def _live_configs(study: optuna.Study) -> list[tuple[int, int, dict[str, Any]]]:
    """``(trial number, config index, params)`` of the live trials that count towards the phase, by trial number."""
    out = []
    for trial in study.get_trials(deepcopy=False, states=_LIVE):
        if TrialAttr.CONFIG_INDEX in trial.user_attrs:
            out.append((trial.number, int(trial.user_attrs[TrialAttr.CONFIG_INDEX]), trial.params))
    return sorted(out, key=lambda row: row[0])


def propose(ctx: WorkerContext, spec: LandscapeSpec, phase: int) -> tuple[optuna.Study, list[int], HeartbeatThread]:
    """Ask the phase's sampler for the next batch of configurations; return the study, the ids of the trials this
    process now holds RUNNING (empty when the phase has all it needs) and their started heartbeat.

    Call within ``ctx.stop.deferred()``."""
    tuning = _check_tuning(spec)
    study = optuna.load_study(study_name=spec.study_name(phase), storage=ctx.storage)
    budget = tuning.phase_size(phase)
    if tuning.promotion == "halving" and phase > 1:
        return study, [], HeartbeatThread(ctx.storage, [])  # promoted configurations only: nothing to ask
    live = _live_configs(study)
    wanted = min(spec.trials_per_claim, budget - len({index for _, index, _ in live}))
    if wanted <= 0:
        return study, [], HeartbeatThread(ctx.storage, [])
    distributions = spec.search_space.distributions()
    # The batch's sampler: seeded by the phase and the trial count (so a lone tuner is reproducible and a later batch
    # draws afresh); two tuners asking at the same moment may share a seed, and the duplicate check catches that.
    seed = _batch_seed(tuning, phase, len(study.get_trials(deepcopy=False)))
    sampler = make_sampler(tuning, seed)
    seeded = optuna.load_study(study_name=spec.study_name(phase), storage=ctx.storage, sampler=sampler)
    storage = ctx.storage
    asked: list[optuna.trial.Trial] = []
    try:
        for _ in range(wanted):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                # The heartbeat is ours (recorded below, then a HeartbeatThread), not Study.optimize's.
                warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used")
                trial = seeded.ask(fixed_distributions=distributions)
            _beat(
                storage, storage_trial_id(trial)
            )  # at once: a RUNNING trial without a heartbeat is never failed as stale
            asked.append(trial)
    except BaseException:
        for trial in asked:
            storage.set_trial_state_values(storage_trial_id(trial), TrialState.FAIL)
        raise
    held = _keep_new_and_within_budget(storage, study, asked, budget, spec)
    heartbeat = HeartbeatThread(storage, held)
    heartbeat.start()
    return study, held, heartbeat


def _beat(storage: Any, trial_id: int) -> None:
    if hasattr(storage, "record_heartbeat"):
        try:
            storage.record_heartbeat(trial_id)
        except Exception:  # noqa: BLE001 - a storage without heartbeats: nothing to record
            pass


def _keep_new_and_within_budget(
    storage: Any, study: optuna.Study, asked: list[optuna.trial.Trial], budget: int, spec: LandscapeSpec
) -> list[int]:
    """Give the asked trials their config index and seeds; prune duplicates and those beyond the budget."""
    seeds = list(range(spec.seeds))
    for trial in asked:
        write_trial_attrs(storage, storage_trial_id(trial), config_index=trial.number, seeds=seeds)
    live = _live_configs(study)
    counted: list[int] = []
    seen: dict[tuple, int] = {}
    verdict: dict[int, tuple[str, Any]] = {}
    for number, index, params in live:
        key = tuple(sorted(params.items()))
        if key in seen:
            verdict[number] = (DUPLICATE_OF, seen[key])
            continue
        seen[key] = number
        if index not in counted:
            counted.append(index)
        if len(counted) > budget and index == number:
            verdict[number] = (SURPLUS, True)
    held = []
    for trial in asked:
        if trial.number in verdict:
            attr, value = verdict[trial.number]
            storage.set_trial_user_attr(storage_trial_id(trial), attr, value)
            storage.set_trial_state_values(storage_trial_id(trial), TrialState.PRUNED)
        else:
            held.append(storage_trial_id(trial))
    return held


def tune(
    spec: LandscapeSpec,
    storage_url: str | None = None,
    artifact_uri: str | None = None,
    on_event: EventCallback | None = None,
    execution: Execution | None = None,
    poll_seconds: float = 1.0,
    heartbeat_interval: int | None = None,
    grace_period: int | None = None,
    on_phase_complete: PhaseCompleted | None = None,
) -> None:
    """Drive the tuning study of ``spec`` to its end in this process (resuming whatever the storage holds): train
    WAITING trials (retries, promoted configurations) first, else ask the sampler for a batch; see the module
    docstring. Several tuners (any machines, one storage) may run at once. ``on_phase_complete(study)`` runs when
    this tuner completes a phase."""
    from gcrl_hpo.orchestration.runner import prepare_landscape
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.urls import resolve_artifact_uri

    _check_tuning(spec)
    storage, local, fingerprint = prepare_landscape(spec, storage_url, execution, grace_period, heartbeat_interval)
    store = open_artifact_store(resolve_artifact_uri(artifact_uri))
    ctx = WorkerContext(storage, store, execution=Execution.of(local))
    stop = ctx.stop

    def forward(event: Event) -> None:
        if on_event is not None:
            on_event(event)

    try:
        phase, finished = advance_tuning(storage, spec, store, fingerprint, on_phase_complete)
        while not finished:
            completed = work_once(ctx, spec.name, forward)
            if not completed:
                with stop.deferred():
                    study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
                    fail_stale(storage, study)
                    study, held, heartbeat = propose(ctx, spec, phase)
                if held:
                    forward(TrialsProposed(phase, _numbers(storage, held)))
                    completed = train_held(ctx, study, spec, phase, held, heartbeat, forward)
            with stop.deferred():
                new_phase, finished = advance_tuning(storage, spec, store, on_phase_complete=on_phase_complete)
            stop.check()
            if new_phase != phase:
                forward(PhaseOpened(new_phase))
                phase = new_phase
            if not completed and not finished and stop.wait(poll_seconds):
                raise stop.error()
    finally:
        ctx.close()


def _numbers(storage: Any, trial_ids: list[int]) -> list[int]:
    return [storage.get_trial(trial_id).number for trial_id in trial_ids]
