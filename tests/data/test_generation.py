"""Offline generation of OGBench datasets from OGBench's environments and oracles (short episodes keep this fast)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import ogbench
import pytest

import gcrl_hpo.data.generation as generation
import gcrl_hpo.data.writer as writer
from gcrl_hpo.data.errors import DatasetExistsError, GenerationUnsupportedError, UnknownDatasetError
from gcrl_hpo.data.generation import (
    GenerationResult,
    default_episode_steps,
    generate_dataset,
    validation_episode_count,
)
from gcrl_hpo.data.generation.manipspace import scene_episode_healthy
from gcrl_hpo.data.generation.maze import MazeCollector, cells_at_distance, free_cells, vertex_cells
from gcrl_hpo.data.names import parse_dataset_name

NAVIGATE = "pointmaze-medium-navigate-v0"
NAVIGATE_EPISODES = 3
NAVIGATE_STEPS = 101


def load_raw(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as file:
        return {key: file[key] for key in file.files}


def episode_lengths(terminals: np.ndarray) -> np.ndarray:
    ends = np.flatnonzero(terminals)
    return np.diff(np.concatenate([[-1], ends]))


@pytest.fixture(scope="module")
def navigate_run(tmp_path_factory) -> tuple[GenerationResult, list[tuple[int, int, int]]]:
    calls: list[tuple[int, int, int]] = []
    result = generate_dataset(
        NAVIGATE,
        NAVIGATE_EPISODES,
        tmp_path_factory.mktemp("navigate"),
        seed=0,
        max_episode_steps=NAVIGATE_STEPS,
        progress=lambda *args: calls.append(args),
    )
    return result, calls


# ---- pure helpers ------------------------------------------------------------------------------------------------


def test_default_episode_lengths_follow_ogbench():
    assert default_episode_steps("pointmaze-medium-navigate-v0") == 1001
    assert default_episode_steps("pointmaze-giant-stitch-v0") == 201
    assert default_episode_steps("cube-double-play-v0") == 1001
    assert default_episode_steps("puzzle-4x4-noisy-v0") == 1001
    assert default_episode_steps("scene-play-v0") == 1001


def test_validation_keeps_at_least_one_episode():
    assert [validation_episode_count(n) for n in (1, 9, 10, 25, 1000)] == [1, 1, 1, 2, 100]


def test_maze_cells():
    #  0 1 2 3 4
    maze_map = np.array(
        [
            [1, 1, 1, 1, 1],
            [1, 0, 0, 0, 1],  # (1, 2) is a horizontal hallway
            [1, 0, 1, 0, 1],  # (2, 1) and (2, 3) are vertical hallways
            [1, 0, 0, 0, 1],
            [1, 1, 1, 1, 1],
        ]
    )
    assert free_cells(maze_map) == [(1, 1), (1, 2), (1, 3), (2, 1), (2, 3), (3, 1), (3, 2), (3, 3)]
    assert vertex_cells(maze_map) == [(1, 1), (1, 3), (3, 1), (3, 3)]
    assert sorted(cells_at_distance(maze_map, (1, 1), 2)) == [(1, 3), (3, 1)]
    assert cells_at_distance(maze_map, (1, 1), 4) == [(3, 3)]
    assert cells_at_distance(maze_map, (1, 1), 5) == []


def test_scene_health_check():
    qpos = np.zeros((5, 25))
    qpos[:, 14:17] = [0.4, 0.0, 0.02]
    assert scene_episode_healthy(qpos)
    behind = qpos.copy()
    behind[3, 15] = 0.29
    assert not scene_episode_healthy(behind)
    in_drawer = qpos.copy()
    in_drawer[2, 15:17] = [-0.31, 0.07]
    assert scene_episode_healthy(in_drawer)
    in_drawer[2, 16] = 0.02
    assert not scene_episode_healthy(in_drawer)


# ---- unsupported and invalid requests ----------------------------------------------------------------------------


# antmaze is generated with the ant expert (tests/data/test_antmaze_generation.py covers its refusal without one).
@pytest.mark.parametrize("name", ["humanoidmaze-medium-stitch-v0", "antsoccer-arena-navigate-v0"])
def test_expert_policy_datasets_are_refused(tmp_path, name):
    with pytest.raises(GenerationUnsupportedError, match="expert locomotion policy") as error:
        generate_dataset(name, 1, tmp_path)
    assert "download" in str(error.value)
    assert list(tmp_path.iterdir()) == []


def test_visual_datasets_are_refused(tmp_path):
    with pytest.raises(GenerationUnsupportedError, match="64x64"):
        generate_dataset("visual-cube-single-play-v0", 1, tmp_path)


def test_unknown_name_and_bad_arguments(tmp_path):
    with pytest.raises(UnknownDatasetError):
        generate_dataset("pointmaze-medium-navigat-v0", 1, tmp_path)
    with pytest.raises(ValueError, match="episodes"):
        generate_dataset(NAVIGATE, 0, tmp_path)
    with pytest.raises(ValueError, match="max_episode_steps"):
        generate_dataset(NAVIGATE, 1, tmp_path, max_episode_steps=1)
    with pytest.raises(ValueError, match="seed"):
        generate_dataset(NAVIGATE, 1, tmp_path, seed=-1)
    assert list(tmp_path.iterdir()) == []


# ---- pointmaze ---------------------------------------------------------------------------------------------------


def test_navigate_files_have_ogbench_format(navigate_run):
    result, _ = navigate_run
    assert result.train_path.name == f"{NAVIGATE}.npz" and result.val_path.name == f"{NAVIGATE}-val.npz"
    assert (result.train_episodes, result.val_episodes) == (NAVIGATE_EPISODES, 1)
    assert (result.train_states, result.val_states) == (NAVIGATE_EPISODES * NAVIGATE_STEPS, NAVIGATE_STEPS)
    for path, episodes in ((result.train_path, NAVIGATE_EPISODES), (result.val_path, 1)):
        raw = load_raw(path)
        assert set(raw) == {"observations", "actions", "terminals", "qpos", "qvel"}
        assert raw["observations"].dtype == np.float32 and raw["observations"].shape == (episodes * NAVIGATE_STEPS, 2)
        assert raw["actions"].dtype == np.float32 and raw["actions"].shape == (episodes * NAVIGATE_STEPS, 2)
        assert raw["terminals"].dtype == bool
        assert raw["qpos"].dtype == np.float32 and raw["qvel"].dtype == np.float32
        assert np.all(np.abs(raw["actions"]) <= 1.0)
        assert episode_lengths(raw["terminals"]).tolist() == [NAVIGATE_STEPS] * episodes
        assert raw["terminals"].sum() == episodes  # terminal exactly at each episode's last state
        np.testing.assert_array_equal(raw["observations"], raw["qpos"])  # the point's observation is its position

        loaded = ogbench.load_dataset(str(path), compact_dataset=True)
        assert loaded["observations"].shape == (episodes * NAVIGATE_STEPS, 2)
        assert loaded["valids"].sum() == episodes * (NAVIGATE_STEPS - 1)


def test_navigate_point_moves_towards_goals(navigate_run):
    result, _ = navigate_run
    xy = load_raw(result.train_path)["observations"].reshape(NAVIGATE_EPISODES, NAVIGATE_STEPS, 2)
    step_lengths = np.linalg.norm(np.diff(xy, axis=1), axis=-1)
    assert np.all(step_lengths <= 0.2 * np.sqrt(2) + 1e-5)  # the point moves at most 0.2 per action unit and axis
    assert np.all(step_lengths.mean(axis=1) > 0.05)
    # Noisy but directed: over 100 steps the point gets far from where it started (a maze cell is 4 units wide).
    displacement = np.linalg.norm(xy - xy[:, :1], axis=-1).max(axis=1)
    assert np.all(displacement > 4.0)
    # Different episodes start in different places.
    assert len({tuple(np.round(start, 3)) for start in xy[:, 0]}) == NAVIGATE_EPISODES


def test_navigate_oracle_reaches_goals():
    np.random.seed(0)
    collector = MazeCollector(parse_dataset_name(NAVIGATE), 1001, seed=0, rng=np.random.default_rng(0))
    try:
        steps = collector.collect()
    finally:
        collector.close()
    assert len(steps["observations"]) == 1001 and steps["terminals"][-1] and not any(steps["terminals"][:-1])
    assert collector.goals_reached >= 3  # about one goal per 100 steps in the medium maze


def test_progress_reports_every_episode(navigate_run):
    _, calls = navigate_run
    total = NAVIGATE_EPISODES + 1
    assert calls == [(i, total, i * NAVIGATE_STEPS) for i in range(1, total + 1)]


def test_same_seed_same_arrays_other_seed_other_arrays(navigate_run, tmp_path):
    result, _ = navigate_run
    saved_global_state = np.random.get_state()
    np.random.seed(12345)  # generation must not depend on (or change) the caller's global RNG
    before = np.random.get_state()
    again = generate_dataset(NAVIGATE, NAVIGATE_EPISODES, tmp_path / "a", seed=0, max_episode_steps=NAVIGATE_STEPS)
    after = np.random.get_state()
    np.random.set_state(saved_global_state)
    assert before[0] == after[0] and np.array_equal(before[1], after[1]) and before[2:] == after[2:]

    for first, second in ((result.train_path, again.train_path), (result.val_path, again.val_path)):
        a, b = load_raw(first), load_raw(second)
        assert set(a) == set(b)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)

    other = generate_dataset(NAVIGATE, NAVIGATE_EPISODES, tmp_path / "b", seed=1, max_episode_steps=NAVIGATE_STEPS)
    assert not np.array_equal(load_raw(result.train_path)["observations"], load_raw(other.train_path)["observations"])
    assert not np.array_equal(load_raw(result.train_path)["actions"], load_raw(other.train_path)["actions"])


def test_stitch_uses_short_default_episodes(tmp_path):
    result = generate_dataset("pointmaze-medium-stitch-v0", 2, tmp_path, seed=3)
    raw = load_raw(result.train_path)
    assert episode_lengths(raw["terminals"]).tolist() == [201, 201]
    xy = raw["observations"].reshape(2, 201, 2)
    # The goal is 4 cells (16 units of path) away: the point travels, but stays within reach of that goal.
    displacement = np.linalg.norm(xy - xy[:, :1], axis=-1).max(axis=1)
    assert np.all(displacement > 4.0) and np.all(displacement < 4 * 4 + 4)


def test_generation_registers_ogbench_environments_itself(tmp_path):
    """In a fresh interpreter nothing has imported ogbench (which registers the environments) before generation."""
    script = (
        "import sys\n"
        "from gcrl_hpo.data.generation import generate_dataset\n"
        f"generate_dataset({NAVIGATE!r}, 1, sys.argv[1], max_episode_steps=5)\n"
    )
    completed = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr
    assert (tmp_path / f"{NAVIGATE}.npz").exists()


# ---- overwriting and interruptions -------------------------------------------------------------------------------


def test_existing_files_are_refused_before_collecting(tmp_path):
    train_path, val_path = writer.dataset_paths(tmp_path, NAVIGATE)
    train_path.write_bytes(b"old train")
    val_path.write_bytes(b"old val")
    stamps = (train_path.stat().st_mtime_ns, val_path.stat().st_mtime_ns)
    calls = []
    with pytest.raises(DatasetExistsError, match="--force"):
        generate_dataset(NAVIGATE, 1, tmp_path, max_episode_steps=11, progress=lambda *args: calls.append(args))
    assert calls == []  # refused before any episode was collected
    assert train_path.read_bytes() == b"old train" and val_path.read_bytes() == b"old val"
    assert (train_path.stat().st_mtime_ns, val_path.stat().st_mtime_ns) == stamps

    result = generate_dataset(NAVIGATE, 1, tmp_path, max_episode_steps=11, force=True)
    assert ogbench.load_dataset(str(result.train_path), compact_dataset=True)["observations"].shape == (11, 2)
    assert ogbench.load_dataset(str(result.val_path), compact_dataset=True)["observations"].shape == (11, 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{NAVIGATE}-val.npz", f"{NAVIGATE}.npz"]


def test_interrupted_collection_leaves_no_files(tmp_path):
    def interrupt_after_first_episode(done: int, total: int, steps: int) -> None:
        raise KeyboardInterrupt

    saved = np.random.get_state()
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(NAVIGATE, 2, tmp_path / "data", max_episode_steps=11, progress=interrupt_after_first_episode)
    assert not (tmp_path / "data").exists() or list((tmp_path / "data").iterdir()) == []
    assert np.array_equal(np.random.get_state()[1], saved[1])  # the global RNG is restored on the way out


def test_interrupted_writing_leaves_no_half_pair(tmp_path, monkeypatch):
    real_write = writer.write_npz_atomic
    written: list[Path] = []

    def write_then_interrupt(path: Path, arrays) -> None:
        if written:  # the validation file is written first; interrupt while writing the training file
            raise KeyboardInterrupt
        real_write(path, arrays)
        written.append(path)

    monkeypatch.setattr(writer, "write_npz_atomic", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(NAVIGATE, 1, tmp_path, max_episode_steps=11)
    assert written == [writer.dataset_paths(tmp_path, NAVIGATE)[1]]
    assert list(tmp_path.iterdir()) == []  # neither final file nor any *.partial


class ScriptedCollector:
    """Stands in for a real collector: returns 3-state episodes, or ``None`` (a discarded episode) where scripted."""

    def __init__(self, discard_pattern: list[bool]):
        self._discard_pattern = iter(discard_pattern)
        self.closed = False

    def collect(self) -> dict[str, list[np.ndarray]] | None:
        if next(self._discard_pattern, False):
            return None
        return {
            "observations": [np.zeros(2)] * 3,
            "actions": [np.zeros(2)] * 3,
            "terminals": [False, False, True],
            "qpos": [np.zeros(2)] * 3,
            "qvel": [np.zeros(2)] * 3,
        }

    def close(self) -> None:
        self.closed = True


def test_discarded_episodes_are_recollected(tmp_path, monkeypatch):
    collector = ScriptedCollector([True, False, True, True, False])
    monkeypatch.setattr(generation, "_make_collector", lambda *args: collector)
    calls = []
    result = generate_dataset(NAVIGATE, 1, tmp_path, progress=lambda *args: calls.append(args))
    assert calls == [(1, 2, 3), (2, 2, 6)]  # only kept episodes count
    assert (result.train_states, result.val_states) == (3, 3) and collector.closed


def test_endless_discards_stop_without_files(tmp_path, monkeypatch):
    collector = ScriptedCollector([True] * generation.MAX_CONSECUTIVE_DISCARDS)
    monkeypatch.setattr(generation, "_make_collector", lambda *args: collector)
    with pytest.raises(RuntimeError, match="health check"):
        generate_dataset(NAVIGATE, 1, tmp_path)
    assert collector.closed and list(tmp_path.iterdir()) == []


# ---- manipspace --------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cube_single_play(tmp_path):
    steps = 60
    result = generate_dataset("cube-single-play-v0", 1, tmp_path, seed=0, max_episode_steps=steps)
    env = gymnasium.make("cube-single-v0")
    obs_dim = env.observation_space.shape[0]
    env.close()
    for path in (result.train_path, result.val_path):
        raw = load_raw(path)
        assert set(raw) == {"observations", "actions", "terminals", "qpos", "qvel"}
        assert raw["observations"].shape == (steps, obs_dim) and raw["observations"].dtype == np.float32
        assert raw["actions"].shape == (steps, 5) and np.all(np.abs(raw["actions"]) <= 1.0)
        assert episode_lengths(raw["terminals"]).tolist() == [steps]
        assert np.all(np.isfinite(raw["observations"]))
        assert np.abs(np.diff(raw["qpos"][:, :6], axis=0)).max() > 1e-3  # the arm moves
        loaded = ogbench.load_dataset(str(path), compact_dataset=True)
        assert loaded["observations"].shape == (steps, obs_dim)
    train, val = load_raw(result.train_path), load_raw(result.val_path)
    assert not np.array_equal(train["observations"][0], val["observations"][0])


@pytest.mark.slow
def test_puzzle_noisy_stores_button_states(tmp_path):
    steps = 30
    result = generate_dataset("puzzle-3x3-noisy-v0", 1, tmp_path, seed=0, max_episode_steps=steps)
    raw = load_raw(result.train_path)
    assert raw["button_states"].dtype == np.int64 and raw["button_states"].shape == (steps, 9)
    assert set(np.unique(raw["button_states"])) <= {0, 1}
    assert ogbench.load_dataset(str(result.train_path), compact_dataset=True, add_info=True)["button_states"].shape == (
        steps,
        9,
    )
