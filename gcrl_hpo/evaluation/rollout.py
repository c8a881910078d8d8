"""The rollout pipeline: :class:`RolloutEvaluator` runs every member's episodes on a pool of lanes with one batched
policy call per round (optionally two halves overlapping policy and env steps) and returns an
:class:`~gcrl_hpo.evaluation.result.EvaluationResult`."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch

from gcrl_hpo.data.names import parse_dataset_name
from gcrl_hpo.evaluation.lanes import LaneGroup, Reply, Starts, episode_seeds
from gcrl_hpo.evaluation.pool import WorkerPool
from gcrl_hpo.evaluation.result import EvaluationResult
from gcrl_hpo.evaluation.rollout_schedule import EpisodeGroup, RolloutSchedule

__all__ = [
    "DEFAULT_MAX_ENVS_MANIPULATION",
    "DEFAULT_MAX_ENVS_MAZE",
    "RolloutEvaluator",
    "evaluate_members",
]

DEFAULT_MAX_ENVS_MAZE = 256
"""Default lane cap for locomotion envs (~2–5 MB and ~10 ms to build each)."""
DEFAULT_MAX_ENVS_MANIPULATION = 32
"""Default lane cap for manipulation envs (~155 MB resident and ~0.7 s to build each in OGBench 1.2.2)."""

ProgressFn = Callable[[int, int], None]


@contextlib.contextmanager
def _torch_threads(threads: int | None) -> Iterator[None]:
    if threads is None:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextlib.contextmanager
def _preserved_global_rng() -> Iterator[None]:
    state = np.random.get_state()
    try:
        yield
    finally:
        np.random.set_state(state)


def _checked_active(
    agent: Any, params: torch.Tensor, episodes_per_task: int, seed: int, active: torch.Tensor | np.ndarray | None
) -> np.ndarray:
    """The evaluate call's arguments checked; the active members as a ``[M]`` bool array."""
    members = int(params.shape[0])
    if params.ndim != 2 or params.shape[1] != agent.layout.total:
        raise ValueError(f"params must be [M, {agent.layout.total}], got {tuple(params.shape)}")
    if episodes_per_task < 1:
        raise ValueError(f"episodes_per_task must be >= 1, got {episodes_per_task}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if active is None:
        active_np = np.ones(members, bool)
    elif isinstance(active, torch.Tensor):
        active_np = active.detach().cpu().numpy().astype(bool)
    else:
        active_np = np.asarray(active, dtype=bool)
    if active_np.shape != (members,):
        raise ValueError(f"active must be [M={members}], got {tuple(active_np.shape)}")
    return active_np


class RolloutEvaluator:
    """A reusable pool of evaluation environments for one dataset (build once, evaluate at every checkpoint).

    Args:
        dataset_name: OGBench dataset name; its evaluation env is made by :func:`gcrl_hpo.data.loading.make_env`.
        num_workers: 0 steps every env in this process; ``n > 0`` spreads the lanes over n worker processes.
        max_envs: most env instances (lanes) in flight; default :data:`DEFAULT_MAX_ENVS_MAZE` for locomotion,
            :data:`DEFAULT_MAX_ENVS_MANIPULATION` for manipulation. Lanes are built lazily, up to the episodes needed.
        max_episode_steps: overrides the env's time limit (gymnasium ``TimeLimit``).
        env_kwargs: further keyword arguments for the env.
        policy_dtype: dtype of policy inference (float64 makes results independent of batching, see module doc;
            float32 is about twice as fast on CPU but only reproducible for an identical batch layout).
        mp_context: multiprocessing start method of the workers (``spawn`` or ``forkserver``).
        policy_threads: torch CPU threads during :meth:`evaluate` (restored afterwards); ``None`` keeps the caller's.
            Policy batches are small, and on a busy machine a multi-threaded call waits for descheduled OpenMP
            threads (measured here: 20 ms instead of 0.2 ms per call with 2 threads on a loaded 2-core VM), so 1 is
            often fastest in-process.
        overlap: run the policy alongside env stepping: the episodes are split into two halves (by member, or by
            episode for a single member) on two halves of the lanes, and while one half's envs step in this thread,
            the other half's actions are computed in a background thread (PyTorch releases the GIL), so the policy
            costs little wall time. ``None`` (default): overlap when the machine has ≥ 2 CPUs and there are ≥ 2 lanes.
            Results do not change (an episode's outcome never depends on its batch; see the module docstring). The
            background thread uses ``policy_threads`` threads, default one fewer than the caller's (at least 1).
    """

    def __init__(
        self,
        dataset_name: str,
        *,
        num_workers: int = 0,
        max_envs: int | None = None,
        max_episode_steps: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
        policy_dtype: torch.dtype = torch.float64,
        mp_context: str = "spawn",
        policy_threads: int | None = None,
        overlap: bool | None = None,
    ):
        if num_workers < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers}")
        if max_envs is not None and max_envs < 1:
            raise ValueError(f"max_envs must be >= 1, got {max_envs}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.dataset = parse_dataset_name(dataset_name)
        self.num_workers = num_workers
        self.max_envs = max_envs
        self.env_kwargs = dict(env_kwargs or {})
        if max_episode_steps is not None:
            self.env_kwargs["max_episode_steps"] = int(max_episode_steps)
        self.policy_dtype = policy_dtype
        self.mp_context = mp_context
        self.policy_threads = policy_threads
        self.overlap = overlap
        self._group: LaneGroup | None = None
        self._pool: WorkerPool | None = None
        self._num_lanes = 0
        self._obs_dim = 0
        self._action_dim = 0
        self._task_names: list[str] = []

    # -- pool management ---------------------------------------------------------------------------------------------

    def _default_max_envs(self) -> int:
        return DEFAULT_MAX_ENVS_MAZE if self.dataset.is_maze else DEFAULT_MAX_ENVS_MANIPULATION

    def _ensure_lanes(self, count: int) -> None:
        if count <= self._num_lanes:
            return
        new = list(range(self._num_lanes, count))
        if self.num_workers == 0:
            if self._group is None:
                self._group = LaneGroup(self.dataset, self.env_kwargs)
            dims = self._group.build(new)
            names = self._group.task_names()
        else:
            if self._pool is None:
                self._pool = WorkerPool(self.num_workers, self.dataset.name, self.env_kwargs, self.mp_context)
            per_worker = {w: [lane for lane in new if lane % self.num_workers == w] for w in range(self.num_workers)}
            requests = {w: ("build", (lanes,)) for w, lanes in per_worker.items() if lanes}
            replies = self._pool.request(requests)
            dims = next(iter(replies.values()))
            first = min(replies)
            names = self._pool.request({first: ("task_names", ())})[first]
        self._obs_dim, self._action_dim = dims
        self._task_names = names
        self._num_lanes = count

    def _advance(self, starts: Starts, step_lanes: np.ndarray, actions: np.ndarray | None) -> Reply:
        if self._pool is None:
            assert self._group is not None
            return self._group.advance(starts, step_lanes.tolist(), actions)
        workers = len(self._pool)
        requests = {}
        for w in range(workers):
            w_starts = [s for s in starts if s[0] % workers == w]
            mask = step_lanes % workers == w
            w_lanes = step_lanes[mask].tolist()
            if w_starts or w_lanes:
                w_actions = actions[mask] if actions is not None else None
                requests[w] = ("advance", (w_starts, w_lanes, w_actions))
        started, stepped = [], []
        for reply in self._pool.request(requests).values():
            started.extend(reply[0])
            stepped.extend(reply[1])
        return started, stepped

    def close(self) -> None:
        """Close the envs and stop the workers."""
        if self._group is not None:
            self._group.close()
            self._group = None
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        self._num_lanes = 0

    def __enter__(self) -> RolloutEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    def _overlaps(self, episodes: int, lanes: int) -> bool:
        if self.overlap is not None:
            return bool(self.overlap) and episodes >= 2 and lanes >= 2
        return (os.cpu_count() or 1) >= 2 and episodes >= 2 and lanes >= 2

    def _background_threads(self) -> int:
        if self.policy_threads is not None:
            return self.policy_threads
        return max(1, torch.get_num_threads() - 1)

    # -- evaluation --------------------------------------------------------------------------------------------------

    def _checked_tasks(self, task_ids: Sequence[int] | None) -> tuple[int, ...]:
        """The 1-based task ids to evaluate (every task when ``None``), checked against the environment's."""
        tasks = tuple(range(1, len(self._task_names) + 1)) if task_ids is None else tuple(int(k) for k in task_ids)
        for k in tasks:
            if not 1 <= k <= len(self._task_names):
                raise ValueError(f"task id {k} out of range 1..{len(self._task_names)}")
        if not tasks:
            raise ValueError("task_ids is empty")
        return tasks

    def evaluate(
        self,
        agent: Any,
        params: torch.Tensor,
        episodes_per_task: int,
        seed: int,
        active: torch.Tensor | np.ndarray | None = None,
        progress: ProgressFn | None = None,
        task_ids: Sequence[int] | None = None,
    ) -> EvaluationResult:
        """Roll out every active member on the tasks; see :func:`evaluate_members`."""
        wall_start = time.perf_counter()
        members = int(params.shape[0])
        active_np = _checked_active(agent, params, episodes_per_task, seed, active)
        setup_start = time.perf_counter()
        self._ensure_lanes(1)
        tasks = self._checked_tasks(task_ids)
        num_tasks, num_eps = len(tasks), episodes_per_task
        member_ids = np.flatnonzero(active_np)
        # Episode order (episode, task, member): lanes refill from this queue, so all members progress together.
        episodes = [(m, ti, e) for e in range(num_eps) for ti in range(num_tasks) for m in member_ids]
        total = len(episodes)
        num_lanes = min(total, self.max_envs or self._default_max_envs())
        self._ensure_lanes(max(num_lanes, 1))
        setup_seconds = time.perf_counter() - setup_start
        self._check_dims(agent)
        run = self._schedule(episodes, tasks, seed, (members, num_tasks, num_eps), member_ids, num_lanes, progress)
        groups = run.split(agent, params, member_ids, self.policy_dtype, self._overlaps(total, num_lanes))
        self._run(run, groups)
        return _result(run, active_np, tasks, tuple(self._task_names[k - 1] for k in tasks), num_eps, len(groups) > 1,
                       setup_seconds, time.perf_counter() - wall_start)  # fmt: skip

    def _check_dims(self, agent: Any) -> None:
        """Refuse an agent whose observation or action size is not the environment's."""
        if agent.obs_dim != self._obs_dim or agent.action_dim != self._action_dim:
            raise ValueError(
                f"agent has obs/action size {agent.obs_dim}/{agent.action_dim}, the {self.dataset.env_name} env "
                f"{self._obs_dim}/{self._action_dim}"
            )

    def _schedule(
        self,
        episodes: list[tuple[int, int, int]],
        tasks: tuple[int, ...],
        seed: int,
        shape: tuple[int, int, int],
        member_ids: np.ndarray,
        num_lanes: int,
        progress: ProgressFn | None,
    ) -> RolloutSchedule:
        """The schedule of ``episodes`` on ``num_lanes`` lanes, its outcome arrays ``shape`` = (members, tasks,
        episodes per task) empty and every active member's episodes counted as unfinished."""
        _, num_tasks, num_eps = shape
        # Per episode: success, R_dist, length, initial and final goal distance.
        outcomes = (np.zeros(shape), np.zeros(shape), np.zeros(shape, np.int64), np.full(shape, np.nan),
                    np.full(shape, np.nan))  # fmt: skip
        seeds = {(ti, e): episode_seeds(seed, tasks[ti], e) for ti in range(num_tasks) for e in range(num_eps)}
        run = RolloutSchedule(
            advance=self._advance,
            episodes=episodes,
            tasks=tasks,
            seeds=seeds,
            num_lanes=num_lanes,
            obs_dim=self._obs_dim,
            results=outcomes,
            progress=progress,
        )
        np.add.at(run.unfinished, member_ids, num_tasks * num_eps)
        return run

    def _run(self, run: RolloutSchedule, groups: list[EpisodeGroup]) -> None:
        """Run the schedule's episodes: one group serially, two pipelined (closing the workers if interrupted)."""
        rng_guard = _preserved_global_rng() if self._pool is None else contextlib.nullcontext()
        try:
            with rng_guard, _torch_threads(self.policy_threads if len(groups) == 1 else torch.get_num_threads()):
                if len(groups) == 1:
                    run.serial(groups[0])
                else:
                    run.pipelined(groups, self._background_threads())
        except BaseException:
            if self._pool is not None:  # an interrupted round may leave replies in the pipes
                self.close()
            raise


def _result(
    run: RolloutSchedule,
    active: np.ndarray,
    tasks: tuple[int, ...],
    task_names: tuple[str, ...],
    episodes_per_task: int,
    overlapped: bool,
    setup_seconds: float,
    total_seconds: float,
) -> EvaluationResult:
    """The evaluation's result from its finished schedule: per-episode outcomes averaged per task and member."""
    ep_success, ep_r_dist, ep_length, ep_d0, ep_dT = run.results
    task_success = ep_success.mean(axis=2)
    task_r_dist = ep_r_dist.mean(axis=2)
    return EvaluationResult(
        success=task_success.mean(axis=1),
        r_dist=task_r_dist.mean(axis=1),
        task_success=task_success,
        task_r_dist=task_r_dist,
        episode_success=ep_success,
        episode_r_dist=ep_r_dist,
        episode_length=ep_length,
        initial_distance=ep_d0,
        final_distance=ep_dT,
        diverged=~active,
        task_ids=tasks,
        task_names=task_names,
        episodes_per_task=episodes_per_task,
        env_steps=run.env_steps,
        policy_calls=run.policy_calls,
        policy_seconds=run.policy_seconds,
        env_seconds=run.env_seconds,
        setup_seconds=setup_seconds,
        total_seconds=total_seconds,
        policy_wait_seconds=run.policy_wait_seconds,
        overlapped=overlapped,
    )


def evaluate_members(
    agent: Any,
    params: torch.Tensor,
    dataset_name: str,
    episodes_per_task: int,
    seed: int,
    active: torch.Tensor | np.ndarray | None = None,
    num_workers: int = 0,
    progress: ProgressFn | None = None,
    max_episode_steps: int | None = None,
    *,
    max_envs: int | None = None,
    task_ids: Sequence[int] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    policy_threads: int | None = None,
    overlap: bool | None = None,
) -> EvaluationResult:
    """Evaluate M members of ``agent`` on the dataset's OGBench evaluation tasks (one-shot; builds and closes envs).

    For repeated evaluations (every checkpoint of a training run) keep a :class:`RolloutEvaluator` instead: building
    manipulation envs costs ~0.7 s each.

    Args:
        agent: provides ``layout`` (a :class:`ParamLayout` with an ``actor`` group), ``obs_dim``, ``action_dim`` and
            ``actor_mean(views, observations [U, B, obs], goals [U, B, obs]) -> [U, B, act]``.
        params: ``[M, P]`` member parameters (the policy runs on their device).
        dataset_name: OGBench dataset name (``pointmaze-medium-navigate-v0``).
        episodes_per_task: E, episodes per member and task; a member runs ``K · E`` episodes (K = 5 tasks).
        seed: evaluation seed (episode (task k, index e) gets the same start and goal for every member).
        active: ``[M]`` bool; inactive members are skipped and reported with 0 success, 0 R_dist, ``diverged``.
        num_workers: worker processes stepping the envs (0: in-process; identical results).
        progress: called as ``progress(done_episodes, total_episodes)`` after each round that finished episodes.
        max_episode_steps: overrides the env's time limit.
        max_envs: most env instances in flight (see :class:`RolloutEvaluator`).
        task_ids: a subset of task ids (default: all, 1..5).
        env_kwargs: further env keyword arguments.
        policy_threads: torch threads during the evaluation (see :class:`RolloutEvaluator`).
        overlap: policy inference alongside env stepping (see :class:`RolloutEvaluator`; identical results).

    Returns:
        An :class:`EvaluationResult` (per-member means, ``[M, K]`` per task, ``[M, K, E]`` per episode, timings).
    """
    with RolloutEvaluator(
        dataset_name,
        num_workers=num_workers,
        max_envs=max_envs,
        max_episode_steps=max_episode_steps,
        env_kwargs=env_kwargs,
        policy_threads=policy_threads,
        overlap=overlap,
    ) as evaluator:
        return evaluator.evaluate(agent, params, episodes_per_task, seed, active, progress, task_ids)
