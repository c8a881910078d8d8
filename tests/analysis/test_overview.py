"""The overview behind ``gcrl-hpo status``: trial counts, sizes, per-configuration seed means and the best, from the
storage's records."""

from __future__ import annotations

import numpy as np
import pytest

from gcrl_hpo.analysis.overview import landscape_overview
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.landscape.phases import halving_size
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import LandscapeNotFoundError

# success[phase, config, seed]; phase 2 has 3 of 4 configurations done, phase 3 not started.
SUCCESS = np.array(
    [
        [[0.8, 0.6], [0.2, 0.4], [0.6, 0.6], [0.0, 0.2]],
        [[0.4, 0.4], [0.9, 0.7], [0.8, 0.6], [0.5, 0.3]],
        [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
    ]
)


def test_counts_seed_means_best_and_the_phase_not_started(tmp_path):
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    r_dist = 0.1 + 0.5 * SUCCESS
    build_synthetic_landscape(
        storage, "ov", n_configs=4, n_phases=3, n_seeds=2, success=SUCCESS, r_dist=r_dist, completed=[4, 3]
    )
    overview = landscape_overview(storage, "ov")
    first, second, third = overview.phases
    assert (first.configs_done, first.waiting, first.size, first.end_step) == (4, 0, 4, 250_000)
    assert (second.configs_done, second.waiting, second.running, second.failed) == (3, 1, 0, 0)
    assert not third.started and third.end_step == 750_000 and third.size == 4
    assert overview.best_index(1) == 0 and second.best is None  # phase 1: seed means 0.7, 0.3, 0.6, 0.1
    rows = {row.index: row for row in overview.configs}
    assert rows[1].results[2] == pytest.approx((0.8, 0.5))  # mean(0.9, 0.7); mean(0.1 + 0.5 · 0.9, 0.1 + 0.5 · 0.7)
    assert 2 not in rows[3].results  # configuration 3 waits in phase 2
    assert [row.index for row in overview.ranked()] == [1, 2, 0, 3]  # by phase-2 success 0.8, 0.7, 0.4, none
    assert overview.axes == ("learning_rate", "awr_temperature") and overview.agent == "gcivl"


def test_an_unknown_landscape_is_named_with_those_there(tmp_path):
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    build_synthetic_landscape(storage, "here", n_configs=2, n_phases=1, n_seeds=1)
    with pytest.raises(LandscapeNotFoundError, match=r"no landscape named 'gone' in this storage \(landscapes: here\)"):
        landscape_overview(storage, "gone")


def test_halving_sizes():
    assert [halving_size(16, 3, phase) for phase in (1, 2, 3, 4)] == [16, 6, 2, 1]  # ⌈16/3⌉ = 6, ⌈6/3⌉ = 2
