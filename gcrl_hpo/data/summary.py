"""What ``gcrl-hpo data inspect`` shows: plain numbers about a dataset, computed without printing anything."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcrl_hpo.data.dataset import GoalDataset


@dataclass(frozen=True)
class DatasetSummary:
    """Sizes and ranges of one dataset split.

    ``states`` counts stored states (OGBench stores one more state than transitions per episode);
    ``transitions`` counts valid (s, a, s') starts. Ranges are ``[dim]`` arrays of per-dimension minima and maxima.
    """

    source: str
    states: int
    transitions: int
    episodes: int
    episode_length_min: int
    episode_length_mean: float
    episode_length_max: int
    obs_dim: int
    action_dim: int
    obs_min: np.ndarray
    obs_max: np.ndarray
    action_min: np.ndarray
    action_max: np.ndarray


def summarize(dataset: GoalDataset) -> DatasetSummary:
    lengths = dataset.episode_lengths()
    return DatasetSummary(
        source=dataset.source,
        states=dataset.num_states,
        transitions=dataset.num_transitions,
        episodes=int(lengths.size),
        episode_length_min=int(lengths.min()),
        episode_length_mean=float(lengths.mean()),
        episode_length_max=int(lengths.max()),
        obs_dim=dataset.obs_dim,
        action_dim=dataset.action_dim,
        obs_min=dataset.observations.min(axis=0),
        obs_max=dataset.observations.max(axis=0),
        action_min=dataset.actions.min(axis=0),
        action_max=dataset.actions.max(axis=0),
    )
