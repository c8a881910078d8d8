"""The evaluation's policy: one batched actor call for the live episodes of many members."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.params import ParamLayout

__all__ = ["BatchedPolicy"]


class BatchedPolicy:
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
