"""The tiny landscape specs the orchestration, storage and CLI tests train: GCIVL with 8×8 networks on the shared
tiny ``pointmaze-medium-navigate-v0`` dataset (``dataset_dir`` of ``tests/conftest.py``), a few configurations and
steps; and a phase study with enqueued configurations, for the storage tests of the trial queue. Import it as
``from factories import tiny_spec`` (``tests/`` is on the import path of every test module)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.distributions import FloatDistribution

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.landscape.spec import LandscapeSpec, spec_from_dict
from gcrl_hpo.storage import schema

NAME = "pointmaze-medium-navigate-v0"


def tiny_spec_dict(
    dataset_dir: Path | str,
    name: str = "tiny",
    *,
    size: int = 4,
    seeds: int = 2,
    steps: Sequence[int] = (10, 20),
    phases: Mapping[str, Any] | None = None,
    members: int = 4,
    max_episode_steps: int = 30,
    diagnostics: Mapping[str, Any] | None = None,
    worker: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The spec as the dict a TOML file would give: ``phases`` replaces ``steps``; ``worker`` adds to
    ``members_per_worker``; ``diagnostics`` (default: the spec's probe) sets the probe."""
    data: dict[str, Any] = {
        "name": name,
        "agent": "gcivl",
        "dataset": NAME,
        "dataset_dir": str(dataset_dir),
        "seeds": seeds,
        "design": {"size": size},
        "phases": dict(phases) if phases else {"steps": list(steps)},
        "evaluation": {"episodes_per_task": 1, "max_episode_steps": max_episode_steps},
        "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
        "worker": {"members_per_worker": members, **(worker or {})},
    }
    if diagnostics is not None:
        data["diagnostics"] = dict(diagnostics)
    return data


def tiny_spec(dataset_dir: Path | str, name: str = "tiny", **fields: Any) -> LandscapeSpec:
    """:func:`tiny_spec_dict` validated into a :class:`~gcrl_hpo.landscape.spec.LandscapeSpec`."""
    return spec_from_dict(tiny_spec_dict(dataset_dir, name, **fields))


#: The distributions of the trials :func:`enqueue_configs` enqueues.
QUEUE_DISTRIBUTIONS = {
    "learning_rate": FloatDistribution(1e-6, 1e-2, log=True),
    "awr_temperature": FloatDistribution(0.0, 30.0),
}


def enqueue_configs(study: optuna.Study, count: int, seeds: tuple[int, ...] = (0, 1)) -> None:
    """Enqueue configurations 0 … count − 1 (distinct η and α) as WAITING trials of ``study``, as a manager does."""
    for k in range(count):
        params = {"learning_rate": 10 ** (-6 + 4 * (k + 0.5) / count), "awr_temperature": 30.0 * k / count}
        schema.enqueue_config(study, k, params, QUEUE_DISTRIBUTIONS, seeds)


def phase_study(storage: optuna.storages.BaseStorage, name: str = "land/phase-1") -> optuna.Study:
    """A new maximising study named ``name`` (a phase study of landscape ``land`` by default) in ``storage``."""
    return optuna.create_study(storage=storage, study_name=name, direction="maximize")


def separated_dataset(episodes: int = 10, length: int = 100, obs_dim: int = 3, seed: int = 0) -> GoalDataset:
    """Compact random walks (OGBench's terminals/valids), each shifted far from the others: a random goal is almost
    always off the anchor's trajectory."""
    rng = np.random.default_rng(seed)
    walks = np.cumsum(rng.normal(scale=0.1, size=(episodes, length, obs_dim)), axis=1)
    walks += 100.0 * np.arange(episodes)[:, None, None]
    actions = np.clip(rng.normal(size=(episodes * length, 2)), -1, 1).astype(np.float32)
    last = np.zeros((episodes, length), dtype=np.float32)
    last[:, -1] = 1
    last = last.reshape(-1)
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1.0).astype(np.float32)
    observations = walks.reshape(-1, obs_dim).astype(np.float32)
    return GoalDataset(observations, actions, terminals, 1.0 - last, source="separated")
