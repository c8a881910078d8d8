"""AntMaze data collection with a SAC ant expert and OGBench's BFS oracle (``navigate``, ``stitch``, ``explore``).

The procedure of OGBench's ``data_gen_scripts/generate_locomaze.py`` for the ant:

- every episode starts in a uniformly random free cell; ``navigate`` and ``explore`` draw the goal from the *vertex*
  cells (free cells that are not straight hallways), ``stitch`` from the cells exactly 4 BFS steps away;
- ``navigate`` and ``stitch``: the expert is steered by the unit direction from the ant's xy to the oracle subgoal
  (the maze's own ``get_oracle_subgoal``, the next cell on the BFS path to the goal); ``navigate`` draws a new vertex
  goal each time one is reached; ``explore``: a random unit direction, redrawn every 10 steps;
- the expert sees the ant's state without xy (27) followed by that direction (2) and acts at temperature 0
  (``tanh(μ)``); Gaussian noise (σ 0.2, explore 1.0) is added and the action clipped to [−1, 1];
- stored per step: the environment's observation (29: qpos and qvel), the action, ``terminals`` (True on an
  episode's last state) and the simulator state ``qpos`` (15) / ``qvel`` (14) before the action.

Determinism and processes: episode ``e`` of a run with seed ``s`` draws everything from ``SeedSequence(s, (2, e))``:
its cells, noise and directions (a NumPy generator), the maze's reset seed (the ant's initial-state noise), its
action space's seed (the maze reset's few random steps) and a seed for the global ``np.random`` (the maze's position
jitter, goal jitter and teleports). Episodes do not depend on one another, so ``processes`` workers each collecting a
contiguous block of episodes write the same arrays as one process.
"""

from __future__ import annotations

import multiprocessing
import queue as queue_module
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import ogbench  # noqa: F401  (importing ogbench registers its gymnasium environments)

from gcrl_hpo.data.generation.maze import Cell, cells_at_distance, free_cells, vertex_cells
from gcrl_hpo.data.generation.steps import record_step
from gcrl_hpo.data.names import DatasetName, parse_dataset_name
from gcrl_hpo.expert.policy import ExpertPolicy, load_expert

#: Gaussian action noise per dataset type (OGBench's ``--noise``: 0.2 by default, 1.0 for explore).
ACTION_NOISE = {"navigate": 0.2, "stitch": 0.2, "explore": 1.0}
STITCH_DISTANCE = 4
#: ``explore`` redraws its random direction every this many steps.
EXPLORE_DIRECTION_STEPS = 10
#: Episodes of every run derive their seeds from ``SeedSequence(seed, spawn_key=(_ANTMAZE_STREAM, episode))``.
_ANTMAZE_STREAM = 2
#: The ant expert's input: ant state without xy (27) + unit direction (2); its action: the ant's 8 motors.
EXPERT_OBS_DIM = 29
EXPERT_ACTION_DIM = 8

EpisodeArrays = dict[str, np.ndarray]


def episode_streams(seed: int, episode: int) -> tuple[np.random.Generator, int, int, int]:
    """Episode ``episode``'s ``(generator, reset seed, action-space seed, global np.random seed)``."""
    root = np.random.SeedSequence(seed, spawn_key=(_ANTMAZE_STREAM, episode))
    own, seeds = root.spawn(2)
    reset_seed, space_seed, global_seed = (int(s) for s in seeds.generate_state(3))
    return np.random.default_rng(own), reset_seed, space_seed, global_seed


def load_ant_expert(path: str | Path) -> ExpertPolicy:
    """Load and verify the ant expert at ``path`` (an ant policy with observation 29 and action 8)."""
    return load_expert(path, robot="ant", obs_dim=EXPERT_OBS_DIM, action_dim=EXPERT_ACTION_DIM)


def oracle_direction(maze, cache: dict[tuple[Cell, Cell], np.ndarray]) -> np.ndarray:
    """The unit vector ``[2]`` from the ant's xy to ``maze``'s oracle subgoal (the next cell of the BFS path to its
    current goal). ``get_oracle_subgoal`` depends only on the (ant cell, goal cell) pair, so ``cache`` keeps it."""
    xy = maze.get_xy()
    goal_xy = maze.cur_goal_xy
    key = (maze.xy_to_ij(xy), maze.xy_to_ij(goal_xy))
    subgoal_xy = cache.get(key)
    if subgoal_xy is None:
        subgoal_xy = cache[key] = maze.get_oracle_subgoal(xy, goal_xy)[0]
    offset = subgoal_xy - xy
    return offset / (np.linalg.norm(offset) + 1e-6)


def seeded_reset(env: Any, seed: int, task_id: int) -> np.ndarray:
    """Reset an OGBench maze env to evaluation task ``task_id`` reproducibly: ``seed`` seeds the env's reset and
    NumPy's global generator, from which OGBench's maze draws the start and goal jitter (the global state is put back
    by :func:`evaluate_navigate_controller`). Returns the first observation."""
    np.random.seed(seed)
    ob, _ = env.reset(seed=seed, options=dict(task_id=task_id))
    return ob


def evaluate_navigate_controller(
    env_name: str,
    expert: ExpertPolicy,
    episodes_per_task: int = 10,
    seed: int = 0,
    max_episode_steps: int | None = None,
    on_episode: Callable[[int, int, bool], None] | None = None,
) -> dict[int, float]:
    """Success rate per evaluation task of the navigate controller: the expert steered by the oracle subgoal direction,
    without noise, on an antmaze env's 5 tasks (``reset(options=dict(task_id=k))``, success = ``info['success']``
    at the episode's last step, the env ending at the goal as OGBench's evaluation does).

    Episode ``e`` of task ``k`` is seeded ``seed + 1000 k + e`` (:func:`seeded_reset`): the same seed gives the same
    numbers. ``on_episode(task, episode, success)`` after every episode. Returns ``{task_id: success rate}``.
    """
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    env = gymnasium.make(env_name, **kwargs)
    maze = env.unwrapped
    cache: dict[tuple[Cell, Cell], np.ndarray] = {}
    rates: dict[int, float] = {}
    global_rng = np.random.get_state()
    try:
        for task in range(1, 6):
            successes = 0
            for episode in range(episodes_per_task):
                ob = seeded_reset(env, seed + 1000 * task + episode, task)
                done, success = False, False
                while not done:
                    expert_ob = np.concatenate([maze.get_ob(ob_type="states")[2:], oracle_direction(maze, cache)])
                    ob, _, terminated, truncated, info = env.step(expert.actions(expert_ob[None])[0])
                    done = bool(terminated or truncated)
                    success = bool(info["success"])
                successes += success
                if on_episode is not None:
                    on_episode(task, episode, success)
            rates[task] = successes / episodes_per_task
    finally:
        np.random.set_state(global_rng)
        env.close()
    return rates


class AntMazeCollector:
    """Collects antmaze episodes of one dataset with an ant expert; one instance per process.

    Args:
        dataset: an ``antmaze-<size>-<navigate|stitch|explore>-v0`` name.
        episode_steps: states per episode (the time limit).
        expert: the verified ant expert.
    """

    def __init__(self, dataset: DatasetName, episode_steps: int, expert: ExpertPolicy):
        if dataset.family != "antmaze" or dataset.visual or dataset.dataset_type not in ACTION_NOISE:
            raise ValueError(f"AntMazeCollector collects state-based antmaze data, not {dataset.name}")
        self.env = gymnasium.make(dataset.env_name, terminate_at_goal=False, max_episode_steps=episode_steps)
        self._maze = self.env.unwrapped
        if self.env.action_space.shape != (expert.action_dim,):
            shape = self.env.action_space.shape
            raise ValueError(f"{dataset.env_name} has actions {shape}, the expert {expert.action_dim}")
        self._expert = expert
        self._dataset_type = dataset.dataset_type
        self._noise = ACTION_NOISE[dataset.dataset_type]
        self._maze_map = np.asarray(self._maze.maze_map)
        self._all_cells = free_cells(self._maze_map)
        self._vertex_cells = vertex_cells(self._maze_map)
        # get_oracle_subgoal is a pure function of the start and goal cells; its BFS runs once per pair here.
        self._subgoals: dict[tuple[Cell, Cell], np.ndarray] = {}
        self.goals_reached = 0  # navigate goals reached so far (each one is replaced by a new goal)

    def _choose(self, rng: np.random.Generator, cells: list[Cell]) -> Cell:
        return cells[int(rng.integers(len(cells)))]

    def _sample_task(self, rng: np.random.Generator) -> tuple[Cell, Cell]:
        init_ij = self._choose(rng, self._all_cells)
        if self._dataset_type != "stitch":
            return init_ij, self._choose(rng, self._vertex_cells)
        candidates = cells_at_distance(self._maze_map, init_ij, STITCH_DISTANCE)
        return init_ij, self._choose(rng, candidates) if candidates else init_ij

    def _set_goal(self, goal_ij: Cell) -> None:
        self._maze.set_goal(goal_ij=goal_ij)
        # OGBench's set_goal(goal_ij=...) writes its unused goal_xy argument (None -> NaN) into the target marker;
        # put the marker on the actual goal. It is a visual-only geom and does not change the simulation.
        self._maze.model.geom("target").pos[:2] = self._maze.cur_goal_xy

    def oracle_direction(self) -> np.ndarray:
        """The unit vector ``[2]`` from the ant's xy to the maze's oracle subgoal for the current goal."""
        return oracle_direction(self._maze, self._subgoals)

    def collect(self, episode: int, seed: int) -> EpisodeArrays:
        """Episode ``episode`` of the run with ``seed`` as arrays (``observations[t]`` is the state before
        ``actions[t]``); it depends on nothing else. Seeds the global ``np.random`` (the caller restores it)."""
        rng, reset_seed, space_seed, global_seed = episode_streams(seed, episode)
        np.random.seed(global_seed)
        self._maze.action_space.seed(space_seed)
        init_ij, goal_ij = self._sample_task(rng)
        ob, _ = self.env.reset(seed=reset_seed, options=dict(task_info=dict(init_ij=init_ij, goal_ij=goal_ij)))
        steps: dict[str, list[np.ndarray]] = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel")}
        direction = np.zeros(2)
        done = False
        step = 0
        while not done:
            if self._dataset_type == "explore":
                if step % EXPLORE_DIRECTION_STEPS == 0:
                    direction = rng.standard_normal(2)
                    direction = direction / (np.linalg.norm(direction) + 1e-6)
            else:
                direction = self.oracle_direction()
            expert_ob = np.concatenate([self._maze.get_ob(ob_type="states")[2:], direction])
            action = self._expert.actions(expert_ob[None])[0]
            action = np.clip(action + rng.normal(0.0, self._noise, size=action.shape), -1.0, 1.0)
            next_ob, _, terminated, truncated, info = self.env.step(action)
            done = bool(terminated or truncated)
            if info["success"] and self._dataset_type == "navigate":
                self.goals_reached += 1
                self._set_goal(self._choose(rng, self._vertex_cells))
            record_step(steps, ob, action, done, info)
            ob = next_ob
            step += 1
        return {
            key: np.asarray(values, dtype=bool if key == "terminals" else np.float32) for key, values in steps.items()
        }

    def close(self) -> None:
        self.env.close()


def episode_blocks(total_episodes: int, processes: int) -> list[range]:
    """Contiguous, near-equal blocks of ``range(total_episodes)``, one per process (no empty block)."""
    count = max(1, min(processes, total_episodes))
    bounds = np.linspace(0, total_episodes, count + 1).round().astype(int)
    return [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _collect_block(
    dataset: DatasetName,
    episodes: range,
    episode_steps: int,
    seed: int,
    expert_path: Path,
    on_episode: Callable[[EpisodeArrays], None],
) -> list[EpisodeArrays]:
    saved = np.random.get_state()
    collector = AntMazeCollector(dataset, episode_steps, load_ant_expert(expert_path))
    try:
        collected = []
        for episode in episodes:
            collected.append(collector.collect(episode, seed))
            on_episode(collected[-1])
        return collected
    finally:
        collector.close()
        np.random.set_state(saved)


def _worker(block: int, name: str, episodes: range, episode_steps: int, seed: int, expert_path: str, results) -> None:
    """A generation process: collect one block, report every episode's length, then send the block."""
    try:
        collected = _collect_block(
            parse_dataset_name(name),
            episodes,
            episode_steps,
            seed,
            Path(expert_path),
            lambda arrays: results.put(("episode", block, len(arrays["terminals"]))),
        )
        results.put(("done", block, collected))
    except BaseException:  # noqa: BLE001  (reported to the parent, which raises)
        results.put(("error", block, traceback.format_exc()))


def collect_antmaze_episodes(
    dataset: DatasetName,
    total_episodes: int,
    episode_steps: int,
    seed: int,
    expert_path: str | Path,
    processes: int = 1,
    progress: Callable[[int, int, int], None] | None = None,
) -> list[EpisodeArrays]:
    """Episodes ``0 … total_episodes − 1`` of ``dataset`` (in order), collected by ``processes`` processes.

    ``progress(done_episodes, total_episodes, total_steps)`` is called after every episode. With one process the
    collection runs here; otherwise in spawned processes, each with a contiguous block, and any failure or interrupt
    stops them all. (Spawned processes import the caller's main module: a script that calls this with several
    processes needs the usual ``if __name__ == "__main__":`` guard.)
    """
    expert_path = Path(expert_path)
    load_ant_expert(expert_path)  # verified before any process starts
    blocks = episode_blocks(total_episodes, processes)
    done_episodes = 0
    done_steps = 0

    def count(steps: int) -> None:
        nonlocal done_episodes, done_steps
        done_episodes += 1
        done_steps += steps
        if progress is not None:
            progress(done_episodes, total_episodes, done_steps)

    if len(blocks) == 1:
        return _collect_block(
            dataset, blocks[0], episode_steps, seed, expert_path, lambda arrays: count(len(arrays["terminals"]))
        )

    return _collect_in_processes(dataset, blocks, episode_steps, seed, expert_path, count)


def _collect_in_processes(dataset, blocks, episode_steps, seed, expert_path, count) -> list[EpisodeArrays]:
    """The blocks' episodes, each block in a spawned process; ``count(steps)`` after every episode. Any failure, a
    process that dies or an interrupt stops them all (and nothing is returned)."""
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    workers = [
        context.Process(
            target=_worker,
            args=(index, dataset.name, block, episode_steps, seed, str(expert_path), results),
            daemon=True,
        )
        for index, block in enumerate(blocks)
    ]
    collected: dict[int, list[EpisodeArrays]] = {}
    try:
        for worker in workers:
            worker.start()
        while len(collected) < len(workers):
            try:
                kind, block, payload = results.get(timeout=1.0)
            except queue_module.Empty:
                _raise_if_one_died(dataset, workers, collected)
                continue
            if kind == "episode":
                count(payload)
            elif kind == "done":
                collected[block] = payload
            else:
                raise RuntimeError(
                    f"{dataset.name}: generation process {block} failed; nothing was written:\n{payload}"
                )
    finally:
        _stop(workers, results)
    return [episode for index in range(len(blocks)) for episode in collected[index]]


def _raise_if_one_died(dataset, workers, collected) -> None:
    """``RuntimeError`` naming the first process that exited with an error before handing in its block."""
    dead = [
        (index, worker.exitcode)
        for index, worker in enumerate(workers)
        if index not in collected and worker.exitcode not in (None, 0)
    ]
    if dead:
        raise RuntimeError(
            f"{dataset.name}: generation process {dead[0][0]} died (exit code {dead[0][1]}); nothing was written"
        ) from None


def _stop(workers, results) -> None:
    """Terminate the processes still running, join all that started, close the queue."""
    for worker in workers:
        if worker.pid is None:  # never started
            continue
        if worker.is_alive():
            worker.terminate()
        worker.join()
    results.close()
