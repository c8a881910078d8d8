"""Where a landscape stands, read from the storage's records alone: per phase its trial counts, end step and best
configuration; per configuration its seed-mean success and R_dist in every phase. ``gcrl-hpo status`` and the table
``run`` prints render it.

It reads the stored spec as a dict (no validation) and imports neither the spec's models nor pandas, so a read-only
command that only shows where work stands starts fast.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from optuna.storages import BaseStorage
from optuna.trial import TrialState

from gcrl_hpo.landscape.phases import halving_size
from gcrl_hpo.storage.schema import (
    BestTrial,
    PhaseRecord,
    StudyAttr,
    TrialAttr,
    completed_trials_by_config,
    read_landscape,
)

__all__ = ["ConfigRow", "LandscapeOverview", "PhaseOverview", "landscape_overview"]


@dataclass(frozen=True)
class PhaseOverview:
    """One phase: ``started`` once its study exists; trial counts by state; configurations done of ``size``."""

    phase: int
    started: bool
    end_step: int | None
    size: int
    configs_done: int = 0
    running: int = 0
    waiting: int = 0
    failed: int = 0
    best: BestTrial | None = None
    first_start: datetime | None = None  # when its first trial started training
    #: Wall seconds its batches spent in ``training``, ``evaluation`` and ``diagnostics``: each complete trial's
    #: share of its batch (its seeds ÷ the batch's members), summed; a trial stored before a part was recorded adds 0.
    seconds: Mapping[str, float] | None = None

    @property
    def complete(self) -> bool:
        return self.started and self.configs_done >= self.size

    def to_dict(self) -> dict[str, Any]:
        """A JSON view (``status --json``)."""
        best = self.best
        return {
            "phase": self.phase,
            "started": self.started,
            "complete": self.complete,
            "end_step": self.end_step,
            "size": self.size,
            "configs_done": self.configs_done,
            "running": self.running,
            "waiting": self.waiting,
            "failed": self.failed,
            "best": None
            if best is None
            else {"config_index": best.config_index, "trial_number": best.trial_number, "success": best.value,
                  "r_dist": best.r_dist},
            "first_start": self.first_start.isoformat() if self.first_start else None,
            "seconds": dict(self.seconds or {}),
        }  # fmt: skip


@dataclass(frozen=True)
class ConfigRow:
    """One configuration: its params and, per phase with a COMPLETE trial, ``(seed-mean success, seed-mean R_dist)``."""

    index: int
    params: dict[str, Any]
    results: dict[int, tuple[float, float]]


@dataclass(frozen=True)
class LandscapeOverview:
    """A landscape as the storage holds it: its spec's names, its phases and its configurations."""

    name: str
    agent: str
    dataset: str
    axes: tuple[str, ...]
    fingerprint: dict[str, Any] | None
    phases: tuple[PhaseOverview, ...]
    configs: tuple[ConfigRow, ...]

    @property
    def phases_done(self) -> int:
        return sum(p.complete for p in self.phases)

    @property
    def first_start(self) -> datetime | None:
        """When its first trial started training (``None``: not yet)."""
        return next((p.first_start for p in self.phases if p.first_start is not None), None)

    def summary(self) -> dict[str, Any]:
        """What ``list`` shows of it (``list --json``)."""
        return {
            "name": self.name,
            "agent": self.agent,
            "dataset": self.dataset,
            "phases_done": self.phases_done,
            "phases": len(self.phases),
            "design_size": self.phases[0].size if self.phases else 0,
            "first_start": self.first_start.isoformat() if self.first_start else None,
        }

    def to_dict(self) -> dict[str, Any]:
        """A JSON view (``status --json``): the summary, the axes, every phase, every configuration's results."""
        return {
            **self.summary(),
            "axes": list(self.axes),
            "complete": self.phases_done == len(self.phases),
            "phase_status": [p.to_dict() for p in self.phases],
            "configs": [
                {
                    "config_index": row.index,
                    "params": row.params,
                    "results": {
                        str(phase): {"success": success, "r_dist": r_dist}
                        for phase, (success, r_dist) in sorted(row.results.items())
                    },
                }
                for row in self.configs
            ],
        }

    def best_index(self, phase: int) -> int | None:
        """The config index of phase ``phase``'s recorded best, if it has one."""
        found = next((p for p in self.phases if p.phase == phase), None)
        return found.best.config_index if found is not None and found.best is not None else None

    def ranked(self) -> list[ConfigRow]:
        """The configurations by their success in the last started phase, best first."""
        started = [p.phase for p in self.phases if p.started]
        if not started:
            return []
        last = started[-1]
        return sorted(self.configs, key=lambda row: -row.results.get(last, (0.0, 0.0))[0])


def _phase_count(spec: Mapping[str, Any]) -> int:
    phases = spec.get("phases") or {}
    return len(phases["steps"]) if phases.get("steps") else int(phases.get("count", 0))


def _phase_size(spec: Mapping[str, Any], phase: int) -> int:
    """The design's size, or a tuning study's budget for the phase."""
    tuning = spec.get("tuning")
    if tuning is None:
        return int(spec["design"]["size"])
    if tuning.get("promotion") == "halving":
        return halving_size(int(tuning["trials"]), int(tuning["reduction"]), phase)
    return int(tuning["trials"])


def _read_phase(storage: BaseStorage, record: PhaseRecord, size: int, rows: dict[int, ConfigRow]) -> PhaseOverview:
    trials = storage.get_all_trials(storage.get_study_id_from_name(record.study_name), deepcopy=False)
    counts = {TrialState.RUNNING: 0, TrialState.WAITING: 0}
    failed = 0
    for trial in trials:
        if trial.state in counts:
            counts[trial.state] += 1
        elif trial.state != TrialState.COMPLETE:
            failed += 1
    done = completed_trials_by_config(trials, f"study {record.study_name!r}", strict=False)
    for index, trial in done.items():
        row = rows.setdefault(index, ConfigRow(index, dict(trial.params), {}))
        r_dist = trial.user_attrs.get(TrialAttr.R_DIST) or [0.0]
        row.results[record.phase] = (float(trial.value), sum(r_dist) / len(r_dist))
    return PhaseOverview(
        phase=record.phase,
        started=True,
        end_step=record.end_step,
        size=size,
        configs_done=len(done),
        running=counts[TrialState.RUNNING],
        waiting=counts[TrialState.WAITING],
        failed=failed,
        best=record.best,
        first_start=min((t.datetime_start for t in trials if t.datetime_start is not None), default=None),
        seconds=_batch_seconds(done.values()),
    )


#: The parts of a batch's wall time a trial records, by their trial attributes.
_TIME_PARTS = {
    "training": TrialAttr.TRAIN_SECONDS,
    "evaluation": TrialAttr.EVAL_SECONDS,
    "diagnostics": TrialAttr.DIAGNOSTICS_SECONDS,
}


def _batch_seconds(trials: Any) -> dict[str, float]:
    """The phase's batch seconds per part (see :attr:`PhaseOverview.seconds`)."""
    totals = dict.fromkeys(_TIME_PARTS, 0.0)
    for trial in trials:
        attrs = trial.user_attrs
        seeds = len(attrs.get(TrialAttr.SEEDS) or []) or 1
        members = attrs.get(TrialAttr.BATCH_MEMBERS) or seeds  # before batch sizes were recorded: its own batch
        for part, key in _TIME_PARTS.items():
            values = attrs.get(key) or []
            if values and values[0] is not None:
                totals[part] += float(values[0]) * seeds / members
    return totals


def landscape_overview(storage: BaseStorage, name: str) -> LandscapeOverview:
    """The overview of landscape ``name`` (:class:`~gcrl_hpo.storage.schema.LandscapeNotFoundError` if there is
    none)."""
    record = read_landscape(storage, name)
    spec = record.spec or {}
    stored = {p.phase: p for p in record.phases}
    steps = (spec.get("phases") or {}).get("steps")
    rows: dict[int, ConfigRow] = {}
    phases = []
    for phase in range(1, max(_phase_count(spec), max(stored)) + 1):
        size = _phase_size(spec, phase)
        if phase in stored:
            phases.append(_read_phase(storage, stored[phase], size, rows))
        else:
            end = steps[phase - 1] if steps and phase <= len(steps) else None
            phases.append(PhaseOverview(phase=phase, started=False, end_step=end, size=size))
    first = record.phases[0].user_attrs
    return LandscapeOverview(
        name=name,
        agent=str(spec.get("agent", "?")),
        dataset=str(spec.get("dataset", "?")),
        axes=tuple(spec.get("search_space") or ()),
        fingerprint=first.get(StudyAttr.DATASET_FINGERPRINT),
        phases=tuple(phases),
        configs=tuple(sorted(rows.values(), key=lambda row: row.index)),
    )
