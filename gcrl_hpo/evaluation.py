"""Rollout evaluation of M members on OGBench's evaluation tasks, every member's episodes advancing together.

Protocol (spec §8, DESIGN "Evaluation")
---------------------------------------
For each member and each of the environment's evaluation tasks (``env.unwrapped.task_infos``, task ids 1..5), run
``episodes_per_task`` episodes: ``env.reset(seed=…, options=dict(task_id=k))``, goal = ``info['goal']`` (a full
observation at the goal), action = ``clip(μ(s, g), −1, 1)`` from ``agent.actor_mean`` (evaluation temperature 0, no
noise). An episode ends on success (OGBench's default ``terminate_at_goal=True``) or at the environment's time limit
(``max_episode_steps``; OGBench's per-environment default unless overridden). Episode success is ``info['success']``
of its last step. A member's total episode count is ``num_tasks × episodes_per_task`` (5 × E; the paper's "10 episodes
per member" is ``episodes_per_task=2``; OGBench's ``eval_episodes`` flag counts per task).

R_dist, the normalised goal-distance return
-------------------------------------------
With ``d_0`` the task's goal distance right after reset and ``d_t`` the distance after the agent's t-th step,
``R_dist = (1/T) Σ_{t=1..T} clip(1 − d_t / d_0, 0, 1)`` over the T steps the episode actually took (an episode that
ends early on success is not padded: the mean runs over the steps that happened). ``R_dist = 1`` when ``d_0 == 0``.
It is 0 for an agent that never gets closer than it started and approaches 1 for one that reaches the goal at once.
The goal distance d per environment family (read from the OGBench 1.2.2 simulator state, see :func:`goal_distance_fn`):

- maze (pointmaze, antmaze, humanoidmaze): ``‖agent xy − goal xy‖`` (``get_xy()`` and ``cur_goal_xy``, the quantity
  OGBench's success test thresholds); antsoccer: the ball's xy to the goal xy.
- cube: the mean over cubes of ``‖cube position − its target position‖`` (target = the cube's target mocap body).
- scene: ``Σ_cubes ‖cube − target‖ + |drawer − target drawer| + |window − target window|
  + BUTTON_DISTANCE · (number of buttons not in their target state)`` — positions in metres, each wrong button counted
  as ``BUTTON_DISTANCE`` = 0.1 m (about half a drawer stroke).
- puzzle: the number of buttons (lights) not in their target state.

Batching and cost
-----------------
A pool of environment instances ("lanes", at most ``max_envs``) runs the evaluation's episodes; a lane that finishes
an episode takes the next pending one (of any member). Every round, one batched policy call computes the actions of
all live episodes as ``[U, B, obs]`` (U members with unfinished episodes, B the largest live count of one member, zero
padding), then every live lane steps once (in-process, or in ``num_workers`` worker processes that each own a slice of
the lanes and talk to the main process through pipes, one round trip per round). The policy runs in the main process
on the parameters' device. With ``overlap`` (the default on machines with ≥ 2 CPUs) the episodes are split into two
halves (by member) on two halves of the lanes that take turns: while one half's envs step, a background thread
computes the other half's actions (PyTorch releases the GIL), which hides most of the policy's cost when it is large
(512-wide actors: the calls are bound by reading every member's weights) at no cost when it is small.

Determinism
-----------
An episode's outcome depends only on (``seed``, the member's parameters, task, episode index) — not on M, on which
members share the batch, on the lane that runs it, on ``max_envs`` or on ``num_workers``:

- Every episode draws its own seeds from ``SeedSequence([seed, task_id, episode])``: the env's reset seed, a seed for
  the *global* ``np.random`` (OGBench's maze start/goal jitter uses it), and a seed for gymnasium action-space
  sampling (the few random actions OGBench takes inside ``reset``; manipulation envs sample them from a fresh,
  unseeded ``Box`` on every reset, which made their goal observations nondeterministic, so during a reset an unseeded
  space is seeded from the episode's seed through a temporary replacement of ``gymnasium.utils.seeding.np_random``).
  All members see the same start and goal for a given (task, episode): common random numbers.
- Teleport mazes draw from the global ``np.random`` inside ``step``; their lanes keep a private global-RNG state that
  is swapped in around each step. In-process evaluation saves and restores the caller's global ``np.random`` state.
- Batched matrix products are not row-invariant on CPU (a row's float32 result can change in the last bit with the
  batch size or member count), so by default (``policy_dtype=torch.float64``) the actor runs in float64 and its
  clipped mean is rounded to float32. Rounding absorbs the ~1e-16 batch-dependent error except with probability
  ~1e-8 per action component (a one-ulp float32 difference); in practice results are bitwise identical.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.params import ParamLayout
from gcrl_hpo.data.loading import make_env
from gcrl_hpo.data.names import DatasetName, parse_dataset_name

BUTTON_DISTANCE = 0.1
"""Metres of scene goal distance counted for each button not in its target state."""

MAZE_FAMILIES = ("pointmaze", "antmaze", "humanoidmaze")
DEFAULT_MAX_ENVS_MAZE = 256
"""Default lane cap for locomotion envs (~2–5 MB and ~10 ms to build each)."""
DEFAULT_MAX_ENVS_MANIPULATION = 32
"""Default lane cap for manipulation envs (~155 MB resident and ~0.7 s to build each in OGBench 1.2.2)."""

ProgressFn = Callable[[int, int], None]
EpisodeSeeds = tuple[int, int, int]


# --------------------------------------------------------------------------------------------------------------------
# R_dist and goal distances


def normalized_distance_return(distances: Sequence[float] | np.ndarray) -> float:
    """R_dist of one episode from its goal distances ``[d_0, d_1, …, d_T]`` (``d_0`` at reset, then one per step).

    Returns ``mean_{t=1..T} clip(1 − d_t / d_0, 0, 1)``, or 1.0 when ``d_0 == 0``.

    Raises:
        ValueError: fewer than two distances (an episode has at least one step).
    """
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 1 or d.shape[0] < 2:
        raise ValueError(f"need [d_0, d_1, ..., d_T] with T >= 1, got shape {d.shape}")
    d0 = d[0]
    if d0 <= 0.0:
        return 1.0
    return float(np.clip(1.0 - d[1:] / d0, 0.0, 1.0).mean())


def goal_distance_fn(family: str, env: Any) -> Callable[[], float]:
    """A function returning the current goal distance d of ``env`` (the *unwrapped* OGBench env) for ``family``.

    See the module docstring for the definitions. Reads OGBench 1.2.2 internals (``_data``, ``_model``, target mocap
    ids, target button states); the simulator model must exist (it does once the env has been reset).
    """
    if family == "antsoccer":
        return lambda: float(np.linalg.norm(np.asarray(env.get_agent_ball_xy()[1]) - np.asarray(env.cur_goal_xy)))
    if family in MAZE_FAMILIES:
        return lambda: float(np.linalg.norm(np.asarray(env.get_xy())[:2] - np.asarray(env.cur_goal_xy)))
    if family in ("cube", "scene"):

        def cube_distances() -> np.ndarray:
            data, model = env._data, env._model
            out = np.empty(env._num_cubes)
            for i in range(env._num_cubes):
                adr = model.joint(f"object_joint_{i}").qposadr[0]
                out[i] = np.linalg.norm(data.qpos[adr : adr + 3] - data.mocap_pos[env._cube_target_mocap_ids[i]])
            return out

        if family == "cube":
            return lambda: float(cube_distances().mean())

        def scene_distance() -> float:
            data, model = env._data, env._model
            drawer = data.qpos[model.joint("drawer_slide").qposadr[0]]
            window = data.qpos[model.joint("window_slide").qposadr[0]]
            wrong_buttons = int(np.sum(np.asarray(env._cur_button_states) != np.asarray(env._target_button_states)))
            return float(
                cube_distances().sum()
                + abs(drawer - env._target_drawer_pos)
                + abs(window - env._target_window_pos)
                + BUTTON_DISTANCE * wrong_buttons
            )

        return scene_distance
    if family == "puzzle":
        return lambda: float(np.sum(np.asarray(env._cur_button_states) != np.asarray(env._target_button_states)))
    raise ValueError(f"no goal distance defined for environment family {family!r}")


# --------------------------------------------------------------------------------------------------------------------
# Seeding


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


# --------------------------------------------------------------------------------------------------------------------
# Lanes: one env instance each; the same code runs in-process and in worker processes


@dataclass
class EpisodeOutcome:
    """What a finished episode reports (all plain floats, picklable)."""

    success: float
    r_dist: float
    length: int
    initial_distance: float
    final_distance: float


class _Lane:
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


class _LaneGroup:
    """The lanes one process owns, advanced one round at a time."""

    def __init__(self, dataset: DatasetName, env_kwargs: dict[str, Any]):
        self.dataset = dataset
        self.env_kwargs = env_kwargs
        self.lanes: dict[int, _Lane] = {}

    def build(self, lane_ids: Sequence[int]) -> tuple[int, int]:
        """Create the missing lanes; returns (observation size, action size)."""
        for lane_id in lane_ids:
            if lane_id not in self.lanes:
                self.lanes[lane_id] = _Lane(self.dataset, self.env_kwargs)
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


def _worker_main(conn: Any, dataset_name: str, env_kwargs: dict[str, Any]) -> None:
    """Worker process loop: serve ``build`` / ``advance`` / ``task_names`` / ``close`` requests over ``conn``."""
    group = _LaneGroup(parse_dataset_name(dataset_name), env_kwargs)
    try:
        while True:
            try:
                request = conn.recv()
            except EOFError:
                return
            command, args = request
            if command == "close":
                return
            try:
                conn.send(("ok", getattr(group, command)(*args)))
            except BaseException:  # noqa: BLE001 - forwarded to the main process
                conn.send(("error", traceback.format_exc()))
    finally:
        group.close()


class WorkerError(RuntimeError):
    """An environment worker process failed; the message carries its traceback."""


class _WorkerPool:
    """``n`` spawned worker processes, each with its own :class:`_LaneGroup`; lane ``i`` lives in worker ``i % n``."""

    def __init__(self, num_workers: int, dataset_name: str, env_kwargs: dict[str, Any], context: str):
        ctx = multiprocessing.get_context(context)
        self.conns = []
        self.processes = []
        for _ in range(num_workers):
            parent, child = ctx.Pipe()
            process = ctx.Process(target=_worker_main, args=(child, dataset_name, env_kwargs), daemon=True)
            process.start()
            child.close()
            self.conns.append(parent)
            self.processes.append(process)

    def __len__(self) -> int:
        return len(self.conns)

    def request(self, requests: dict[int, tuple[str, tuple]]) -> dict[int, Any]:
        """Send each worker its request, then collect the replies (workers run concurrently)."""
        try:
            for worker, request in requests.items():
                self.conns[worker].send(request)
            answers = {worker: self.conns[worker].recv() for worker in requests}
        except (EOFError, OSError) as exc:
            raise WorkerError(f"an environment worker died ({exc!r}); see its output above") from exc
        replies = {}
        for worker, (status, payload) in answers.items():
            if status != "ok":
                raise WorkerError(f"environment worker {worker} failed:\n{payload}")
            replies[worker] = payload
        return replies

    def close(self) -> None:
        for conn in self.conns:
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(("close", ()))
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=5)
        for conn in self.conns:
            conn.close()
        self.conns, self.processes = [], []


# --------------------------------------------------------------------------------------------------------------------
# Results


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


# --------------------------------------------------------------------------------------------------------------------
# The evaluator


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
        self._group: _LaneGroup | None = None
        self._pool: _WorkerPool | None = None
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
                self._group = _LaneGroup(self.dataset, self.env_kwargs)
            dims = self._group.build(new)
            names = self._group.task_names()
        else:
            if self._pool is None:
                self._pool = _WorkerPool(self.num_workers, self.dataset.name, self.env_kwargs, self.mp_context)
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

        setup_start = time.perf_counter()
        self._ensure_lanes(1)
        tasks = tuple(range(1, len(self._task_names) + 1)) if task_ids is None else tuple(int(k) for k in task_ids)
        for k in tasks:
            if not 1 <= k <= len(self._task_names):
                raise ValueError(f"task id {k} out of range 1..{len(self._task_names)}")
        if not tasks:
            raise ValueError("task_ids is empty")
        num_tasks, num_eps = len(tasks), episodes_per_task
        member_ids = np.flatnonzero(active_np)
        # Episode order (episode, task, member): lanes refill from this queue, so all members progress together.
        episodes = [(m, ti, e) for e in range(num_eps) for ti in range(num_tasks) for m in member_ids]
        total = len(episodes)
        num_lanes = min(total, self.max_envs or self._default_max_envs())
        self._ensure_lanes(max(num_lanes, 1))
        setup_seconds = time.perf_counter() - setup_start
        if agent.obs_dim != self._obs_dim or agent.action_dim != self._action_dim:
            raise ValueError(
                f"agent has obs/action size {agent.obs_dim}/{agent.action_dim}, the {self.dataset.env_name} env "
                f"{self._obs_dim}/{self._action_dim}"
            )

        shape = (members, num_tasks, num_eps)
        ep_success = np.zeros(shape)
        ep_r_dist = np.zeros(shape)
        ep_length = np.zeros(shape, np.int64)
        ep_d0 = np.full(shape, np.nan)
        ep_dT = np.full(shape, np.nan)

        seeds = {(ti, e): episode_seeds(seed, tasks[ti], e) for ti in range(num_tasks) for e in range(num_eps)}
        run = _Rollout(
            evaluator=self,
            episodes=episodes,
            tasks=tasks,
            seeds=seeds,
            num_lanes=num_lanes,
            obs_dim=self._obs_dim,
            results=(ep_success, ep_r_dist, ep_length, ep_d0, ep_dT),
            progress=progress,
        )
        np.add.at(run.unfinished, member_ids, num_tasks * num_eps)
        groups = run.split(agent, params, member_ids, self.policy_dtype, self._overlaps(total, num_lanes))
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
        env_steps, policy_calls = run.env_steps, run.policy_calls
        policy_seconds, env_seconds, policy_wait = run.policy_seconds, run.env_seconds, run.policy_wait_seconds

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
            diverged=~active_np,
            task_ids=tasks,
            task_names=tuple(self._task_names[k - 1] for k in tasks),
            episodes_per_task=num_eps,
            env_steps=env_steps,
            policy_calls=policy_calls,
            policy_seconds=policy_seconds,
            env_seconds=env_seconds,
            setup_seconds=setup_seconds,
            total_seconds=time.perf_counter() - wall_start,
            policy_wait_seconds=policy_wait,
            overlapped=len(groups) > 1,
        )


class _EpisodeGroup:
    """Some members' episodes on some lanes, with their own pending queue and batched policy."""

    def __init__(self, lanes: np.ndarray, episode_ids: list[int], member_mask: np.ndarray, policy: _BatchedPolicy):
        self.lanes = lanes
        self.pending = deque(episode_ids)
        self.total = len(episode_ids)
        self.done = 0
        self.member_mask = member_mask
        self.policy = policy

    @property
    def finished(self) -> bool:
        return self.done >= self.total


class _Rollout:
    """The lane bookkeeping of one :meth:`RolloutEvaluator.evaluate` call, run serially or pipelined.

    Per round a group (1) assigns pending episodes to its free lanes, (2) computes the actions of its ready lanes
    (:meth:`act`, the only step that may run in a background thread: it reads only the group's own lanes and members)
    and (3) resets and steps its lanes (:meth:`step`, in this thread). Groups touch disjoint lanes and members.
    """

    def __init__(self, evaluator, episodes, tasks, seeds, num_lanes, obs_dim, results, progress) -> None:
        self.evaluator = evaluator
        self.episodes, self.tasks, self.seeds = episodes, tasks, seeds
        self.results, self.progress = results, progress
        self.num_lanes = num_lanes
        self.total = len(episodes)
        self.unfinished = np.zeros(results[0].shape[0], np.int64)
        self.lane_episode = np.full(num_lanes, -1)  # episode index the lane runs, -1 when free
        self.lane_ready = np.zeros(num_lanes, bool)  # observation of the running episode is available
        self.lane_member = np.zeros(num_lanes, np.int64)
        self.lane_obs = np.zeros((num_lanes, obs_dim))
        self.lane_goal = np.zeros((num_lanes, obs_dim))
        self.done = self.env_steps = self.policy_calls = 0
        self.policy_seconds = self.env_seconds = self.policy_wait_seconds = 0.0

    def split(self, agent, params, member_ids: np.ndarray, dtype: torch.dtype, overlap: bool) -> list[_EpisodeGroup]:
        """One group with everything, or two halves (by member when there are ≥ 2, else by episode)."""
        members = params.shape[0]

        def group(lanes: np.ndarray, ids: list[int]) -> _EpisodeGroup:
            mask = np.zeros(members, bool)
            mask[sorted({self.episodes[i][0] for i in ids})] = True
            return _EpisodeGroup(lanes, ids, mask, _BatchedPolicy(agent, params, np.flatnonzero(mask), dtype))

        all_lanes = np.arange(self.num_lanes)
        if not overlap:
            return [group(all_lanes, list(range(self.total)))]
        if member_ids.size >= 2:
            first = set(member_ids[0::2].tolist())
            halves = [
                [i for i, (m, _, _) in enumerate(self.episodes) if m in first],
                [i for i, (m, _, _) in enumerate(self.episodes) if m not in first],
            ]
        else:
            halves = [list(range(0, self.total, 2)), list(range(1, self.total, 2))]
        # Contiguous halves of the lanes (with worker processes, each half spans every worker).
        cut = max(1, min(self.num_lanes - 1, round(self.num_lanes * len(halves[0]) / self.total)))
        return [group(all_lanes[:cut], halves[0]), group(all_lanes[cut:], halves[1])]

    def prepare(self, g: _EpisodeGroup) -> Starts:
        starts: Starts = []
        for lane in g.lanes[self.lane_episode[g.lanes] < 0]:
            if not g.pending:
                break
            index = g.pending.popleft()
            m, ti, e = self.episodes[index]
            self.lane_episode[lane], self.lane_member[lane] = index, m
            starts.append((int(lane), self.tasks[ti], self.seeds[(ti, e)]))
        return starts

    def act(self, g: _EpisodeGroup) -> tuple[np.ndarray, np.ndarray | None, float]:
        start = time.perf_counter()
        step_lanes = g.lanes[self.lane_ready[g.lanes]]
        actions = None
        if step_lanes.size:
            actions = g.policy(
                self.lane_member[step_lanes],
                self.lane_obs[step_lanes],
                self.lane_goal[step_lanes],
                (self.unfinished > 0) & g.member_mask,
            )
        return step_lanes, actions, time.perf_counter() - start

    def _count(self, acted: tuple[np.ndarray, np.ndarray | None, float]) -> None:
        if acted[1] is not None:
            self.policy_calls += 1
        self.policy_seconds += acted[2]

    def step(self, g: _EpisodeGroup, starts: Starts, step_lanes: np.ndarray, actions: np.ndarray | None) -> None:
        start = time.perf_counter()
        started, stepped = self.evaluator._advance(starts, step_lanes, actions)
        self.env_seconds += time.perf_counter() - start
        self.env_steps += len(stepped)
        for lane, obs, goal in started:
            self.lane_obs[lane], self.lane_goal[lane], self.lane_ready[lane] = obs, goal, True
        ep_success, ep_r_dist, ep_length, ep_d0, ep_dT = self.results
        finished = 0
        for lane, obs, outcome in stepped:
            self.lane_obs[lane] = obs
            if outcome is None:
                continue
            m, ti, e = self.episodes[self.lane_episode[lane]]
            ep_success[m, ti, e] = outcome.success
            ep_r_dist[m, ti, e] = outcome.r_dist
            ep_length[m, ti, e] = outcome.length
            ep_d0[m, ti, e] = outcome.initial_distance
            ep_dT[m, ti, e] = outcome.final_distance
            self.unfinished[m] -= 1
            self.lane_episode[lane], self.lane_ready[lane] = -1, False
            finished += 1
        g.done += finished
        self.done += finished
        if self.progress is not None and finished:
            self.progress(self.done, self.total)

    def _act_here(self, g: _EpisodeGroup) -> tuple[np.ndarray, np.ndarray | None, float]:
        """:meth:`act` in this thread: the rollout waits for all of it."""
        acted = self.act(g)
        self._count(acted)
        self.policy_wait_seconds += acted[2]
        return acted

    def serial(self, g: _EpisodeGroup) -> None:
        while not g.finished:
            starts = self.prepare(g)
            step_lanes, actions, _ = self._act_here(g)
            self.step(g, starts, step_lanes, actions)

    def pipelined(self, groups: list[_EpisodeGroup], threads: int) -> None:
        """Alternate the two groups: while one steps its envs here, the other's actions are computed meanwhile."""
        with concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="gcrl-hpo-policy", initializer=torch.set_num_threads, initargs=(threads,)
        ) as executor:
            acted: list[tuple[np.ndarray, np.ndarray | None, float] | None] = [None, None]
            turn = 0
            while not all(g.finished for g in groups):
                g, other = groups[turn], groups[1 - turn]
                if g.finished:  # one half is left: run it serially
                    self.serial(other)
                    break
                future = executor.submit(self.act, other) if not other.finished else None
                step_lanes, actions, _ = acted[turn] or self._act_here(g)
                acted[turn] = None
                self.step(g, self.prepare(g), step_lanes, actions)
                if future is not None:
                    start = time.perf_counter()
                    acted[1 - turn] = future.result()
                    self.policy_wait_seconds += time.perf_counter() - start
                    self._count(acted[1 - turn])
                turn = 1 - turn


class _BatchedPolicy:
    """clip(μ(s, g), −1, 1) of live episodes grouped by member into ``[U, B, obs]``, rounded to float32."""

    def __init__(self, agent: Any, params: torch.Tensor, member_ids: np.ndarray, dtype: torch.dtype):
        self.agent = agent
        self.device = params.device
        self.dtype = dtype
        layout: ParamLayout = agent.layout
        if "actor" in layout.groups:
            self.layout = layout.sub_layout("actor")
            rows = params[:, layout.group_slice("actor")]
        else:
            self.layout, rows = layout, params
        self.rows = rows.detach().to(dtype=dtype)
        self._key: tuple[int, ...] | None = None
        self._slot_members = np.zeros(0, np.int64)
        self._views: dict[str, torch.Tensor] = {}
        self._slot = np.full(params.shape[0], -1)

    def _views_for(self, members: np.ndarray) -> dict[str, torch.Tensor]:
        key = tuple(members.tolist())
        if key != self._key:
            index = torch.as_tensor(members, device=self.device)
            self._views = self.layout.unpack(self.rows.index_select(0, index))
            self._key = key
            self._slot_members = members
            self._slot[:] = -1
            self._slot[members] = np.arange(members.size)
        return self._views

    @torch.no_grad()
    def __call__(
        self, lane_members: np.ndarray, obs: np.ndarray, goals: np.ndarray, unfinished: np.ndarray
    ) -> np.ndarray:
        """Actions ``[L, act]`` float32 for L live lanes of members ``lane_members`` ``[L]``.

        The batch holds every member with unfinished episodes (a fixed set between members finishing, so the
        member-subset views are rebuilt at most M times), each padded to the largest live count B.
        """
        views = self._views_for(np.flatnonzero(unfinished))
        slots = self._slot[lane_members]
        order = np.argsort(slots, kind="stable")
        sorted_slots = slots[order]
        group_start = np.searchsorted(sorted_slots, sorted_slots, side="left")
        rows = np.empty_like(slots)
        rows[order] = np.arange(slots.size) - group_start
        batch = int(rows.max()) + 1
        obs_buf = np.zeros((len(self._slot_members), batch, obs.shape[1]))
        goal_buf = np.zeros_like(obs_buf)
        obs_buf[slots, rows] = obs
        goal_buf[slots, rows] = goals
        obs_t = torch.from_numpy(obs_buf).to(self.device, self.dtype)
        goal_t = torch.from_numpy(goal_buf).to(self.device, self.dtype)
        mean = self.agent.actor_mean(views, obs_t, goal_t)
        index_s = torch.as_tensor(slots, device=self.device)
        index_r = torch.as_tensor(rows, device=self.device)
        return mean[index_s, index_r].clamp(-1.0, 1.0).to(torch.float32).cpu().numpy()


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


__all__ = [
    "BUTTON_DISTANCE",
    "EpisodeOutcome",
    "EvaluationResult",
    "RolloutEvaluator",
    "WorkerError",
    "episode_seeds",
    "evaluate_members",
    "goal_distance_fn",
    "normalized_distance_return",
]
