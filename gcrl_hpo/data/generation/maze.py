"""Pointmaze data collection with OGBench's BFS oracle (the ``navigate`` and ``stitch`` dataset types).

Every episode starts in a uniformly random free cell. ``navigate`` heads for a random *vertex* cell (a free cell that is
not a straight hallway) and draws a new one each time it arrives; ``stitch`` heads for a cell exactly
:data:`STITCH_DISTANCE` BFS steps away, so the dataset holds short segments that a learner must stitch together. The
oracle action is the unit vector towards the next cell on the BFS path plus Gaussian noise, clipped to ``[-1, 1]``.
"""

from __future__ import annotations

from collections import deque

import gymnasium
import numpy as np
import ogbench  # noqa: F401  (importing ogbench registers its gymnasium environments)

from gcrl_hpo.data.generation.steps import record_step
from gcrl_hpo.data.names import DatasetName

Cell = tuple[int, int]

ACTION_NOISE = 0.5
STITCH_DISTANCE = 4
_NEIGHBOUR_OFFSETS = ((-1, 0), (0, -1), (1, 0), (0, 1))


def free_cells(maze_map: np.ndarray) -> list[Cell]:
    """Every ``(i, j)`` with ``maze_map[i, j] == 0``, in row-major order (``maze_map``: ``[rows, cols]``, 1 = wall)."""
    return [(int(i), int(j)) for i, j in zip(*np.nonzero(maze_map == 0), strict=True)]


def _is_free(maze_map: np.ndarray, i: int, j: int) -> bool:
    return 0 <= i < maze_map.shape[0] and 0 <= j < maze_map.shape[1] and maze_map[i, j] == 0


def vertex_cells(maze_map: np.ndarray) -> list[Cell]:
    """Free cells that are not straight hallways (free above and below with walls left and right, or vice versa)."""
    vertices = []
    for i, j in free_cells(maze_map):
        up, down = _is_free(maze_map, i - 1, j), _is_free(maze_map, i + 1, j)
        left, right = _is_free(maze_map, i, j - 1), _is_free(maze_map, i, j + 1)
        vertical_hallway = up and down and not left and not right
        horizontal_hallway = left and right and not up and not down
        if not (vertical_hallway or horizontal_hallway):
            vertices.append((i, j))
    return vertices


def bfs_distances(maze_map: np.ndarray, start: Cell) -> dict[Cell, int]:
    """BFS distance (in cells, 4-connected) from ``start`` to every free cell reachable from it."""
    distances = {start: 0}
    queue = deque([start])
    while queue:
        i, j = queue.popleft()
        for di, dj in _NEIGHBOUR_OFFSETS:
            neighbour = (i + di, j + dj)
            if neighbour not in distances and _is_free(maze_map, *neighbour):
                distances[neighbour] = distances[(i, j)] + 1
                queue.append(neighbour)
    return distances


def cells_at_distance(maze_map: np.ndarray, start: Cell, distance: int) -> list[Cell]:
    """Free cells exactly ``distance`` BFS steps from ``start``, in BFS order (empty if there are none)."""
    return [cell for cell, d in bfs_distances(maze_map, start).items() if d == distance]


class MazeCollector:
    """Collects pointmaze episodes with OGBench's oracle; one instance per generation run.

    Randomness: the initial and goal cells and the action noise come from ``rng``; the start/goal jitter inside the
    maze (and the teleporters of ``pointmaze-teleport``) come from the global ``np.random``, which the caller seeds;
    the point's initial velocity comes from ``env.np_random``, seeded by the first ``reset``.
    """

    def __init__(self, dataset: DatasetName, episode_steps: int, seed: int, rng: np.random.Generator):
        if dataset.family != "pointmaze" or dataset.dataset_type not in ("navigate", "stitch"):
            raise ValueError(f"MazeCollector collects pointmaze navigate/stitch data, not {dataset.name}")
        self.env = gymnasium.make(dataset.env_name, terminate_at_goal=False, max_episode_steps=episode_steps)
        self._maze = self.env.unwrapped
        # The maze's reset takes a few `action_space.sample()` steps; seed that space so nothing is left unseeded.
        self._maze.action_space.seed(int(rng.integers(2**32)))
        self._navigate = dataset.dataset_type == "navigate"
        self._maze_map = np.asarray(self._maze.maze_map)
        self._all_cells = free_cells(self._maze_map)
        self._vertex_cells = vertex_cells(self._maze_map)
        self._rng = rng
        self._reset_seed: int | None = seed
        self.goals_reached = 0  # navigate goals reached so far (each one is replaced by a new goal)

    def _choose(self, cells: list[Cell]) -> Cell:
        return cells[int(self._rng.integers(len(cells)))]

    def _sample_task(self) -> tuple[Cell, Cell]:
        init_ij = self._choose(self._all_cells)
        if self._navigate:
            return init_ij, self._choose(self._vertex_cells)
        candidates = cells_at_distance(self._maze_map, init_ij, STITCH_DISTANCE)
        goal_ij = self._choose(candidates) if candidates else init_ij
        return init_ij, goal_ij

    def _set_goal(self, goal_ij: Cell) -> None:
        self._maze.set_goal(goal_ij=goal_ij)
        # OGBench's set_goal(goal_ij=...) writes its unused goal_xy argument (None -> NaN) into the target marker;
        # put the marker on the actual goal. It is a visual-only geom and does not change the simulation.
        self._maze.model.geom("target").pos[:2] = self._maze.cur_goal_xy

    def _oracle_action(self) -> np.ndarray:
        xy = self._maze.get_xy()
        subgoal_xy, _ = self._maze.get_oracle_subgoal(xy, self._maze.cur_goal_xy)
        offset = subgoal_xy - xy
        direction = offset / (np.linalg.norm(offset) + 1e-6)
        return np.clip(direction + self._rng.normal(0.0, ACTION_NOISE, size=direction.shape), -1.0, 1.0)

    def collect(self) -> dict[str, list[np.ndarray]]:
        """One episode as per-step lists: ``observations``, ``actions``, ``terminals``, ``qpos``, ``qvel``.

        Each list has ``episode_steps`` entries; ``observations[t]`` is the state *before* ``actions[t]``.
        """
        init_ij, goal_ij = self._sample_task()
        options = dict(task_info=dict(init_ij=init_ij, goal_ij=goal_ij))
        ob, _ = self.env.reset(seed=self._reset_seed, options=options)
        self._reset_seed = None
        steps: dict[str, list[np.ndarray]] = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel")}
        done = False
        while not done:
            action = self._oracle_action()
            next_ob, _, terminated, truncated, info = self.env.step(action)
            done = bool(terminated or truncated)
            record_step(steps, ob, action, done, info)
            ob = next_ob
            if info["success"] and self._navigate:
                self.goals_reached += 1
                self._set_goal(self._choose(self._vertex_cells))
        return steps

    def close(self) -> None:
        self.env.close()
