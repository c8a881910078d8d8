"""Shared test fixtures: synthetic compact datasets (fast, no simulator)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from gcrl_hpo.data.dataset import GoalDataset

os.environ.setdefault("MUJOCO_GL", "egl")


def synthetic_goal_dataset(
    obs_dim: int = 4, action_dim: int = 2, episodes: int = 4, length: int = 50, seed: int = 0
) -> GoalDataset:
    """A compact-form dataset of random-walk trajectories (OGBench's terminals/valids conventions)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(scale=0.1, size=(episodes, length, obs_dim)).astype(np.float32)
    observations = np.cumsum(steps, axis=1).reshape(-1, obs_dim)
    actions = np.clip(rng.normal(size=(episodes * length, action_dim)), -1, 1).astype(np.float32)
    last = np.zeros((episodes, length), dtype=np.float32)
    last[:, -1] = 1
    last = last.reshape(-1)
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1.0).astype(np.float32)
    return GoalDataset(observations, actions, terminals, 1.0 - last, source="synthetic")


@pytest.fixture
def goal_dataset_factory():
    return synthetic_goal_dataset
