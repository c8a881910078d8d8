"""Measurements reused across the plans of one process, keyed by what determines them."""

from __future__ import annotations

import json
from typing import Any

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.orchestration.plan.measure_training import TrainingMeasurement
from gcrl_hpo.orchestration.plan.results import DiagnosticsCost, EvaluationRate

__all__ = ["MeasurementCache", "cache_key"]


class MeasurementCache:
    """Measurements reused across plans of one process (e.g. the 16 paper landscapes share 4 agents × 4 datasets):
    keyed by what determines them (agent and its config, dims, device, member count, compile; env and policy)."""

    def __init__(self) -> None:
        self.training: dict[str, TrainingMeasurement] = {}
        self.evaluation: dict[str, tuple[EvaluationRate, int]] = {}
        self.diagnostics: dict[str, DiagnosticsCost] = {}
        self.datasets: dict[tuple[int, int, int], tuple[GoalDataset, GoalDataset]] = {}
        self.worker_import_seconds: float | None = None
        self.background_cpus: float | None = None


def cache_key(*parts: Any) -> str:
    """A :class:`MeasurementCache` key: ``parts`` as sorted JSON (other values by their ``str``)."""
    return json.dumps(parts, sort_keys=True, default=str)
