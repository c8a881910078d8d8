"""What an evaluation returns: per member, task and episode, success and the normalised goal-distance return R_dist,
with the rollout's counts and timings (:class:`EvaluationResult`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["EvaluationResult"]


@dataclass
class EvaluationResult:
    """Evaluation of M members on K tasks with E episodes per task.

    Inactive (diverged) members are not rolled out: their success, R_dist and lengths are 0, their distances NaN.

    Attributes:
        success: ``[M]`` mean episode success over all K·E episodes.
        r_dist: ``[M]`` mean R_dist over all episodes.
        task_success: ``[M, K]`` mean success per task.
        task_r_dist: ``[M, K]`` mean R_dist per task.
        episode_success: ``[M, K, E]`` 0/1 success of each episode (``info['success']`` at its last step).
        episode_r_dist: ``[M, K, E]``.
        episode_length: ``[M, K, E]`` env steps of each episode.
        initial_distance: ``[M, K, E]`` goal distance d_0 at reset.
        final_distance: ``[M, K, E]`` goal distance after the last step.
        diverged: ``[M]`` members skipped as inactive.
        task_ids: the K evaluated task ids (1-based, OGBench's ``task_id``).
        task_names: their OGBench names.
        episodes_per_task: E.
        env_steps: env steps taken in total.
        policy_calls: batched policy calls.
        policy_seconds: time in policy inference (building the batch, the actor, reading the actions back).
        env_seconds: time stepping and resetting envs (with workers: the round trips, IPC included).
        setup_seconds: time building envs / starting workers during this call (0 when the pool was already built).
        total_seconds: wall time of the call.
        policy_wait_seconds: time the rollout waited for policy inference (equal to ``policy_seconds`` without
            overlap; with it, only the part of the policy calls that env stepping did not hide).
        overlapped: whether policy inference ran alongside env stepping (:class:`RolloutEvaluator` ``overlap``).
    """

    success: np.ndarray
    r_dist: np.ndarray
    task_success: np.ndarray
    task_r_dist: np.ndarray
    episode_success: np.ndarray
    episode_r_dist: np.ndarray
    episode_length: np.ndarray
    initial_distance: np.ndarray
    final_distance: np.ndarray
    diverged: np.ndarray
    task_ids: tuple[int, ...]
    task_names: tuple[str, ...]
    episodes_per_task: int
    env_steps: int
    policy_calls: int
    policy_seconds: float
    env_seconds: float
    setup_seconds: float
    total_seconds: float
    policy_wait_seconds: float = 0.0
    overlapped: bool = False

    @property
    def num_members(self) -> int:
        return int(self.success.shape[0])

    @property
    def policy_fraction(self) -> float:
        """Share of the rollout time (policy + env) spent in policy inference."""
        busy = self.policy_seconds + self.env_seconds
        return self.policy_seconds / busy if busy > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy (arrays as nested lists, NaN kept as float NaN)."""
        out: dict[str, Any] = {}
        for name, value in self.__dict__.items():
            out[name] = value.tolist() if isinstance(value, np.ndarray) else value
        out["task_ids"] = list(self.task_ids)
        out["task_names"] = list(self.task_names)
        return out
