"""Generate OGBench datasets offline from OGBench's own environments and scripted oracles.

This reimplements the collection procedure of OGBench's data-generation scripts for the families whose data comes from
oracles shipped in the ``ogbench`` package: pointmaze (``navigate``, ``stitch``) and manipspace (cube, scene, puzzle;
``play``, ``noisy``), and for antmaze (``navigate``, ``stitch``, ``explore``), whose oracle steers a SAC ant expert
that OGBench does not ship: ``gcrl-hpo data expert train ant`` trains it (:mod:`gcrl_hpo.expert`) and
:mod:`gcrl_hpo.data.generation.antmaze` collects with it. The files have OGBench's format, so
``ogbench.load_dataset`` reads them:

- ``observations`` ``[S, obs_dim]`` float32, ``actions`` ``[S, act_dim]`` float32, ``terminals`` ``[S]`` bool (True on
  the last stored state of every episode), ``qpos`` ``[S, nq]`` / ``qvel`` ``[S, nv]`` float32 (the simulator state of
  each stored observation) and, for scene and puzzle, ``button_states`` ``[S, num_buttons]`` int64;
- every episode stores exactly ``max_episode_steps`` states (``S = episodes * max_episode_steps``).

The validation file holds ``max(1, episodes // 10)`` further episodes of the same stream (OGBench uses
``episodes // 10``; we keep at least one so that ``-val.npz`` is never empty).

Determinism: the same ``(name, episodes, seed, max_episode_steps)`` (and, for antmaze, the same expert) gives identical
arrays. OGBench's environments and oracles draw from ``env.np_random`` (seeded by the first ``reset``) and from the
*global* ``np.random``; generation seeds the latter with ``seed`` and restores its previous state afterwards. Our own
choices use a separate generator derived from ``seed``. Antmaze episodes are seeded one by one from ``(seed, episode)``
instead, so that several processes (``processes``) write the same arrays as one.
"""

from __future__ import annotations

import numbers
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gcrl_hpo.data.errors import GenerationUnsupportedError
from gcrl_hpo.data.names import EXPERT_POLICY_FAMILIES, ORACLE_FAMILIES, DatasetName, parse_dataset_name
from gcrl_hpo.data.writer import dataset_paths, refuse_overwrite, write_dataset_pair
from gcrl_hpo.expert.policy import TRAIN_COMMAND, default_expert_path

if TYPE_CHECKING:
    from gcrl_hpo.data.generation.manipspace import ManipspaceCollector
    from gcrl_hpo.data.generation.maze import MazeCollector

__all__ = [
    "GenerationResult",
    "ProgressCallback",
    "check_generatable",
    "default_episode_steps",
    "expert_path",
    "generate_dataset",
    "validation_episode_count",
]

ProgressCallback = Callable[[int, int, int], None]
"""``progress(done_episodes, total_episodes, total_steps)``, called after every collected episode (train and val)."""

# OGBench's default episode length per dataset type (states stored per episode).
DEFAULT_EPISODE_STEPS = {"navigate": 1001, "stitch": 201, "play": 1001, "noisy": 1001, "explore": 501}
# OGBench's antmaze-giant-navigate has 2001-step episodes (data_gen_scripts/commands.sh).
ANTMAZE_GIANT_NAVIGATE_STEPS = 2001
# Array dtypes of OGBench's dataset files.
ARRAY_DTYPES = {
    "observations": np.float32,
    "actions": np.float32,
    "terminals": bool,
    "qpos": np.float32,
    "qvel": np.float32,
    "button_states": np.int64,
}
# Scene episodes that fail the health check are re-collected; this many failures in a row means something is broken.
MAX_CONSECUTIVE_DISCARDS = 100

# Independent streams derived from the user's seed, so that our generator never mirrors env.np_random (which gymnasium
# derives from the same seed).
_OWN_STREAM = 1


@dataclass(frozen=True)
class GenerationResult:
    """What :func:`generate_dataset` wrote.

    Attributes:
        train_path / val_path: the ``<name>.npz`` and ``<name>-val.npz`` files.
        train_episodes / val_episodes: episodes in each file.
        train_states / val_states: stored states (rows) in each file.
        seconds: wall-clock time of collection and writing.
    """

    train_path: Path
    val_path: Path
    train_episodes: int
    val_episodes: int
    train_states: int
    val_states: int
    seconds: float


def validation_episode_count(train_episodes: int) -> int:
    """Validation episodes for ``train_episodes`` training ones: ``max(1, train_episodes // 10)``."""
    return max(1, train_episodes // 10)


def expert_path(expert: str | os.PathLike | None = None) -> Path:
    """The ant expert of antmaze generation: ``expert``, else the shipped ``gcrl_hpo/expert/assets/ant.safetensors``."""
    return default_expert_path("ant") if expert is None else Path(expert).expanduser()


def _refuse_other_experts(dataset: DatasetName) -> None:
    needs = {
        "humanoidmaze": (
            "a humanoid expert (OGBench: SAC on online-humanoid-xy-v0 for 40M env steps, one update every 4 steps, "
            "1024-wide LayerNorm critics with mean-Q), which `gcrl-hpo data expert train` does not train yet"
        ),
        "antsoccer": (
            "the ant expert plus an ant-ball dribbling expert (OGBench: SAC on online-antball-v0 for 12M env steps, "
            "LayerNorm critics) and OGBench's antsoccer collection script, which `gcrl-hpo data expert train` does not "
            "provide yet"
        ),
    }
    raise GenerationUnsupportedError(
        f"{dataset.name} cannot be generated offline: OGBench collects {dataset.family} datasets with a trained expert "
        f"locomotion policy that the ogbench package does not ship; it needs {needs[dataset.family]}. Get the "
        f"official files instead: with network access OGBench downloads {dataset.name}.npz and "
        f"{dataset.name}-val.npz into the dataset directory automatically, or copy them there yourself."
    )


def check_generatable(name: str, expert: str | os.PathLike | None = None) -> DatasetName:
    """Parse ``name``; raise :class:`GenerationUnsupportedError`, saying why and what to do, if not generatable.

    An antmaze dataset needs the ant expert file: ``expert``, else the shipped default (:func:`expert_path`); only
    its presence is checked here, its checksum when generation loads it.
    """
    dataset = parse_dataset_name(name)
    if dataset.visual:
        raise GenerationUnsupportedError(
            f"{name} cannot be generated here: visual datasets need a 64x64 camera image rendered for every state, "
            f"which this project does not need or support. Generate the state-based "
            f"{name.removeprefix('visual-')} instead, or download the official files (OGBench does it automatically "
            f"with network access)."
        )
    if dataset.family == "antmaze":
        path = expert_path(expert)
        if not path.is_file():
            given = "the expert given with --expert" if expert is not None else "the shipped ant expert"
            raise GenerationUnsupportedError(
                f"{name} needs an ant expert locomotion policy (OGBench collects antmaze data with a SAC ant expert "
                f"that the ogbench package does not ship), and {given} is not there: {path}. Train it with "
                f"`{TRAIN_COMMAND}` (it writes {default_expert_path('ant')}), or pass `--expert PATH` to a trained "
                f"expert; or download the official files (with network access OGBench downloads {name}.npz and "
                f"{name}-val.npz automatically)."
            )
        return dataset
    if dataset.family in EXPERT_POLICY_FAMILIES:
        _refuse_other_experts(dataset)
    if dataset.family not in ORACLE_FAMILIES or dataset.dataset_type not in DEFAULT_EPISODE_STEPS:
        raise GenerationUnsupportedError(
            f"{name} cannot be generated offline: only pointmaze navigate/stitch, antmaze (with the ant expert) and "
            f"cube/scene/puzzle play/noisy datasets can. Download the official files instead."
        )
    return dataset


def _episode_steps(dataset: DatasetName) -> int:
    if dataset.family == "antmaze" and dataset.size == "giant" and dataset.dataset_type == "navigate":
        return ANTMAZE_GIANT_NAVIGATE_STEPS
    return DEFAULT_EPISODE_STEPS[dataset.dataset_type]


def default_episode_steps(name: str) -> int:
    """OGBench's episode length for ``name``: 1001 (navigate, play, noisy), 201 (stitch), 501 (explore), 2001
    (antmaze-giant-navigate). Raises for datasets that cannot be generated at all (not for a missing ant expert)."""
    dataset = parse_dataset_name(name)
    if dataset.family != "antmaze" or dataset.visual:
        check_generatable(name)
    return _episode_steps(dataset)


def _checked_int(what: str, value: object, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    if value < minimum or (maximum is not None and value > maximum):
        bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{what} must be {bounds}, got {value!r}")
    return int(value)


@contextmanager
def _seeded_global_numpy(seed: int) -> Iterator[None]:
    """Seed the global ``np.random`` (which OGBench's environments and oracles use) and restore it afterwards."""
    saved_state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved_state)


def _episode_arrays(steps: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.asarray(values, dtype=ARRAY_DTYPES[key]) for key, values in steps.items()}


def _concatenate(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.concatenate([episode[key] for episode in episodes]) for key in episodes[0]}


def _file_identity(path: Path) -> tuple[int, int] | None:
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_ino, stat.st_mtime_ns


def _write_pair_or_nothing(
    dataset_dir: str | os.PathLike,
    name: str,
    train: dict[str, np.ndarray],
    val: dict[str, np.ndarray],
    force: bool,
) -> tuple[Path, Path]:
    """:func:`write_dataset_pair` that never leaves half a pair: if it fails after writing one file, remove both.

    With ``force``, old files survive a failure before anything was replaced; once the new validation file has
    replaced the old one, the old training file is removed too rather than left beside a validation file of another run.
    """
    paths = dataset_paths(dataset_dir, name)
    before = {path: _file_identity(path) for path in paths}
    try:
        return write_dataset_pair(dataset_dir, name, train, val, force=force)
    except BaseException:
        if any(_file_identity(path) != before[path] for path in paths):
            for path in paths:
                path.unlink(missing_ok=True)
        raise


def _make_collector(
    dataset: DatasetName, episode_steps: int, seed: int, rng: np.random.Generator
) -> MazeCollector | ManipspaceCollector:
    # Imported here so that importing this package does not load MuJoCo or dm_control.
    if dataset.family == "pointmaze":
        from gcrl_hpo.data.generation.maze import MazeCollector

        return MazeCollector(dataset, episode_steps, seed, rng)
    from gcrl_hpo.data.generation.manipspace import ManipspaceCollector

    return ManipspaceCollector(dataset, episode_steps, seed, rng)


def _collect_with_oracle(
    name: str,
    dataset: DatasetName,
    total_episodes: int,
    episode_steps: int,
    seed: int,
    progress: ProgressCallback | None,
) -> list[dict[str, np.ndarray]]:
    """Pointmaze and manipspace: one collector, one random stream, episodes one after another."""
    collected: list[dict[str, np.ndarray]] = []
    total_steps = 0
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_OWN_STREAM,)))
    with _seeded_global_numpy(seed):
        collector = _make_collector(dataset, episode_steps, seed, rng)
        try:
            discarded_in_a_row = 0
            while len(collected) < total_episodes:
                steps = collector.collect()
                if steps is None:
                    discarded_in_a_row += 1
                    if discarded_in_a_row >= MAX_CONSECUTIVE_DISCARDS:
                        raise RuntimeError(
                            f"{name}: {discarded_in_a_row} episodes in a row failed the health check; "
                            f"the simulation looks broken, so generation stopped without writing anything."
                        )
                    continue
                discarded_in_a_row = 0
                episode = _episode_arrays(steps)
                collected.append(episode)
                total_steps += len(episode["terminals"])
                if progress is not None:
                    progress(len(collected), total_episodes, total_steps)
        finally:
            collector.close()
    return collected


def generate_dataset(
    name: str,
    episodes: int,
    dataset_dir: str | os.PathLike,
    seed: int = 0,
    force: bool = False,
    max_episode_steps: int | None = None,
    progress: ProgressCallback | None = None,
    expert: str | os.PathLike | None = None,
    processes: int = 1,
) -> GenerationResult:
    """Collect ``episodes`` training and ``max(1, episodes // 10)`` validation episodes of ``name`` and write them.

    Args:
        name: an OGBench dataset name, e.g. ``pointmaze-medium-navigate-v0`` or ``cube-single-play-v0``.
        episodes: training episodes (>= 1).
        dataset_dir: folder for ``<name>.npz`` and ``<name>-val.npz`` (created if missing).
        seed: seeds everything random (0 <= seed < 2**32).
        force: replace existing files instead of raising :class:`DatasetExistsError`.
        max_episode_steps: states per episode (>= 2); default OGBench's (:func:`default_episode_steps`).
        progress: called as ``progress(done_episodes, total_episodes, total_steps)`` after every episode.
        expert: antmaze only: the ant expert file (default: the shipped one, :func:`expert_path`).
        processes: antmaze only: collect in this many processes (the arrays do not depend on it).

    Raises:
        UnknownDatasetError: ``name`` is not an OGBench dataset.
        GenerationUnsupportedError: the dataset needs an expert policy that is not here, or rendering
            (:func:`check_generatable`); ``processes > 1`` for a dataset other than antmaze.
        ExpertError: the ant expert file is corrupt or not an ant expert.
        DatasetExistsError: a file exists and ``force`` is not set (checked before anything is collected).

    Nothing is ever left under the final file names if generation is interrupted (exceptions, KeyboardInterrupt).
    """
    started = time.perf_counter()
    dataset = check_generatable(name, expert)
    episodes = _checked_int("episodes", episodes, 1)
    seed = _checked_int("seed", seed, 0, 2**32 - 1)
    processes = _checked_int("processes", processes, 1)
    if processes > 1 and dataset.family != "antmaze":
        raise GenerationUnsupportedError(
            f"{name}: several processes (--processes {processes}) are supported for antmaze datasets only; other "
            f"datasets are one random stream and are collected in one process."
        )
    if max_episode_steps is None:
        episode_steps = _episode_steps(dataset)
    else:
        episode_steps = _checked_int("max_episode_steps", max_episode_steps, 2)
    refuse_overwrite(dataset_paths(dataset_dir, name), force)

    val_episodes = validation_episode_count(episodes)
    total_episodes = episodes + val_episodes
    if dataset.family == "antmaze":
        from gcrl_hpo.data.generation.antmaze import collect_antmaze_episodes

        collected = collect_antmaze_episodes(
            dataset, total_episodes, episode_steps, seed, expert_path(expert), processes, progress
        )
    else:
        collected = _collect_with_oracle(name, dataset, total_episodes, episode_steps, seed, progress)

    train, val = _concatenate(collected[:episodes]), _concatenate(collected[episodes:])
    train_path, val_path = _write_pair_or_nothing(dataset_dir, name, train, val, force)
    return GenerationResult(
        train_path=train_path,
        val_path=val_path,
        train_episodes=episodes,
        val_episodes=val_episodes,
        train_states=int(train["terminals"].shape[0]),
        val_states=int(val["terminals"].shape[0]),
        seconds=time.perf_counter() - started,
    )
