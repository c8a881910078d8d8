"""Fixtures of the training-core tests: the diagnostics' probe on well-separated trajectories."""

from __future__ import annotations

import pytest
from factories import separated_dataset

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches


@pytest.fixture(scope="module")
def separated() -> GoalDataset:
    return separated_dataset()


@pytest.fixture(scope="module")
def paper_probe(separated) -> DiagnosticBatches:
    return DiagnosticBatches.build(separated, GoalSamplingConfig(), xy_dims=2)
