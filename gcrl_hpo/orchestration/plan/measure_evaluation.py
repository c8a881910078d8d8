"""The torch measurement of evaluation: the env's and the policy's costs of a :class:`RolloutEvaluator`.

:func:`measure_evaluation` runs short rollouts of freshly initialised members twice (two episode lengths, two member
counts, policy inference not overlapped) and fits env seconds per step and per episode, and the batched policy call
as ``c0 + c1·U`` for U members, into an :class:`~gcrl_hpo.orchestration.plan.results.EvaluationRate`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.names import DatasetName
from gcrl_hpo.landscape.spec import OGBENCH_TASKS, LandscapeSpec
from gcrl_hpo.orchestration.plan.machine import rss_bytes
from gcrl_hpo.orchestration.plan.results import EvaluationRate

__all__ = ["EVAL_MEASURE_LANES", "EVAL_MEASURE_STEPS", "measure_evaluation"]

#: Lanes (env instances) the evaluation measurement builds at most: manipulation envs take ~0.8 s each to build.
EVAL_MEASURE_LANES = {"maze": 16, "manipulation": 4}
#: Env steps of the longer evaluation measurement run.
EVAL_MEASURE_STEPS = 800


@dataclass(frozen=True)
class _Runs:
    """The two measurement runs: ``members_a`` members for ``short_steps``, then ``members_b`` for ``long_steps``,
    each member with ``tasks × episodes_per_task`` live episodes."""

    members_a: int
    members_b: int
    tasks: int
    episodes_per_task: int
    short_steps: int
    long_steps: int

    @property
    def live(self) -> int:
        return self.tasks * self.episodes_per_task


def _measurement_runs(
    name: DatasetName, per_member: int, max_envs: int, batch_members: int, episode_steps: int
) -> _Runs:
    """The runs' sizes: the real batch's live episodes per member, within the measurement's lane cap."""
    lanes = min(batch_members * per_member, max_envs)
    live = min(per_member, max(1, round(lanes / min(batch_members, lanes))))  # live episodes per member
    cap = EVAL_MEASURE_LANES["maze" if name.is_maze else "manipulation"]
    # Two member counts (for the policy's c0 + c1·U) within the lane cap: fewer live episodes per member if need be.
    members_a = min(batch_members, max(2, cap // live))
    live = max(1, min(live, cap // members_a))
    tasks = min(OGBENCH_TASKS, live)
    episodes_per_task = max(1, live // tasks)
    live = tasks * episodes_per_task
    members_b = max(1, members_a // 2)
    long_steps = min(episode_steps, max(2, EVAL_MEASURE_STEPS // (members_b * live)))
    short_steps = max(1, long_steps // 2)
    return _Runs(members_a, members_b, tasks, episodes_per_task, short_steps, long_steps)


def _run(
    spec: LandscapeSpec,
    name: DatasetName,
    agent: Agent,
    device: torch.device,
    members: int,
    steps: int,
    runs: _Runs,
    threads: int | None,
    measure_rss: bool,
    progress: Callable[[str], None],
) -> tuple[dict[str, Any], int]:
    """One rollout of ``members`` fresh members with episodes of ``steps`` steps: its costs, and (with
    ``measure_rss``) the RSS growth per live episode while the evaluator holds its lanes (else 0)."""
    from gcrl_hpo.evaluation import RolloutEvaluator

    live = runs.live
    progress(f"evaluation: {members} member(s) × {live} episode(s) of {steps} steps on {name.env_name}")
    params = agent.layout.init(range(members), device)
    rss_before = rss_bytes()
    rss_lane = 0
    with RolloutEvaluator(
        name.name,
        max_episode_steps=steps,
        policy_dtype=spec.evaluation.torch_policy_dtype,
        overlap=False,
        policy_threads=threads,
    ) as evaluator:
        result = evaluator.evaluate(
            agent, params, runs.episodes_per_task, spec.evaluation.eval_seed, task_ids=tuple(range(1, runs.tasks + 1))
        )
        if measure_rss:
            rss_lane = max(0, rss_bytes() - rss_before) // (members * live)
    run = {
        "members": members,
        "episodes": members * live,
        "episode_steps": steps,
        "env_steps": result.env_steps,
        "env_seconds": result.env_seconds,
        "policy_seconds": result.policy_seconds,
        "policy_calls": result.policy_calls,
        "setup_seconds": result.setup_seconds,
    }
    return run, rss_lane


def _env_fit(ra: dict[str, Any], rb: dict[str, Any]) -> tuple[float, float]:
    """``(seconds per step, seconds per episode)`` of env seconds = a · episodes + b · steps, from the two runs
    (different episode lengths); the mean seconds per step (and none per episode) where that fit fails."""
    det = ra["episodes"] * rb["env_steps"] - rb["episodes"] * ra["env_steps"]
    per_episode = 0.0
    per_step = (ra["env_seconds"] + rb["env_seconds"]) / max(1, ra["env_steps"] + rb["env_steps"])
    if det != 0:
        a = (ra["env_seconds"] * rb["env_steps"] - rb["env_seconds"] * ra["env_steps"]) / det
        b = (ra["episodes"] * rb["env_seconds"] - rb["episodes"] * ra["env_seconds"]) / det
        if a >= 0 and b > 0:
            per_episode, per_step = a, b
    return per_step, per_episode


def _policy_fit(ra: dict[str, Any], rb: dict[str, Any], members_a: int, members_b: int) -> tuple[float, float]:
    """``(c0, c1)`` of seconds per policy call = c0 + c1 · U (U members in the call), from the two member counts."""
    pa = ra["policy_seconds"] / max(1, ra["policy_calls"])
    pb = rb["policy_seconds"] / max(1, rb["policy_calls"])
    if members_a != members_b:
        c1 = max(0.0, (pa - pb) / (members_a - members_b))
        c0 = max(0.0, pa - c1 * members_a)
    else:  # one member count: all of it per member (the larger batches then cost more, not less)
        c0, c1 = 0.0, max(pa, pb) / members_a
    return c0, c1


def measure_evaluation(
    spec: LandscapeSpec,
    name: DatasetName,
    agent: Agent,
    device: torch.device,
    batch_members: int,
    episode_steps: int,
    progress: Callable[[str], None],
) -> tuple[EvaluationRate, int]:
    """The evaluation costs (see :mod:`gcrl_hpo.orchestration.plan`) and the host bytes one env lane takes."""
    from gcrl_hpo.evaluation import DEFAULT_MAX_ENVS_MANIPULATION, DEFAULT_MAX_ENVS_MAZE

    per_member = OGBENCH_TASKS * spec.evaluation.episodes_per_task
    max_envs = DEFAULT_MAX_ENVS_MAZE if name.is_maze else DEFAULT_MAX_ENVS_MANIPULATION
    runs = _measurement_runs(name, per_member, max_envs, batch_members, episode_steps)
    overlap = (os.cpu_count() or 1) >= 2
    threads = max(1, torch.get_num_threads() - 1) if overlap else None
    ra, rss_lane = _run(spec, name, agent, device, runs.members_a, runs.short_steps, runs, threads, True, progress)
    rb, _ = _run(spec, name, agent, device, runs.members_b, runs.long_steps, runs, threads, False, progress)
    per_step, per_episode = _env_fit(ra, rb)
    c0, c1 = _policy_fit(ra, rb, runs.members_a, runs.members_b)
    rate = EvaluationRate(
        episode_steps=episode_steps,
        episodes_per_member=per_member,
        max_envs=max_envs,
        overlap=overlap,
        env_seconds_per_step=per_step,
        env_seconds_per_episode=per_episode,
        policy_seconds_fixed=c0,
        policy_seconds_per_member=c1,
        setup_seconds_per_lane=(ra["setup_seconds"] + rb["setup_seconds"]) / (ra["episodes"] + rb["episodes"]),
        measured={"runs": [ra, rb], "live_episodes_per_member": runs.live, "policy_threads": threads},
    )
    return rate, rss_lane
