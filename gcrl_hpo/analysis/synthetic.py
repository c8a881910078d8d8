"""Synthetic stored landscapes: a fixture builder for the analysis tests and benchmark (no training involved).

:func:`build_synthetic_landscape` writes a landscape into a real Optuna storage exactly as the phase manager and the
workers would leave it (``storage/SCHEMA.md``): one study ``<name>/phase-<i>`` per phase with every study attribute
(spec, agent config, Sobol design, phase steps, lineage, best, status), one COMPLETE trial per finished configuration
with the per-seed result attributes (``success``, ``r_dist``, ``diverged``, …) and, optionally, the per-seed scalar
extraction diagnostics (``diagnostics``) and a raw-array artifact per trial (the matched-goal advantages A⁺ per seed
and an oracle advantage, see :mod:`gcrl_hpo.storage.raw_arrays`). Configurations that are not finished stay
WAITING, so an incomplete landscape looks like one whose workers are still at it.

The numbers are made up (:mod:`gcrl_hpo.analysis.synthetic_values`) but plausible; callers can also give the success
and R_dist arrays themselves (hand-computed tests). This module is not used by the analysis itself.

``axes`` makes a d-dimensional landscape (η, α and up to six more axes, the storage contract of issue 13): the stored
spec's ``search_space`` holds every axis (η and α first), the design is a d-dimensional scrambled Sobol design whose
records are ``{"index", "unit": [d floats], <axis>: value, …}``, and every trial's params (and Optuna distributions:
``FloatDistribution``, or ``IntDistribution`` for ``type = "int"``, log where log) are named after the axes. Each extra
axis multiplies the made-up success by a bump of its own unit coordinate. Without ``axes`` nothing changes.
``axes`` may also give η (``learning_rate``) or α (``awr_temperature``) their own range, and pin any axis with
``low == high``: the design then has one unit coordinate per swept axis, and the made-up values see a pinned axis at
the unit coordinate 0.5.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna
from optuna.storages import BaseStorage
from optuna.trial import TrialState

from gcrl_hpo.analysis.synthetic_values import raw_arrays_bytes, synthetic_results
from gcrl_hpo.storage.artifacts import ArtifactStore, upload_bytes
from gcrl_hpo.storage.raw_arrays import RawArrays, encode_raw_arrays
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import (
    STATUS_COMPLETE,
    BestTrial,
    TrialAttr,
    diagnostics_filename,
    enqueue_config,
    param_distributions,
    study_name,
    trial_value,
    write_study_attrs,
)
from gcrl_hpo.storage.trial_ids import storage_trial_id

__all__ = ["SyntheticLandscape", "build_synthetic_landscape"]


@dataclass(frozen=True)
class SyntheticLandscape:
    """What :func:`build_synthetic_landscape` wrote.

    Attributes:
        name: the landscape name. url: the storage URL (``None`` when a storage object was passed).
        success, r_dist: ``[P, N, K]`` per-phase, per-configuration, per-seed values (also those never stored because
            the configuration was left WAITING).
        diagnostics: ``{name: [P, N, K]}`` (empty without diagnostics).
        learning_rate, awr_temperature: ``[N]`` the design's η and α.
        completed: configurations stored as COMPLETE per created phase (the first ``completed[i]`` indices).
        seeds: the training seeds.
        raw_arrays: whether a raw-array artifact was uploaded per COMPLETE trial.
        design: the stored design records. params: ``{axis: [N] values}`` of every axis (η and α first).
        units: ``[N, d]`` the design's unit coordinates (one column per swept axis).
    """

    name: str
    url: str | None
    success: np.ndarray
    r_dist: np.ndarray
    diagnostics: dict[str, np.ndarray]
    learning_rate: np.ndarray
    awr_temperature: np.ndarray
    completed: tuple[int, ...]
    seeds: tuple[int, ...]
    raw_arrays: bool = False
    design: list[dict[str, Any]] = field(default_factory=list, repr=False)
    params: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    units: np.ndarray | None = field(default=None, repr=False)


def build_synthetic_landscape(
    storage: str | BaseStorage,
    name: str = "synthetic",
    *,
    agent: str = "gcivl",
    dataset: str = "antmaze-medium-navigate-v0",
    n_configs: int = 64,
    n_phases: int = 4,
    n_seeds: int = 5,
    seed: int | None = None,
    success: object | None = None,
    r_dist: object | None = None,
    diagnostics: bool | Mapping[str, object] = True,
    completed: Sequence[int] | None = None,
    artifact_store: ArtifactStore | None = None,
    raw_batch: int = 256,
    phase_length: int = 250_000,
    reference_artifact: bool = True,
    adv_matched: object | None = None,
    oracle_adv: object | None = None,
    extractor: str = "awr",
    axes: Mapping[str, Mapping[str, Any]] | None = None,
) -> SyntheticLandscape:
    """Write a synthetic landscape into ``storage`` (a URL or an opened storage); see the module docstring.

    Args:
        storage: the Optuna storage (URL, SQLite path or storage object).
        name, agent, dataset: the landscape; ``agent`` and ``dataset`` must be valid spec values.
        n_configs: N, a power of two (the Sobol design's size). n_phases: P. n_seeds: K.
        seed: the random seed of the made-up values (default: derived from ``name`` and ``agent``).
        success, r_dist: ``[P, N, K]`` values to store instead of the made-up ones (``r_dist`` defaults to
            ``0.2 + 0.7 · success``).
        diagnostics: store per-seed diagnostics: ``True`` (made up), ``False``, or ``{name: [P, N, K]}``.
        completed: per phase, how many configurations (the lowest indices) are COMPLETE; the rest stay WAITING. A
            shorter list creates fewer phase studies (the later phases "not started"). Default: every phase complete.
        artifact_store: when given, every COMPLETE trial gets a raw-array artifact (``raw_batch`` transitions).
        adv_matched, oracle_adv: the raw arrays to store instead of made-up ones: A⁺ ``[P, N, K, n]`` and the
            oracle advantage ``[n]`` (``n`` replaces ``raw_batch``).
        phase_length: steps per phase (t_ls(i) = i · phase_length).
        reference_artifact: record the raw-array artifact in the trial attribute ``diagnostics_artifact`` (when the
            schema has it); ``False`` leaves only Optuna's artifact record (an older store).
        extractor: the agent config's ``extractor`` (``"awr"`` or ``"ddpgbc"``, not for ``gcivl``); for ``"ddpgbc"``
            the made-up ESS, Top-5 and saturation are NaN (stored as null), as the workers store them.
        axes: the axes beyond η and α, ``{name: {low, high, log[, type: "int"][, step]}}`` (the keyword arguments
            of :class:`~gcrl_hpo.landscape.spec.Dimension`; a searchable field each, e.g. ``expectile``,
            ``batch_size``; at most 8 swept axes, kept in canonical order): a d-dimensional landscape (see the
            module docstring); ``learning_rate`` / ``awr_temperature`` replace η's / α's default range, and
            ``low == high`` pins an axis. ``None`` or empty: the (η, α) landscape.

    Returns:
        :class:`SyntheticLandscape` with everything written (and the values of configurations left WAITING).
    """
    rdb = open_storage(storage) if isinstance(storage, str) else storage
    request = _Request(
        name=name,
        agent=agent,
        dataset=dataset,
        n_configs=n_configs,
        n_phases=n_phases,
        n_seeds=n_seeds,
        seed=seed,
        success=success,
        r_dist=r_dist,
        diagnostics=diagnostics,
        completed=completed,
        raw_batch=raw_batch,
        phase_length=phase_length,
        reference_artifact=reference_artifact,
        adv_matched=adv_matched,
        oracle_adv=oracle_adv,
        extractor=extractor,
        axes=dict(axes or {}),
    )
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        return _build(rdb, storage if isinstance(storage, str) else None, request, artifact_store)
    finally:
        optuna.logging.set_verbosity(verbosity)


@dataclass(frozen=True)
class _Request:
    """What :func:`build_synthetic_landscape` was asked for (its keyword arguments, see there)."""

    name: str
    agent: str
    dataset: str
    n_configs: int
    n_phases: int
    n_seeds: int
    seed: int | None
    success: object | None
    r_dist: object | None
    diagnostics: bool | Mapping[str, object]
    completed: Sequence[int] | None
    raw_batch: int
    phase_length: int
    reference_artifact: bool
    adv_matched: object | None
    oracle_adv: object | None
    extractor: str
    axes: dict[str, Mapping[str, Any]]

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(P, N, K)``."""
        return (self.n_phases, self.n_configs, self.n_seeds)

    @property
    def steps(self) -> list[int]:
        """The phase end steps t_ls(i) = i · phase_length."""
        return [self.phase_length * (i + 1) for i in range(self.n_phases)]


@dataclass
class _Values:
    """The per-seed values written: ``[P, N, K]`` arrays, the raw A⁺ ``[P, N, K, n]`` (or ``None``: made up) and the
    oracle advantage ``[n]``."""

    success: np.ndarray
    r_dist: np.ndarray
    diagnostics: dict[str, np.ndarray]
    adv_matched: np.ndarray | None
    oracle: np.ndarray
    rng: np.random.Generator


def _spec(request: _Request) -> Any:
    from gcrl_hpo.landscape.spec import DesignSpec, Dimension, LandscapeSpec, PhaseSpec, SearchSpace

    return LandscapeSpec(
        name=request.name,
        agent=request.agent,
        dataset=request.dataset,
        phases=PhaseSpec(steps=tuple(request.steps)),
        design=DesignSpec(size=request.n_configs),
        search_space=SearchSpace.from_dimensions({key: Dimension(**dict(dim)) for key, dim in request.axes.items()}),
        seeds=request.n_seeds,
        **({"agent_overrides": {"extractor": request.extractor}} if request.extractor != "awr" else {}),
    )


def _values(request: _Request, spec: Any, units: np.ndarray) -> _Values:
    """The given values where given, made up elsewhere; shapes checked."""
    # The made-up values see every axis (η, α first): a swept one at its unit coordinate, a pinned one at 0.5.
    swept = spec.search_space.swept_names
    made_units = np.column_stack(
        [units[:, swept.index(axis)] if axis in swept else np.full(len(units), 0.5) for axis in spec.search_space.names]
    )
    rng = np.random.default_rng(
        request.seed if request.seed is not None else zlib.crc32(f"{request.name}/{request.agent}".encode())
    )
    made_success, made_r_dist, made_diagnostics = synthetic_results(made_units, request.n_phases, request.n_seeds, rng)
    success = made_success if request.success is None else np.asarray(request.success, dtype=float)
    if request.r_dist is None:
        r_dist = made_r_dist if request.success is None else 0.2 + 0.7 * success
    else:
        r_dist = np.asarray(request.r_dist, dtype=float)
    if isinstance(request.diagnostics, Mapping):
        diagnostics = {key: np.asarray(value, dtype=float) for key, value in request.diagnostics.items()}
    else:
        diagnostics = made_diagnostics if request.diagnostics else {}
        if request.diagnostics and request.extractor != "awr":  # the AWR weights' diagnostics: NaN for another
            for key in ("ess", "top5", "saturation"):
                diagnostics[key] = np.full_like(diagnostics[key], np.nan)
    for label, array in [("success", success), ("r_dist", r_dist), *diagnostics.items()]:
        if array.shape != request.shape:
            raise ValueError(f"{label} must have shape [P, N, K] = {request.shape}, got {array.shape}")
    adv = None if request.adv_matched is None else np.asarray(request.adv_matched, dtype=float)
    if adv is not None and adv.shape[:3] != request.shape:
        raise ValueError(f"adv_matched must have shape [P, N, K, n] with [P, N, K] = {request.shape}, got {adv.shape}")
    oracle = rng.normal(size=request.raw_batch) if request.oracle_adv is None else np.asarray(request.oracle_adv, float)
    return _Values(success, r_dist, diagnostics, adv, oracle, rng)


def _completed_counts(request: _Request) -> tuple[int, ...]:
    done = tuple(
        int(c) for c in (request.completed if request.completed is not None else [request.n_configs] * request.n_phases)
    )
    if len(done) > request.n_phases or any(not 0 <= c <= request.n_configs for c in done):
        raise ValueError(f"completed={list(done)}: at most {request.n_phases} counts in 0..{request.n_configs}")
    return done


def _trial_attrs(request: _Request, values: _Values, phase: int, k: int) -> dict[str, Any]:
    n_seeds, p = request.n_seeds, phase - 1
    attrs: dict[str, Any] = {
        TrialAttr.CONFIG_INDEX: k,
        TrialAttr.SEEDS: list(range(n_seeds)),
        TrialAttr.SUCCESS: [float(v) for v in values.success[p, k]],
        TrialAttr.R_DIST: [float(v) for v in values.r_dist[p, k]],
        TrialAttr.DIVERGED: [False] * n_seeds,
        TrialAttr.DIVERGED_AT: [None] * n_seeds,
        TrialAttr.STEPS: [request.steps[p]] * n_seeds,
        TrialAttr.TRAIN_SECONDS: [12.5] * n_seeds,
        TrialAttr.EVAL_SECONDS: [3.0] * n_seeds,
        TrialAttr.CHECKPOINTS: [],
        TrialAttr.WORKER: "synthetic:0",
    }
    if values.diagnostics:
        attrs[TrialAttr.DIAGNOSTICS] = {  # NaN (a member not evaluated) is stored as null
            key: [float(v) if np.isfinite(v) else None for v in array[p, k]]
            for key, array in values.diagnostics.items()
        }
    return attrs


def _add_trial(rdb, study, request, values, store, phase, point, distributions) -> None:
    """One COMPLETE trial of ``point`` (with its raw-array artifact when there is a store)."""
    k, params = point.index, point.params
    attrs = _trial_attrs(request, values, phase, k)
    success = attrs[TrialAttr.SUCCESS]
    state = TrialState.RUNNING if store is not None else TrialState.COMPLETE
    template = optuna.trial.create_trial(
        state=state,
        params=params,
        distributions=distributions,
        value=trial_value(success) if state == TrialState.COMPLETE else None,
        user_attrs=attrs,
    )
    study.add_trial(template)
    if store is None:
        return
    trial = study.get_trials(deepcopy=False)[-1]
    if values.adv_matched is None:
        data = raw_arrays_bytes(
            float(np.mean(success)),
            float(params["awr_temperature"]),
            request.n_seeds,
            request.raw_batch,
            values.oracle,
            values.rng,
        )
    else:
        given_oracle = values.oracle if request.oracle_adv is not None else None
        data = encode_raw_arrays(
            RawArrays(tuple(range(request.n_seeds)), values.adv_matched[phase - 1, k], given_oracle)
        )
    artifact_id, digest = upload_bytes(trial, store, data, diagnostics_filename(request.name, phase, k), storage=rdb)
    key = getattr(TrialAttr, "DIAGNOSTICS_ARTIFACT", None) if request.reference_artifact else None
    if key is not None:
        rdb.set_trial_user_attr(storage_trial_id(trial), key, {"artifact_id": artifact_id, "sha256": digest})
    rdb.set_trial_state_values(storage_trial_id(trial), TrialState.COMPLETE, [trial_value(success)])


def _complete_phase(study: optuna.Study, phase: int) -> dict[str, Any]:
    """Record the phase's best and status as the manager does; the next phase's lineage."""
    from gcrl_hpo.orchestration.manager import pick_best

    best = pick_best(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    r_mean = float(np.mean(best.user_attrs[TrialAttr.R_DIST]))
    record = BestTrial(best.number, int(best.user_attrs[TrialAttr.CONFIG_INDEX]), float(best.value), r_mean)
    write_study_attrs(study, best=record, status=STATUS_COMPLETE)
    return {"from_phase": phase, "trial_number": best.number, "config_index": record.config_index}


def _build(rdb: BaseStorage, url: str | None, request: _Request, store: ArtifactStore | None) -> SyntheticLandscape:
    from gcrl_hpo.landscape.design import landscape_design
    from gcrl_hpo.orchestration.manager import write_phase_attrs

    spec = _spec(request)
    design = landscape_design(spec)
    units = np.array([point.unit for point in design], dtype=float)
    values = _values(request, spec, units)
    done = _completed_counts(request)
    distributions = param_distributions(spec.search_space.to_dict())
    seeds = list(range(request.n_seeds))
    lineage: dict[str, Any] | None = None
    for phase_index, count in enumerate(done):
        phase = phase_index + 1
        study = optuna.create_study(storage=rdb, study_name=study_name(request.name, phase), direction="maximize")
        write_phase_attrs(study, spec, phase, request.steps, design, lineage)
        for point in design:
            if point.index >= count:
                enqueue_config(study, point.index, point.params, distributions, seeds)
            else:
                _add_trial(rdb, study, request, values, store, phase, point, distributions)
        if count == request.n_configs:
            lineage = _complete_phase(study, phase)
        elif phase_index + 1 < len(done):
            raise ValueError(f"phase {phase} is incomplete ({count}/{request.n_configs}): no later phase can exist")
    return SyntheticLandscape(
        name=request.name,
        url=url,
        success=values.success,
        r_dist=values.r_dist,
        diagnostics=values.diagnostics,
        learning_rate=np.array([point.learning_rate for point in design]),
        awr_temperature=np.array([point.awr_temperature for point in design]),
        completed=done,
        seeds=tuple(seeds),
        raw_arrays=store is not None,
        design=[point.to_dict() for point in design],
        params={name: np.array([float(point.values[name]) for point in design]) for name in spec.search_space.names},
        units=units,
    )
