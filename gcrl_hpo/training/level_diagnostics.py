"""HIQL's per-level AWR-weight diagnostics on the probe
(:data:`~gcrl_hpo.metrics.diagnostic_names.LEVEL_DIAGNOSTIC_NAMES`).

HIQL weighs samples twice, so its concentration diagnostics come per level, on the probe's anchors ``i`` and matched
goals ``g⁺ = s_{j⁺}`` (:class:`~gcrl_hpo.training.diagnostic_probe.DiagnosticBatches`), with ``k`` the agent's
``subgoal_steps`` and ``f(i)`` the anchor's last valid state, as the sampler draws them for training:

* low level: ``A_l = V(s', w) − V(s, w)``, ``w = s_{min(i + k, f(i))}``, weights ``min{exp(α_l A_l), w_max}``;
* high level: ``A_h = V(t, g⁺) − V(s, g⁺)``, ``t = s_{min(i + k, j⁺)}``, weights ``min{exp(α_h A_h), w_max}``;

each reduced per validation batch to ESS, Top-5 and Sat (:func:`~gcrl_hpo.metrics.awr_concentration.awr_concentration`),
named ``low_ess``, ``low_top5``, ``low_saturation``, ``high_ess``, ``high_top5``, ``high_saturation``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.metrics.awr_concentration import awr_concentration
from gcrl_hpo.metrics.diagnostic_names import LEVEL_DIAGNOSTIC_NAMES

__all__ = ["level_goal_indices", "level_concentrations"]


def level_goal_indices(batches: Any, subgoal_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``(w, t)`` ``[N]`` int64 state indices: the low level's subgoal ``min(i + k, f(i))`` and the high level's
    target ``min(i + k, j⁺)`` of every anchor."""
    if batches.trajectory_end is None:
        raise ValueError("the probe holds no trajectory ends (DiagnosticBatches.build records them)")
    ahead = batches.anchor_index + int(subgoal_steps)
    return np.minimum(ahead, batches.trajectory_end), np.minimum(ahead, batches.goal_index[:, 0])


def _member_rows(table: torch.Tensor, index: np.ndarray, members: int) -> torch.Tensor:
    """``table[index]`` for every member: ``[members, len(index), dim]`` (a view, no copy per member)."""
    picked = table[torch.from_numpy(np.ascontiguousarray(index)).to(table.device)]
    return picked.unsqueeze(0).expand(members, *picked.shape)


@torch.no_grad()
def level_concentrations(
    agent: Agent,
    views: dict[str, torch.Tensor],
    batches: Any,
    rows: np.ndarray,
    alphas: dict[str, np.ndarray],
    w_max: float | np.ndarray,
    members: int,
    pairs_per_call: int,
) -> dict[str, np.ndarray]:
    """``{name: [members, M_b]}`` of :data:`LEVEL_DIAGNOSTIC_NAMES`, NaN but for ``rows`` (the members of ``views``,
    in order) whose advantages are finite. ``alphas``: ``{"low": [members], "high": [members]}``."""
    nb, b, n = batches.num_batches, batches.batch_size, batches.num_anchors
    out = {name: np.full((members, nb), math.nan) for name in LEVEL_DIAGNOSTIC_NAMES}
    subgoal, target = level_goal_indices(batches, agent.config.subgoal_steps)
    anchor = batches.anchor_index
    advantages = {"low": np.empty((rows.size, n), np.float64), "high": np.empty((rows.size, n), np.float64)}
    step = max(1, pairs_per_call)
    for lo in range(0, n, step):
        part = slice(lo, min(lo + step, n))
        s, s_next, w, t, g = (
            _member_rows(batches.states, index[part], int(rows.size))
            for index in (anchor, anchor + 1, subgoal, target, batches.goal_index[:, 0])
        )
        advantages["low"][:, part] = agent.advantage(views, s, None, s_next, w).double().cpu().numpy()
        advantages["high"][:, part] = agent.high_advantage(views, s, t, g).double().cpu().numpy()
    for level, adv in advantages.items():
        for pos, row in enumerate(rows):
            if not np.isfinite(adv[pos]).all():
                continue
            clip = float(w_max[row]) if isinstance(w_max, np.ndarray) else float(w_max)
            for m in range(nb):
                conc = awr_concentration(adv[pos, m * b : (m + 1) * b], float(alphas[level][row]), clip)
                out[f"{level}_ess"][row, m] = conc.ess
                out[f"{level}_top5"][row, m] = conc.top5
                out[f"{level}_saturation"][row, m] = conc.saturation
    return out
