"""Lanes: one environment instance each, running one episode at a time, seeded per episode; the same code runs in
the main process and in the worker processes of :mod:`gcrl_hpo.evaluation.pool`."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcrl_hpo.data.loading import make_env
from gcrl_hpo.data.names import DatasetName
from gcrl_hpo.evaluation.distances import goal_distance_fn, normalized_distance_return

__all__ = ["EpisodeOutcome", "EpisodeSeeds", "Lane", "LaneGroup", "Reply", "Starts", "episode_seeds"]

EpisodeSeeds = tuple[int, int, int]


def episode_seeds(seed: int, task_id: int, episode: int) -> EpisodeSeeds:
    """(env reset seed, global ``np.random`` seed, action-space seed) of one episode; independent of the member."""
    state = np.random.SeedSequence([int(seed), int(task_id), int(episode)]).generate_state(3, dtype=np.uint32)
    return int(state[0]), int(state[1]), int(state[2])


@contextlib.contextmanager
def _seeded_unseeded_spaces(rng: np.random.Generator) -> Iterator[None]:
    """Inside the block, a gymnasium space seeded with ``None`` draws its seed from ``rng`` (OGBench samples random
    actions from fresh, unseeded action spaces during manipulation resets)."""
    from gymnasium.utils import seeding

    original = seeding.np_random

    def np_random(seed: int | None = None):
        if seed is None:
            seed = int(rng.integers(2**63))
        return original(seed)

    seeding.np_random = np_random
    try:
        yield
    finally:
        seeding.np_random = original


@dataclass
class EpisodeOutcome:
    """What a finished episode reports (all plain floats, picklable)."""

    success: float
    r_dist: float
    length: int
    initial_distance: float
    final_distance: float


class Lane:
    """One environment instance running one episode at a time."""

    def __init__(self, dataset: DatasetName, env_kwargs: dict[str, Any]):
        self.env = make_env(dataset, **env_kwargs)
        self.unwrapped = self.env.unwrapped
        self.distance = goal_distance_fn(dataset.family, self.unwrapped)
        self.swap_global_rng = getattr(self.unwrapped, "_teleport_info", None) is not None
        self._rng_state: Any = None
        self._distances: list[float] = []

    def start(self, task_id: int, seeds: EpisodeSeeds) -> tuple[np.ndarray, np.ndarray]:
        """Reset into task ``task_id``; returns (observation, goal), flattened float64."""
        env_seed, global_seed, space_seed = seeds
        np.random.seed(global_seed)
        self.env.action_space.seed(space_seed)  # the persistent Box of locomotion envs
        with _seeded_unseeded_spaces(np.random.default_rng(space_seed)):
            obs, info = self.env.reset(seed=env_seed, options=dict(task_id=int(task_id)))
        if self.swap_global_rng:
            self._rng_state = np.random.get_state()
        self._distances = [self.distance()]
        return _flat(obs), _flat(info["goal"])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, EpisodeOutcome | None]:
        """One env step; returns the next observation and, if the episode ended, its outcome."""
        if self.swap_global_rng:
            caller_state = np.random.get_state()
            np.random.set_state(self._rng_state)
        obs, _, terminated, truncated, info = self.env.step(action)
        if self.swap_global_rng:
            self._rng_state = np.random.get_state()
            np.random.set_state(caller_state)
        self._distances.append(self.distance())
        if not (terminated or truncated):
            return _flat(obs), None
        outcome = EpisodeOutcome(
            success=float(info["success"]),
            r_dist=normalized_distance_return(self._distances),
            length=len(self._distances) - 1,
            initial_distance=self._distances[0],
            final_distance=self._distances[-1],
        )
        return _flat(obs), outcome

    def close(self) -> None:
        self.env.close()


def _flat(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).reshape(-1)


Starts = list[tuple[int, int, EpisodeSeeds]]  # (lane, task_id, seeds)
Reply = tuple[list[tuple[int, np.ndarray, np.ndarray]], list[tuple[int, np.ndarray, EpisodeOutcome | None]]]


class LaneGroup:
    """The lanes one process owns, advanced one round at a time."""

    def __init__(self, dataset: DatasetName, env_kwargs: dict[str, Any]):
        self.dataset = dataset
        self.env_kwargs = env_kwargs
        self.lanes: dict[int, Lane] = {}

    def build(self, lane_ids: Sequence[int]) -> tuple[int, int]:
        """Create the missing lanes; returns (observation size, action size)."""
        for lane_id in lane_ids:
            if lane_id not in self.lanes:
                self.lanes[lane_id] = Lane(self.dataset, self.env_kwargs)
        env = next(iter(self.lanes.values())).env
        return int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))

    def task_names(self) -> list[str]:
        lane = next(iter(self.lanes.values()))
        return [str(info.get("task_name", f"task{i + 1}")) for i, info in enumerate(lane.unwrapped.task_infos)]

    def advance(self, starts: Starts, step_lanes: Sequence[int], actions: np.ndarray | None) -> Reply:
        """Start the given episodes, then step ``step_lanes`` with ``actions`` ``[len(step_lanes), act]``."""
        started = [(lane, *self.lanes[lane].start(task_id, seeds)) for lane, task_id, seeds in starts]
        stepped = []
        for i, lane in enumerate(step_lanes):
            stepped.append((lane, *self.lanes[lane].step(actions[i])))
        return started, stepped

    def close(self) -> None:
        for lane in self.lanes.values():
            lane.close()
        self.lanes.clear()
