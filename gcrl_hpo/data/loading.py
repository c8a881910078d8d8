"""Loading OGBench datasets by name with OGBench's own loader, validating them, and making their environments.

The dataset directory comes from :mod:`gcrl_hpo.data.folder`. A missing file is downloaded by OGBench's downloader
when the network allows; otherwise the error names the missing file and the command that generates it.
"""

from __future__ import annotations

import os
import socket
import urllib.error
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.errors import DatasetMissingError, DatasetValidationError, UnknownDatasetError
from gcrl_hpo.data.folder import resolve_dataset_dir
from gcrl_hpo.data.names import DatasetName, parse_dataset_name
from gcrl_hpo.data.writer import dataset_paths

REQUIRED_KEYS = ("observations", "actions", "terminals")
DOWNLOAD_TIMEOUT_S = 10.0


@dataclass
class OfflineData:
    """A dataset's training and validation splits, as OGBench's loader returns them in compact form."""

    name: DatasetName
    train: GoalDataset
    val: GoalDataset
    train_path: Path
    val_path: Path

    def make_env(self, **env_kwargs):
        """A fresh evaluation environment for this dataset (see :func:`make_env`)."""
        return make_env(self.name, **env_kwargs)


def make_env(name: DatasetName | str, **env_kwargs):
    """The dataset's OGBench evaluation environment, made the way ``ogbench.make_env_and_datasets`` makes it."""
    import ogbench

    parsed = parse_dataset_name(name) if isinstance(name, str) else name
    return ogbench.make_env_and_datasets(parsed.name, env_only=True, **env_kwargs)


def env_observation_dim(name: DatasetName | str) -> int:
    """Observation size of the dataset's environment (builds the environment once)."""
    env = make_env(name)
    try:
        return int(np.prod(env.observation_space.shape))
    finally:
        env.close()


def _generate_hint(name: DatasetName, directory: Path) -> str:
    if name.family == "antmaze" and not name.visual:
        return (
            f"Generate it offline with `gcrl-hpo data generate {name.name} --episodes 1000 --processes 2 "
            f"--dataset-dir {directory}` (it collects with the ant expert: the shipped one, or one trained with "
            "`gcrl-hpo data expert train ant`), or go online so OGBench downloads it."
        )
    if name.generatable:
        return (
            f"Generate it offline with `gcrl-hpo data generate {name.name} --episodes 1000 --dataset-dir {directory}` "
            "(OGBench's size; fewer episodes make a smaller dataset), or go online so OGBench downloads it."
        )
    return (
        f"{name.family} datasets are collected with an expert policy that OGBench does not ship, so they cannot be "
        f"generated here: connect to the network so OGBench downloads them, or copy {name.name}.npz and "
        f"{name.name}-val.npz into {directory}."
    )


@contextmanager
def _socket_timeout(seconds: float):
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(seconds)
    try:
        yield
    finally:
        socket.setdefaulttimeout(previous)


def ensure_dataset_files(name: DatasetName, directory: Path, download: bool = True) -> tuple[Path, Path]:
    """Return the dataset's two file paths, downloading missing ones with OGBench's downloader if allowed.

    Raises:
        DatasetMissingError: a file is missing and the download is disabled or failed (no network, timeout).
    """
    paths = dataset_paths(directory, name.name)
    missing = [p for p in paths if not p.exists()]
    if not missing:
        return paths
    problem = "download disabled"
    if download:
        import ogbench

        try:
            with _socket_timeout(DOWNLOAD_TIMEOUT_S):
                ogbench.download_datasets([name.name], dataset_dir=str(directory))
            return paths
        except (urllib.error.URLError, OSError, TimeoutError) as exc:
            problem = f"download failed: {getattr(exc, 'reason', exc)}"
        finally:
            for path in paths:
                Path(f"{path}.tmp").unlink(missing_ok=True)
    missing = [p for p in paths if not p.exists()]
    listed = ", ".join(str(p) for p in missing)
    raise DatasetMissingError(f"dataset file(s) not found: {listed} ({problem}). {_generate_hint(name, directory)}")


def _raw_keys(path: Path) -> list[str]:
    try:
        with np.load(path, allow_pickle=False) as archive:
            return list(archive.files)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise DatasetValidationError(
            str(path), None, f"not a readable .npz archive ({exc}); delete it and regenerate or download it again"
        ) from exc


def validate_arrays(path: str, arrays: dict[str, np.ndarray], expected_obs_dim: int | None = None) -> None:
    """Check compact OGBench arrays; raise :class:`DatasetValidationError` naming the file and key.

    Checks: equal lengths, 2-D observations/actions, finite values, actions within [-1, 1], every trajectory ending
    with a terminal state and holding at least one transition, and the observation size against the environment's.
    """
    n = arrays["observations"].shape[0]
    for key in ("observations", "actions"):
        if arrays[key].ndim != 2:
            raise DatasetValidationError(path, key, f"expected a 2-D array [N, dim], got shape {arrays[key].shape}")
    for key in ("actions", "terminals", "valids"):
        if arrays[key].shape[0] != n:
            raise DatasetValidationError(
                path, key, f"length {arrays[key].shape[0]} does not match observations' length {n}"
            )
    if n < 2:
        raise DatasetValidationError(
            path, "observations", f"only {n} state(s); a dataset needs at least one transition"
        )
    for key in ("observations", "actions"):
        bad = ~np.isfinite(arrays[key])
        if bad.any():
            row = int(np.flatnonzero(bad.any(axis=1))[0])
            raise DatasetValidationError(path, key, f"non-finite value (NaN or inf) at index {row} of {n}")
    actions = arrays["actions"]
    outside = (actions < -1.0) | (actions > 1.0)
    if outside.any():
        row = int(np.flatnonzero(outside.any(axis=1))[0])
        raise DatasetValidationError(
            path,
            "actions",
            f"action outside [-1, 1] at index {row}: {actions[row].tolist()}; OGBench actions are clipped to [-1, 1]",
        )
    valids = arrays["valids"]
    if valids[-1] != 0:
        raise DatasetValidationError(
            path, "terminals", "the last state is not terminal: the final trajectory is cut off"
        )
    ends = np.flatnonzero(valids == 0)
    starts = np.concatenate([[0], ends[:-1] + 1])
    if np.any(ends - starts < 1):
        row = int(starts[np.flatnonzero(ends - starts < 1)[0]])
        raise DatasetValidationError(path, "terminals", f"trajectory starting at index {row} has no transition")
    if expected_obs_dim is not None and arrays["observations"].shape[1] != expected_obs_dim:
        raise DatasetValidationError(
            path,
            "observations",
            f"observation size {arrays['observations'].shape[1]} does not match the environment's {expected_obs_dim}; "
            "the file belongs to another dataset",
        )


def load_dataset_file(path: str | os.PathLike, expected_obs_dim: int | None = None) -> GoalDataset:
    """Load one ``.npz`` with OGBench's loader (compact form) and validate it.

    Raises:
        DatasetMissingError: the file does not exist.
        DatasetValidationError: unreadable file, missing key, or an array that breaks the format (see
            :func:`validate_arrays`).
    """
    from ogbench import load_dataset

    path = Path(path).expanduser()
    if not path.exists():
        raise DatasetMissingError(f"dataset file not found: {path}")
    keys = _raw_keys(path)
    for key in REQUIRED_KEYS:
        if key not in keys:
            raise DatasetValidationError(str(path), key, f"missing key (the file holds {sorted(keys)})")
    try:
        arrays = load_dataset(str(path), compact_dataset=True)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise DatasetValidationError(str(path), None, f"OGBench's loader could not read it ({exc})") from exc
    validate_arrays(str(path), arrays, expected_obs_dim)
    return GoalDataset(
        observations=arrays["observations"],
        actions=arrays["actions"],
        terminals=arrays["terminals"],
        valids=arrays["valids"],
        source=str(path),
    )


def load_offline_data(
    name: str, dataset_dir: str | os.PathLike | None = None, download: bool = True, check_env: bool = True
) -> OfflineData:
    """Load an OGBench dataset and its ``-val`` split by name from the dataset directory.

    Args:
        name: OGBench dataset name, e.g. ``pointmaze-medium-navigate-v0``.
        dataset_dir: where the ``.npz`` files live (default: see :func:`~gcrl_hpo.data.folder.default_dataset_dir`).
        download: let OGBench download missing files (needs the network; fails within seconds without it).
        check_env: compare the observation size with the evaluation environment's.
    """
    parsed = parse_dataset_name(name)
    if parsed.visual:
        raise UnknownDatasetError(
            f"{parsed.name} has image observations; gcrl-hpo trains state-based agents only. "
            f"Use the state-based dataset {parsed.name.removeprefix('visual-')}."
        )
    directory = resolve_dataset_dir(dataset_dir)
    train_path, val_path = ensure_dataset_files(parsed, directory, download=download)
    expected = env_observation_dim(parsed) if check_env else None
    return OfflineData(
        name=parsed,
        train=load_dataset_file(train_path, expected),
        val=load_dataset_file(val_path, expected),
        train_path=train_path,
        val_path=val_path,
    )
