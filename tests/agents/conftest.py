"""Fixtures of the agent tests: a compact random-walk dataset for the training smoke tests."""

from __future__ import annotations

import numpy as np
import pytest

from gcrl_hpo.data.dataset import GoalDataset


def random_walk_dataset(obs_dim, act_dim, episodes=8, length=40, seed=0):
    """Compact dataset of smooth random walks (OGBench layout: last two states terminal, last one invalid)."""
    rng = np.random.default_rng(seed)
    n = episodes * length
    observations = rng.normal(scale=0.1, size=(episodes, length, obs_dim)).cumsum(axis=1).reshape(n, obs_dim)
    actions = rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32)
    step = np.arange(n) % length  # index within the episode
    terminals = (step >= length - 2).astype(np.float32)
    valids = (step < length - 1).astype(np.float32)
    return GoalDataset(observations.astype(np.float32), actions, terminals, valids, source="synthetic")


@pytest.fixture
def walk_dataset_factory():
    """``random_walk_dataset(obs_dim, act_dim, episodes=8, length=40, seed=0)``."""
    return random_walk_dataset
