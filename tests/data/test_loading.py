"""Loading by name with OGBench's loader, validation errors, and the missing-file path."""

from __future__ import annotations

import re
import time
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from gcrl_hpo.data.dataset import GoalDataset, trajectory_ends
from gcrl_hpo.data.errors import DatasetMissingError, DatasetValidationError, UnknownDatasetError
from gcrl_hpo.data.loading import load_dataset_file, load_offline_data
from gcrl_hpo.data.names import KNOWN_DATASETS, parse_dataset_name

NAME = "pointmaze-medium-navigate-v0"  # observation and action size 2


def raw_episodes(lengths: list[int], obs_dim: int = 2, act_dim: int = 2, seed: int = 0) -> dict[str, np.ndarray]:
    """Arrays in OGBench's file format: every episode stores its states, the last one terminal."""
    rng = np.random.default_rng(seed)
    total = sum(lengths)
    terminals = np.zeros(total, dtype=bool)
    terminals[np.cumsum(lengths) - 1] = True
    return {
        "observations": rng.normal(size=(total, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(total, act_dim)).astype(np.float32),
        "terminals": terminals,
    }


def write_pair(directory: Path, train: dict, val: dict | None = None, name: str = NAME) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(directory / f"{name}.npz", **train)
    np.savez_compressed(directory / f"{name}-val.npz", **(val if val is not None else raw_episodes([5])))


def test_every_known_name_maps_to_a_registered_ogbench_environment():
    import ogbench  # noqa: F401  (registers the environments)

    for name in KNOWN_DATASETS.values():
        assert gymnasium.spec(name.env_name) is not None, name


def test_unknown_name_suggests_close_matches():
    with pytest.raises(UnknownDatasetError, match="antmaze-large-navigate-v0"):
        parse_dataset_name("antmaze-larg-navigate-v0")


def test_load_by_name_gives_compact_arrays(tmp_path):
    write_pair(tmp_path, raw_episodes([4, 6]))
    data = load_offline_data(NAME, dataset_dir=tmp_path, download=False)
    train = data.train
    assert train.num_states == 10
    # OGBench's compact form: last state of each episode invalid, last two terminal.
    np.testing.assert_array_equal(train.valids, [1, 1, 1, 0, 1, 1, 1, 1, 1, 0])
    np.testing.assert_array_equal(train.terminals, [0, 0, 1, 1, 0, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(train.valid_indices, [0, 1, 2, 4, 5, 6, 7, 8])
    np.testing.assert_array_equal(train.trajectory_end, [2, 2, 2, 3, 8, 8, 8, 8, 8, 9])
    np.testing.assert_array_equal(train.episode_lengths(), [4, 6])
    assert data.val.num_states == 5
    env = data.make_env()
    assert env.observation_space.shape == (2,)
    env.close()


def test_dataset_dir_from_environment_variable(tmp_path, monkeypatch):
    write_pair(tmp_path, raw_episodes([3]))
    monkeypatch.setenv("GCRL_HPO_DATASET_DIR", str(tmp_path))
    assert load_offline_data(NAME, download=False).train.num_states == 3


def test_trajectory_ends_on_hand_example():
    terminals = np.array([0, 1, 1, 0, 0, 1, 1], dtype=np.float32)
    np.testing.assert_array_equal(trajectory_ends(terminals), [1, 1, 2, 5, 5, 5, 6])


def test_missing_file_fails_fast_naming_the_file_and_the_generate_command(tmp_path, monkeypatch):
    import ogbench.utils

    # The real OGBench downloader runs against a closed local port, so the failure is the same with or without network.
    monkeypatch.setattr(ogbench.utils, "DATASET_URL", "http://127.0.0.1:9/ogbench")
    start = time.perf_counter()
    with pytest.raises(DatasetMissingError) as excinfo:
        load_offline_data(NAME, dataset_dir=tmp_path)
    assert time.perf_counter() - start < 15
    message = str(excinfo.value)
    assert f"{NAME}.npz" in message and "download failed" in message
    assert f"gcrl-hpo data generate {NAME}" in message
    assert not list(tmp_path.iterdir()), "a failed download must not leave partial files"


def test_missing_antmaze_file_names_the_generate_command_and_the_expert(tmp_path):
    with pytest.raises(DatasetMissingError, match="gcrl-hpo data generate antmaze-large-navigate-v0") as err:
        load_offline_data("antmaze-large-navigate-v0", dataset_dir=tmp_path, download=False)
    assert "gcrl-hpo data expert train ant" in str(err.value)


def test_missing_humanoidmaze_file_says_it_cannot_be_generated(tmp_path):
    with pytest.raises(DatasetMissingError, match="expert policy"):
        load_offline_data("humanoidmaze-medium-navigate-v0", dataset_dir=tmp_path, download=False)


def test_visual_dataset_is_refused(tmp_path):
    with pytest.raises(UnknownDatasetError, match="state-based"):
        load_offline_data("visual-cube-single-play-v0", dataset_dir=tmp_path, download=False)


def test_corrupt_file_is_named(tmp_path):
    write_pair(tmp_path, raw_episodes([4]))
    (tmp_path / f"{NAME}.npz").write_bytes(b"this is not a zip archive")
    with pytest.raises(DatasetValidationError, match=f"{NAME}.npz.*not a readable .npz"):
        load_offline_data(NAME, dataset_dir=tmp_path, download=False)


@pytest.mark.parametrize(
    ("corrupt", "key", "fragment"),
    [
        (lambda a: a.pop("actions"), "actions", "missing key"),
        (lambda a: a.update(actions=a["actions"][:-1]), "actions", "does not match"),
        (lambda a: a["observations"].__setitem__((3, 1), np.nan), "observations", "non-finite value.*index 3"),
        (lambda a: a["actions"].__setitem__((2, 0), 1.5), "actions", r"outside \[-1, 1\] at index 2"),
        (lambda a: a.update(observations=np.zeros((10, 3), np.float32)), "observations", "environment's 2"),
        (lambda a: a["terminals"].__setitem__(-1, False), "terminals", "cut off"),
    ],
)
def test_validation_names_file_and_key(tmp_path, corrupt, key, fragment):
    arrays = raw_episodes([4, 6])
    corrupt(arrays)
    write_pair(tmp_path, arrays)
    with pytest.raises(DatasetValidationError) as excinfo:
        load_offline_data(NAME, dataset_dir=tmp_path, download=False)
    assert excinfo.value.key == key
    assert excinfo.value.path.endswith(f"{NAME}.npz")
    assert re.search(fragment, str(excinfo.value)), str(excinfo.value)


def test_load_dataset_file_without_environment_check(tmp_path):
    arrays = raw_episodes([3, 3], obs_dim=5)
    path = tmp_path / "custom.npz"
    np.savez_compressed(path, **arrays)
    dataset = load_dataset_file(path)
    assert isinstance(dataset, GoalDataset) and dataset.obs_dim == 5 and dataset.num_transitions == 4
