"""Tests of batched rollout evaluation (gcrl_hpo.evaluation) on OGBench's pointmaze-medium and cube-single envs.

Tiny randomly initialised GCIVL actors (hidden (16, 16)) and short time limits keep the simulators cheap.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.params import ParamLayout, ParamSpec
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.data.loading import make_env
from gcrl_hpo.data.names import parse_dataset_name
from gcrl_hpo.evaluation import (
    EvaluationResult,
    RolloutEvaluator,
    episode_seeds,
    evaluate_members,
    normalized_distance_return,
)
from gcrl_hpo.evaluation.lanes import Lane

MAZE = "pointmaze-medium-navigate-v0"
CUBE = "cube-single-play-v0"
MAZE_OBS, MAZE_ACT = 2, 2
CUBE_OBS, CUBE_ACT = 28, 5
STEPS = 50
EPISODE_FIELDS = ("episode_success", "episode_r_dist", "episode_length", "initial_distance", "final_distance")


def tiny_gcivl(obs_dim: int, act_dim: int):
    config = GCIVL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16))
    return make_agent("gcivl", config, obs_dim, act_dim)


def assert_same_episodes(a: EvaluationResult, b: EvaluationResult, a_members=None, b_members=None) -> None:
    for field in EPISODE_FIELDS:
        x, y = getattr(a, field), getattr(b, field)
        x = x if a_members is None else x[a_members]
        y = y if b_members is None else y[b_members]
        np.testing.assert_array_equal(x, y, err_msg=field)


@pytest.fixture(scope="module")
def maze_setup():
    agent = tiny_gcivl(MAZE_OBS, MAZE_ACT)
    params = agent.layout.init([11, 12, 13])
    result = evaluate_members(agent, params, MAZE, episodes_per_task=1, seed=7, max_episode_steps=STEPS)
    return agent, params, result


class FakeAgent:
    """An ``Agent`` stand-in: a one-number actor group and a hand-written ``actor_mean``."""

    def __init__(self, obs_dim: int, action_dim: int, policy):
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.layout = ParamLayout([ParamSpec("actor/unused", (1,), init="zeros")])
        self.policy = policy
        self.calls: list[tuple[int, int]] = []

    def actor_mean(self, params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        assert observations.shape == goals.shape and observations.shape[0] == params["actor/unused"].shape[0]
        self.calls.append(tuple(observations.shape[:2]))
        return self.policy(observations, goals)


def maze_oracle(dataset: str):
    """A policy following OGBench's BFS subgoals of the ``dataset`` maze (row by row, in NumPy)."""
    maze = make_env(parse_dataset_name(dataset)).unwrapped

    def policy(obs: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        actions = torch.zeros_like(obs)
        for u in range(obs.shape[0]):
            for b in range(obs.shape[1]):
                xy, goal = obs[u, b].numpy(), goals[u, b].numpy()
                if maze.xy_to_ij(xy) == maze.xy_to_ij(goal):
                    target = goal
                else:
                    target = maze.get_oracle_subgoal(xy, goal)[0]
                actions[u, b] = torch.from_numpy(np.clip((target - xy) / 0.2, -1.0, 1.0))
        return actions

    return policy


# ---- R_dist ------------------------------------------------------------------------------------------------------


def test_normalized_distance_return_hand_cases():
    # d_0 = 4: steps at 4, 2, 0 -> 1 - d/d0 = 0, 0.5, 1 -> mean 0.5.
    assert normalized_distance_return([4.0, 4.0, 2.0, 0.0]) == pytest.approx(0.5)
    # Moving away is clipped at 0, overshooting the goal cannot exceed 1.
    assert normalized_distance_return([1.0, 3.0, 0.5]) == pytest.approx(0.25)
    assert normalized_distance_return([2.0, 0.0]) == 1.0
    # d_0 == 0: the episode starts at the goal.
    assert normalized_distance_return([0.0, 5.0, 5.0]) == 1.0
    with pytest.raises(ValueError):
        normalized_distance_return([1.0])


# ---- pointmaze: shapes, determinism, batching, workers, inactive members -------------------------------------------


def test_shapes_and_ranges(maze_setup):
    _, _, result = maze_setup
    assert result.success.shape == result.r_dist.shape == (3,)
    assert result.task_success.shape == result.task_r_dist.shape == (3, 5)
    for field in EPISODE_FIELDS:
        assert getattr(result, field).shape == (3, 5, 1), field
    assert result.task_ids == (1, 2, 3, 4, 5) and len(result.task_names) == 5
    assert np.all((result.episode_r_dist >= 0) & (result.episode_r_dist <= 1))
    assert np.all((result.episode_length >= 1) & (result.episode_length <= STEPS))
    assert result.env_steps == int(result.episode_length.sum())
    assert np.all(result.initial_distance > 0)
    assert not result.diverged.any()
    assert result.policy_calls > 0 and result.policy_seconds > 0 and result.env_seconds > 0
    # Common random numbers: every member faces the same starts and goals.
    np.testing.assert_array_equal(result.initial_distance[0], result.initial_distance[2])


def test_deterministic_and_independent_of_batch(maze_setup):
    agent, params, result = maze_setup
    again = evaluate_members(agent, params, MAZE, episodes_per_task=1, seed=7, max_episode_steps=STEPS)
    assert_same_episodes(result, again)
    # Member 1 alone (and with a small lane pool that runs its episodes one after another) = member 1 of the batch.
    alone = evaluate_members(agent, params[1:2], MAZE, 1, seed=7, max_episode_steps=STEPS, max_envs=2)
    assert_same_episodes(result, alone, a_members=[1], b_members=[0])
    # Policy alongside env stepping (by member halves, and by episode halves for one member) changes nothing.
    serial = evaluate_members(agent, params, MAZE, 1, seed=7, max_episode_steps=STEPS, overlap=False)
    assert_same_episodes(result, serial)
    for max_envs in (2, 3, None):
        piped = evaluate_members(
            agent, params, MAZE, 1, seed=7, max_episode_steps=STEPS, max_envs=max_envs, overlap=True
        )
        assert piped.overlapped
        assert_same_episodes(result, piped)
    one = evaluate_members(agent, params[1:2], MAZE, 1, seed=7, max_episode_steps=STEPS, max_envs=3, overlap=True)
    assert one.overlapped
    assert_same_episodes(result, one, a_members=[1], b_members=[0])
    other_seed = evaluate_members(agent, params[:1], MAZE, 1, seed=8, max_episode_steps=STEPS)
    assert not np.array_equal(other_seed.initial_distance[0], result.initial_distance[0])


def test_global_numpy_rng_untouched(maze_setup):
    agent, params, _ = maze_setup
    np.random.seed(123)
    expected = np.random.random(3)
    np.random.seed(123)
    evaluate_members(agent, params[:1], MAZE, 1, seed=0, max_episode_steps=5)
    np.testing.assert_array_equal(np.random.random(3), expected)


@pytest.mark.slow
def test_workers_match_in_process(maze_setup):
    agent, params, result = maze_setup
    with RolloutEvaluator(MAZE, num_workers=2, max_episode_steps=STEPS, max_envs=4) as evaluator:
        workers = evaluator.evaluate(agent, params, episodes_per_task=1, seed=7)
    assert_same_episodes(result, workers)


def test_inactive_members_are_skipped(maze_setup):
    agent, params, result = maze_setup
    active = torch.tensor([True, False, True])
    partial = evaluate_members(agent, params, MAZE, 1, seed=7, active=active, max_episode_steps=STEPS)
    np.testing.assert_array_equal(partial.diverged, [False, True, False])
    assert partial.success[1] == 0 and partial.r_dist[1] == 0
    assert not partial.episode_success[1].any() and not partial.episode_length[1].any()
    assert np.isnan(partial.initial_distance[1]).all()
    assert partial.env_steps == int(result.episode_length[[0, 2]].sum())
    assert_same_episodes(result, partial, a_members=[0, 2], b_members=[0, 2])


def test_progress_and_batched_policy_calls():
    calls: list[tuple[int, int]] = []

    def stay(obs: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(obs)

    agent = FakeAgent(MAZE_OBS, MAZE_ACT, stay)
    params = torch.zeros(4, 1)
    result = evaluate_members(
        agent, params, MAZE, 2, seed=3, max_episode_steps=10, progress=lambda d, t: calls.append((d, t)), overlap=False
    )
    # Zero actions: the point never moves, so d_t = d_0 and R_dist is exactly 0; every episode hits the time limit.
    assert np.all(result.episode_r_dist == 0.0) and np.all(result.episode_length == 10)
    np.testing.assert_array_equal(result.final_distance, result.initial_distance)
    assert calls[-1] == (40, 40) and all(t == 40 for _, t in calls)
    # One policy call per round for all 40 episodes in flight: [4 members, 10 episodes each].
    assert result.policy_calls == 10 and agent.calls == [(4, 10)] * 10
    assert not result.overlapped and result.policy_wait_seconds == pytest.approx(result.policy_seconds)

    # Overlapped: two halves (members 0, 2 and 1, 3), each with its own call per round, the same episodes.
    agent.calls.clear()
    calls.clear()
    overlapped = evaluate_members(
        agent, params, MAZE, 2, seed=3, max_episode_steps=10, progress=lambda d, t: calls.append((d, t)), overlap=True
    )
    assert overlapped.overlapped and overlapped.policy_calls == 20 and agent.calls == [(2, 10)] * 20
    assert calls[-1] == (40, 40)
    assert_same_episodes(result, overlapped)


def test_oracle_policy_reaches_goals():
    """A hand-written policy that follows OGBench's BFS subgoals succeeds on every task.

    Its R_dist stays well below 1 where the maze forces detours (R_dist uses the straight-line distance to the goal,
    which grows while the agent walks around a wall); on task 1 the path runs roughly towards the goal.
    """
    result = evaluate_members(FakeAgent(MAZE_OBS, MAZE_ACT, maze_oracle(MAZE)), torch.zeros(1, 1), MAZE, 1, seed=0)
    np.testing.assert_array_equal(result.episode_success, 1.0)
    assert np.all(result.episode_r_dist > 0.1) and np.all(result.episode_r_dist <= 1.0)
    assert result.episode_r_dist[0, 0, 0] > 0.5
    assert np.all(result.final_distance <= 1.0)  # pointmaze's goal tolerance
    assert np.all(result.episode_length < 1000)  # ended on success, before the time limit


def test_teleport_randomness_is_per_episode():
    """Teleport mazes draw the exit from the global np.random inside step(); identical members that step in
    lockstep (interleaved draws) must still get identical episodes."""
    agent = FakeAgent(MAZE_OBS, MAZE_ACT, maze_oracle("pointmaze-teleport-navigate-v0"))
    result = evaluate_members(
        agent, torch.zeros(3, 1), "pointmaze-teleport-navigate-v0", 1, seed=0, max_episode_steps=100, task_ids=[3]
    )
    assert result.episode_length[0, 0, 0] < 100  # this episode goes through a teleport and reaches the goal
    for m in (1, 2):
        assert_same_episodes(result, result, a_members=[0], b_members=[m])


def test_bad_arguments(maze_setup):
    agent, params, _ = maze_setup
    with pytest.raises(ValueError, match="params"):
        evaluate_members(agent, params[:, :-1], MAZE, 1, seed=0, max_episode_steps=5)
    with pytest.raises(ValueError, match="obs/action"):
        evaluate_members(tiny_gcivl(3, 2), torch.zeros(1, tiny_gcivl(3, 2).layout.total), MAZE, 1, seed=0)
    with pytest.raises(ValueError, match="task id"):
        evaluate_members(agent, params, MAZE, 1, seed=0, max_episode_steps=5, task_ids=[6])


# ---- cube: manipulation distance and deterministic resets ----------------------------------------------------------


def test_cube_episode_distance_and_determinism():
    agent = tiny_gcivl(CUBE_OBS, CUBE_ACT)
    params = agent.layout.init([5])
    with RolloutEvaluator(CUBE, max_envs=1, max_episode_steps=20) as evaluator:
        first = evaluator.evaluate(agent, params, episodes_per_task=1, seed=1, task_ids=[2])
        second = evaluator.evaluate(agent, params, episodes_per_task=1, seed=1, task_ids=[2])
        # OGBench samples the random actions of a manipulation reset from an unseeded action space; the episode's
        # seeds must still fix the goal observation.
        lane = evaluator._group.lanes[0]
        seeds = episode_seeds(1, 2, 0)
        goals = [lane.start(2, seeds)[1] for _ in range(2)]
    assert first.episode_length[0, 0, 0] == 20 and first.env_steps == 20
    assert first.initial_distance[0, 0, 0] > 0.05  # task 2 moves the cube ~0.2 m
    assert 0.0 <= first.episode_r_dist[0, 0, 0] <= 1.0
    assert_same_episodes(first, second)
    np.testing.assert_array_equal(goals[0], goals[1])
    assert isinstance(lane, Lane)
