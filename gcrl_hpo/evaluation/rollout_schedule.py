"""Which lane runs which episode, round by round, for one evaluation: serially, or as two halves whose policy calls
overlap the other half's env steps."""

from __future__ import annotations

import concurrent.futures
import time
from collections import deque

import numpy as np
import torch

from gcrl_hpo.evaluation.batched_policy import BatchedPolicy
from gcrl_hpo.evaluation.lanes import Starts

__all__ = ["EpisodeGroup", "RolloutSchedule"]


class EpisodeGroup:
    """Some members' episodes on some lanes, with their own pending queue and batched policy."""

    def __init__(self, lanes: np.ndarray, episode_ids: list[int], member_mask: np.ndarray, policy: BatchedPolicy):
        self.lanes = lanes
        self.pending = deque(episode_ids)
        self.total = len(episode_ids)
        self.done = 0
        self.member_mask = member_mask
        self.policy = policy

    @property
    def finished(self) -> bool:
        return self.done >= self.total


class RolloutSchedule:
    """The lane bookkeeping of one :meth:`~gcrl_hpo.evaluation.rollout.RolloutEvaluator.evaluate` call, run serially
    or pipelined; ``advance(starts, step_lanes, actions)`` resets and steps the lanes (the evaluator's).

    Per round a group (1) assigns pending episodes to its free lanes, (2) computes the actions of its ready lanes
    (:meth:`act`, the only step that may run in a background thread: it reads only the group's own lanes and members)
    and (3) resets and steps its lanes (:meth:`step`, in this thread). Groups touch disjoint lanes and members.
    """

    def __init__(self, advance, episodes, tasks, seeds, num_lanes, obs_dim, results, progress) -> None:
        self.advance = advance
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

    def split(self, agent, params, member_ids: np.ndarray, dtype: torch.dtype, overlap: bool) -> list[EpisodeGroup]:
        """One group with everything, or two halves (by member when there are ≥ 2, else by episode)."""
        members = params.shape[0]

        def group(lanes: np.ndarray, ids: list[int]) -> EpisodeGroup:
            mask = np.zeros(members, bool)
            mask[sorted({self.episodes[i][0] for i in ids})] = True
            return EpisodeGroup(lanes, ids, mask, BatchedPolicy(agent, params, np.flatnonzero(mask), dtype))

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

    def prepare(self, g: EpisodeGroup) -> Starts:
        starts: Starts = []
        for lane in g.lanes[self.lane_episode[g.lanes] < 0]:
            if not g.pending:
                break
            index = g.pending.popleft()
            m, ti, e = self.episodes[index]
            self.lane_episode[lane], self.lane_member[lane] = index, m
            starts.append((int(lane), self.tasks[ti], self.seeds[(ti, e)]))
        return starts

    def act(self, g: EpisodeGroup) -> tuple[np.ndarray, np.ndarray | None, float]:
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

    def step(self, g: EpisodeGroup, starts: Starts, step_lanes: np.ndarray, actions: np.ndarray | None) -> None:
        start = time.perf_counter()
        started, stepped = self.advance(starts, step_lanes, actions)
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

    def _act_here(self, g: EpisodeGroup) -> tuple[np.ndarray, np.ndarray | None, float]:
        """:meth:`act` in this thread: the rollout waits for all of it."""
        acted = self.act(g)
        self._count(acted)
        self.policy_wait_seconds += acted[2]
        return acted

    def serial(self, g: EpisodeGroup) -> None:
        while not g.finished:
            starts = self.prepare(g)
            step_lanes, actions, _ = self._act_here(g)
            self.step(g, starts, step_lanes, actions)

    def pipelined(self, groups: list[EpisodeGroup], threads: int) -> None:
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
