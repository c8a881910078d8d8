"""The per-configuration aggregation of a per-batch diagnostic."""

from __future__ import annotations

import numpy as np

from gcrl_hpo.metrics.aggregation import aggregate_diagnostic


def test_aggregate_diagnostic_is_the_seed_and_batch_mean():
    values = np.arange(12.0).reshape(2, 3, 2)
    np.testing.assert_allclose(aggregate_diagnostic(values), [2.5, 8.5])
