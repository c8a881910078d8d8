"""The data a plan measures on: the spec's dataset files, synthetic data of a dataset's sizes, the evaluation env's
sizes, and the bytes a dataset's arrays take."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.names import DatasetName
from gcrl_hpo.landscape.spec import LandscapeSpec

__all__ = [
    "SYNTHETIC_EPISODE_STATES",
    "SYNTHETIC_STATES",
    "dataset_bytes",
    "dataset_files_missing",
    "env_info",
    "synthetic_goal_dataset",
]

#: States of a synthetic training dataset (OGBench's standard datasets hold 1M states), of episodes of this length.
SYNTHETIC_STATES = 1_000_000
SYNTHETIC_EPISODE_STATES = 1001


def dataset_files_missing(spec: LandscapeSpec) -> list[Path]:
    """The spec's dataset files (``NAME.npz``, ``NAME-val.npz``) that are not in its dataset folder."""
    from gcrl_hpo.data.folder import resolve_dataset_dir
    from gcrl_hpo.data.writer import dataset_paths

    return [p for p in dataset_paths(resolve_dataset_dir(spec.dataset_dir), spec.dataset) if not p.exists()]


def synthetic_goal_dataset(
    obs_dim: int, action_dim: int, states: int = SYNTHETIC_STATES, episode_states: int = SYNTHETIC_EPISODE_STATES
) -> GoalDataset:
    """Random observations and actions in OGBench's compact layout (episodes of ``episode_states`` states).

    Training cost does not depend on the values, only on the sizes (and the table size on the sampler's gathers)."""
    episode_states = max(2, min(episode_states, states))
    episodes = max(1, states // episode_states)
    n = episodes * episode_states
    rng = np.random.default_rng(0)
    last = np.zeros(n, np.float32)
    last[episode_states - 1 :: episode_states] = 1
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1).astype(np.float32)
    return GoalDataset(
        rng.standard_normal((n, obs_dim), dtype=np.float32),
        rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
        terminals,
        1 - last,
        source="synthetic",
    )


def dataset_bytes(dataset: GoalDataset) -> int:
    """Bytes of the dataset's arrays (observations, actions, flags and index tables)."""
    arrays = (
        dataset.observations,
        dataset.actions,
        dataset.terminals,
        dataset.valids,
        dataset.valid_indices,
        dataset.trajectory_end,
    )
    return int(sum(a.nbytes for a in arrays))


def env_info(name: DatasetName) -> tuple[int, int, int]:
    """(observation size, action size, time limit) of the dataset's evaluation env."""
    from gcrl_hpo.data.loading import make_env

    env = make_env(name)
    try:
        limit = env.spec.max_episode_steps if env.spec is not None else None
        return int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape)), int(limit or 1000)
    finally:
        env.close()
