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

Layout: :mod:`~gcrl_hpo.evaluation.distances` (R_dist, goal distances), :mod:`~gcrl_hpo.evaluation.lanes` (env
instances and per-episode seeding), :mod:`~gcrl_hpo.evaluation.pool` (worker processes),
:mod:`~gcrl_hpo.evaluation.rollout` (the evaluator), :mod:`~gcrl_hpo.evaluation.rollout_schedule` (which lane runs
which episode, serial or overlapped), :mod:`~gcrl_hpo.evaluation.batched_policy` (the batched actor call),
:mod:`~gcrl_hpo.evaluation.result` (its result).
"""

from __future__ import annotations

from gcrl_hpo.evaluation.distances import BUTTON_DISTANCE, MAZE_FAMILIES, goal_distance_fn, normalized_distance_return
from gcrl_hpo.evaluation.lanes import EpisodeOutcome, episode_seeds
from gcrl_hpo.evaluation.pool import WorkerError
from gcrl_hpo.evaluation.result import EvaluationResult
from gcrl_hpo.evaluation.rollout import (
    DEFAULT_MAX_ENVS_MANIPULATION,
    DEFAULT_MAX_ENVS_MAZE,
    RolloutEvaluator,
    evaluate_members,
)

__all__ = [
    "BUTTON_DISTANCE",
    "DEFAULT_MAX_ENVS_MANIPULATION",
    "DEFAULT_MAX_ENVS_MAZE",
    "MAZE_FAMILIES",
    "EpisodeOutcome",
    "EvaluationResult",
    "RolloutEvaluator",
    "WorkerError",
    "episode_seeds",
    "evaluate_members",
    "goal_distance_fn",
    "normalized_distance_return",
]
