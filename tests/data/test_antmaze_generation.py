"""AntMaze generation with an ant expert (here a tiny randomly initialised SAC actor; short episodes keep it fast)."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import ogbench
import pytest

import gcrl_hpo.data.generation as generation
from gcrl_hpo.agents.sac import SAC, SACConfig
from gcrl_hpo.data.errors import GenerationUnsupportedError
from gcrl_hpo.data.generation import check_generatable, default_episode_steps, generate_dataset
from gcrl_hpo.data.generation.antmaze import AntMazeCollector, episode_blocks, load_ant_expert
from gcrl_hpo.data.generation.maze import cells_at_distance
from gcrl_hpo.data.loading import load_dataset_file
from gcrl_hpo.data.names import parse_dataset_name
from gcrl_hpo.expert.policy import TRAIN_COMMAND, ExpertError, save_expert

NAVIGATE = "antmaze-medium-navigate-v0"
STEPS = 25


@pytest.fixture(scope="module")
def expert(tmp_path_factory) -> Path:
    """An ant expert file from a tiny randomly initialised SAC actor."""
    config = SACConfig(actor_hidden=(16, 16), critic_hidden=(16, 16))
    agent = SAC(config, 29, 8)
    params = agent.layout.init([0])
    params[:, agent.layout.group_slice("actor")] *= 4  # actions well away from 0
    views = agent.actor_layout.unpack(params[:, agent.layout.group_slice("actor")])
    path = tmp_path_factory.mktemp("expert") / "ant.safetensors"
    metadata = {"robot": "ant", "obs_dim": 29, "action_dim": 8, "sac_config": config.to_dict()}
    save_expert(path, {name: view[0].numpy() for name, view in views.items()}, metadata)
    return path


@pytest.fixture(scope="module")
def navigate_one_process(expert, tmp_path_factory):
    directory = tmp_path_factory.mktemp("p1")
    calls = []
    result = generate_dataset(
        NAVIGATE,
        2,
        directory,
        seed=5,
        max_episode_steps=STEPS,
        expert=expert,
        progress=lambda *args: calls.append(args),
    )
    return result, calls


def load_raw(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as file:
        return {key: file[key] for key in file.files}


def test_ogbench_reads_the_files_with_the_right_shapes_and_keys(navigate_one_process):
    result, calls = navigate_one_process
    assert (result.train_episodes, result.val_episodes) == (2, 1)
    assert calls == [(1, 3, STEPS), (2, 3, 2 * STEPS), (3, 3, 3 * STEPS)]
    for path, episodes in ((result.train_path, 2), (result.val_path, 1)):
        raw = load_raw(path)
        assert set(raw) == {"observations", "actions", "terminals", "qpos", "qvel"}
        states = episodes * STEPS
        assert raw["observations"].shape == (states, 29) and raw["observations"].dtype == np.float32
        assert raw["actions"].shape == (states, 8) and np.all(np.abs(raw["actions"]) <= 1)
        assert raw["qpos"].shape == (states, 15) and raw["qvel"].shape == (states, 14)
        assert np.flatnonzero(raw["terminals"]).tolist() == [STEPS * (e + 1) - 1 for e in range(episodes)]
        np.testing.assert_array_equal(raw["observations"], np.concatenate([raw["qpos"], raw["qvel"]], axis=1))
        dataset = ogbench.load_dataset(str(path), add_info=True)
        assert dataset["observations"].shape == (episodes * (STEPS - 1), 29)
        assert dataset["next_observations"].shape == (episodes * (STEPS - 1), 29)
        assert dataset["qpos"].shape[1] == 15 and dataset["qvel"].shape[1] == 14
        load_dataset_file(path, 29)  # our own validation on load


def test_one_and_two_processes_write_the_same_arrays(navigate_one_process, expert, tmp_path):
    result, _ = navigate_one_process
    two = generate_dataset(NAVIGATE, 2, tmp_path / "p2", seed=5, max_episode_steps=STEPS, expert=expert, processes=2)
    for path_one, path_two in ((result.train_path, two.train_path), (result.val_path, two.val_path)):
        one_arrays, two_arrays = load_raw(path_one), load_raw(path_two)
        for key in one_arrays:
            np.testing.assert_array_equal(one_arrays[key], two_arrays[key], err_msg=key)
    other = generate_dataset(NAVIGATE, 2, tmp_path / "s6", seed=6, max_episode_steps=STEPS, expert=expert)
    assert not np.array_equal(load_raw(other.train_path)["qpos"], load_raw(result.train_path)["qpos"])


def test_an_episode_depends_only_on_the_seed_and_its_index(expert):
    collector = AntMazeCollector(parse_dataset_name(NAVIGATE), 12, load_ant_expert(expert))
    saved = np.random.get_state()
    try:
        third = collector.collect(2, seed=9)
        collector.collect(0, seed=9)
        again = collector.collect(2, seed=9)
    finally:
        collector.close()
        np.random.set_state(saved)
    for key in third:
        np.testing.assert_array_equal(third[key], again[key])
    assert episode_blocks(7, 3) == [range(0, 2), range(2, 5), range(5, 7)]
    assert episode_blocks(2, 8) == [range(0, 1), range(1, 2)]


def test_the_oracle_direction_points_to_the_mazes_subgoal(expert):
    collector = AntMazeCollector(parse_dataset_name("antmaze-large-navigate-v0"), 10, load_ant_expert(expert))
    maze = collector._maze
    try:
        collector.env.reset(seed=0, options=dict(task_info=dict(init_ij=(1, 1), goal_ij=(7, 10))))
        for xy in ([0.3, -0.2], [4.1, 0.2], [0.0, 8.2], [0.1, 7.9]):  # cached and uncached cell pairs alike
            maze.set_xy(np.array(xy))
            subgoal, _ = maze.get_oracle_subgoal(maze.get_xy(), maze.cur_goal_xy)
            expected = (subgoal - maze.get_xy()) / (np.linalg.norm(subgoal - maze.get_xy()) + 1e-6)
            np.testing.assert_allclose(collector.oracle_direction(), expected)
    finally:
        collector.close()


def test_stitch_goals_are_four_cells_away_and_types_have_ogbench_lengths(expert):
    collector = AntMazeCollector(parse_dataset_name("antmaze-medium-stitch-v0"), 10, load_ant_expert(expert))
    try:
        rng = np.random.default_rng(0)
        for _ in range(20):
            init_ij, goal_ij = collector._sample_task(rng)
            assert goal_ij in cells_at_distance(collector._maze_map, init_ij, 4)
    finally:
        collector.close()
    assert default_episode_steps("antmaze-medium-navigate-v0") == 1001
    assert default_episode_steps("antmaze-large-stitch-v0") == 201
    assert default_episode_steps("antmaze-teleport-explore-v0") == 501
    assert default_episode_steps("antmaze-giant-navigate-v0") == 2001


@pytest.mark.parametrize("name", ["antmaze-teleport-explore-v0", "antmaze-giant-stitch-v0"])
def test_explore_and_stitch_in_other_mazes(name, expert, tmp_path):
    result = generate_dataset(name, 1, tmp_path, seed=0, max_episode_steps=12, expert=expert)
    raw = load_raw(result.train_path)
    assert raw["observations"].shape == (12, 29) and raw["qpos"].shape == (12, 15)


def test_without_an_expert_generation_refuses_and_says_how_to_get_one(tmp_path, monkeypatch):
    missing = tmp_path / "nowhere" / "ant.safetensors"
    monkeypatch.setattr(generation, "default_expert_path", lambda robot="ant": missing)
    for expert in (None, tmp_path / "given.safetensors"):
        with pytest.raises(GenerationUnsupportedError) as error:
            generate_dataset(NAVIGATE, 1, tmp_path / "data", expert=expert)
        message = str(error.value)
        assert TRAIN_COMMAND in message and "--expert" in message and "download" in message
    assert not (tmp_path / "data").exists()
    with pytest.raises(GenerationUnsupportedError, match="40M"):
        check_generatable("humanoidmaze-medium-navigate-v0")
    with pytest.raises(GenerationUnsupportedError, match="antball"):
        check_generatable("antsoccer-arena-navigate-v0")
    with pytest.raises(GenerationUnsupportedError, match="64x64"):
        check_generatable("visual-antmaze-medium-navigate-v0")
    with pytest.raises(GenerationUnsupportedError, match="antmaze datasets only"):
        generate_dataset("pointmaze-medium-navigate-v0", 1, tmp_path / "data", processes=2)


def test_a_tampered_expert_is_refused_before_anything_is_written(expert, tmp_path):
    data = bytearray(expert.read_bytes())
    data[-1] ^= 0x10
    tampered = tmp_path / "ant.safetensors"
    tampered.write_bytes(bytes(data))
    with pytest.raises(ExpertError, match="sha256"):
        generate_dataset(NAVIGATE, 1, tmp_path / "data", expert=tampered, processes=2)
    assert not (tmp_path / "data").exists()


def test_the_generate_command_with_an_expert_and_processes(expert, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    script = str(Path(sys.executable).with_name("gcrl-hpo"))
    args = [script, "data", "generate", NAVIGATE, "--episodes", "2", "--max-episode-steps", "10"]
    args += ["--dataset-dir", str(tmp_path), "--processes", "2"]
    result = subprocess.run([*args, "--expert", str(expert)], capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "steps/s" in result.stdout and (tmp_path / f"{NAVIGATE}-val.npz").exists()
    missing = subprocess.run(
        [*args, "--force", "--expert", str(tmp_path / "none.safetensors")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert missing.returncode == 2 and TRAIN_COMMAND in missing.stderr and "Traceback" not in missing.stderr


class RecordingExpert:
    """Wraps the expert and records what it is asked and answers."""

    def __init__(self, expert):
        self.expert, self.inputs, self.outputs = expert, [], []

    def actions(self, observations: np.ndarray) -> np.ndarray:
        actions = self.expert.actions(observations)
        self.inputs.append(observations[0].copy())
        self.outputs.append(actions[0])
        return actions


def test_the_expert_sees_the_ant_state_without_xy_and_the_direction_and_its_action_gets_noise(expert):
    collector = AntMazeCollector(parse_dataset_name(NAVIGATE), 300, load_ant_expert(expert))
    recording = collector._expert = RecordingExpert(collector._expert)
    saved = np.random.get_state()
    try:
        episode = collector.collect(0, seed=1)
    finally:
        collector.close()
        np.random.set_state(saved)
    inputs, outputs = np.array(recording.inputs), np.array(recording.outputs)
    np.testing.assert_allclose(inputs[:, :27], episode["observations"][:, 2:], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(inputs[:, 27:], axis=1), 1.0, atol=1e-5)
    residual = episode["actions"] - outputs
    central = np.abs(outputs) < 0.5  # where clipping to [-1, 1] (2.5 σ away) hardly truncates the noise
    assert central.sum() > 300 and np.abs(outputs).max() > 0.5
    assert abs(residual[central].std() - 0.2) < 0.02 and abs(residual[central].mean()) < 0.02


def test_an_interrupt_stops_every_process_and_writes_nothing(expert, tmp_path):
    def interrupt(done: int, total: int, steps: int) -> None:
        raise KeyboardInterrupt

    saved = np.random.get_state()
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(NAVIGATE, 4, tmp_path, max_episode_steps=40, expert=expert, processes=2, progress=interrupt)
    assert list(tmp_path.iterdir()) == [] and multiprocessing.active_children() == []
    assert np.array_equal(np.random.get_state()[1], saved[1])


def test_oracle_direction_points_at_the_bfs_subgoal_and_is_cached():
    import gymnasium

    from gcrl_hpo.data.generation.antmaze import oracle_direction

    env = gymnasium.make("antmaze-medium-v0")
    try:
        maze = env.unwrapped
        env.reset(seed=0, options=dict(task_id=2))
        xy, goal = maze.get_xy(), maze.cur_goal_xy
        subgoal = maze.get_oracle_subgoal(xy, goal)[0]
        cache: dict = {}
        direction = oracle_direction(maze, cache)
        np.testing.assert_allclose(direction, (subgoal - xy) / (np.linalg.norm(subgoal - xy) + 1e-6))
        assert np.linalg.norm(direction) == pytest.approx(1.0, abs=1e-5) and len(cache) == 1
    finally:
        env.close()


def test_expert_evaluate_runs_the_navigate_controller_per_task(expert):
    from typer.testing import CliRunner

    from gcrl_hpo.cli.app import app

    result = CliRunner().invoke(
        app,
        ["data", "expert", "evaluate", "antmaze-medium-v0", "--expert", str(expert), "--episodes", "1"]
        + ["--max-episode-steps", "5"],
        env={"COLUMNS": "200", "MUJOCO_GL": "egl"},
    )
    assert result.exit_code == 0, result.output
    # Five steps cannot reach any task's goal from its start cell: every task's rate is 0.
    row = next(line for line in result.output.splitlines() if "antmaze-medium-v0" in line and "0.00" in line)
    assert row.count("0.00") == 6


def test_a_seeded_reset_gives_the_same_start_and_goal_whatever_numpy_drew_before():
    import gymnasium

    from gcrl_hpo.data.generation.antmaze import seeded_reset

    env = gymnasium.make("antmaze-medium-v0")
    try:
        first = seeded_reset(env, 1003, 2)
        goal = np.array(env.unwrapped.cur_goal_xy)
        np.random.seed(12345)  # another draw of the global generator in between
        again = seeded_reset(env, 1003, 2)
        assert np.array_equal(first, again) and np.array_equal(goal, env.unwrapped.cur_goal_xy)
        # The reset seed alone does not pin the start: OGBench's jitter draws from NumPy's global generator.
        np.random.seed(1)
        ob_a, _ = env.reset(seed=1003, options=dict(task_id=2))
        np.random.seed(2)
        ob_b, _ = env.reset(seed=1003, options=dict(task_id=2))
        assert not np.array_equal(ob_a, ob_b)
    finally:
        env.close()
