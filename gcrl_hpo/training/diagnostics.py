"""Policy-extraction diagnostics of trained members, computed where the parameters are (paper, "Policy-extraction
diagnostics" and "Diagnostic measurement"; appendix "Robustness and Sensitivity Analyses").

At the end of every trial, every member (one (configuration, seed) pair of the batched model) is probed with its
agent's AWR advantage ``A_alg(s, a, s', g)`` (:meth:`~gcrl_hpo.agents.base.Agent.advantage`) on the fixed probe of
:mod:`gcrl_hpo.training.diagnostic_probe` (N = M_b · B anchors, each with its matched goal g⁺ and K negatives).

For every member and batch m this gives ``A⁺ [B]`` and ``A⁻ [B, K]``, reduced by the pure functions of
:mod:`gcrl_hpo.metrics.goal_discrimination` and :mod:`gcrl_hpo.metrics.awr_concentration` to the per-batch
diagnostics D(λ, k, T, m):

* ``fr_auc`` = Pr(ΔA^FR > 0) and ``gap`` = E[ΔA^FR], ΔA^FR_ij = A(s_i, a_i, g_i⁺) − A(s_i, a_i, g_ij⁻)
  (:func:`~gcrl_hpo.metrics.goal_discrimination.future_random_separation`);
* ``mrr`` = B⁻¹ Σ_i 1/r_i, r_i the rank of g_i⁺ among the K + 1 candidates (fractional ranks for ties;
  :func:`~gcrl_hpo.metrics.goal_discrimination.mean_reciprocal_rank`); a random ranking gives H_256/256 ≈ 0.024;
* ``ess``, ``top5``, ``saturation`` of w_i = min{exp(α A⁺_i), w_max} with the member's α and w_max = 100
  (:func:`~gcrl_hpo.metrics.awr_concentration.awr_concentration`); AWR-only: NaN for an agent whose ``extractor`` is not
  ``"awr"`` (DDPG+BC weighs no samples); HIQL's per-level ones come from
  :mod:`gcrl_hpo.training.level_diagnostics`.

A member's value of each diagnostic is the mean over the M_b batches, D(λ, k) = M_b⁻¹ Σ_m D(λ, k, T, m) (the inner
mean of the appendix's D̃(λ)); the per-batch values are kept as well.

Raw arrays (what the appendix tables need and the scalars cannot give back): the matched-goal advantages
``A⁺ [N]`` per member (the w_max sweep and the normalisation check concatenate them over seeds and batches; seed rank
stability correlates them across seeds — all members of a trial, indeed of a landscape, are evaluated on the same
anchors and matched goals, so A⁺ *is* the "shared batch" the seed Spearman r needs), the matched-goal ranks r_i and
the per-anchor FR win rate and mean ΔA (to recompute MRR, FR-AUC and Gap over any subset), and — for mazes only —
the probe's Euclidean oracle advantage A*(s, s', g⁺), shared by all members. They are written by
:mod:`gcrl_hpo.storage.raw_arrays`.

Diverged (inactive) members are not evaluated: their diagnostics are NaN and their raw arrays NaN rows. Neither are
the members of an agent that learns no value (GCBC, :attr:`~gcrl_hpo.agents.base.Agent.has_value`): there is no
advantage to probe, and every diagnostic is NaN (the analysis prints them n/a).

Cost: at most M · N · (K + 1) = M · 655 360 advantage evaluations (the distinct (anchor, goal) pairs), batched over
members and chunked over pairs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.metrics.awr_concentration import PAPER_W_MAX, awr_concentration
from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES, LEVEL_DIAGNOSTIC_NAMES
from gcrl_hpo.metrics.goal_discrimination import future_random_separation, matched_ranks, mean_reciprocal_rank
from gcrl_hpo.storage.raw_arrays import ARTIFACT_FORMAT
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches
from gcrl_hpo.training.level_diagnostics import level_concentrations

__all__ = ["MemberDiagnostics", "compute_diagnostics"]

#: Float32 elements one hidden activation of a chunk may hold (bounds the memory of one forward call).
_CHUNK_ELEMENTS = 1 << 23


@dataclass
class MemberDiagnostics:
    """Diagnostics of M members (rows follow the ``params`` rows given to :func:`compute_diagnostics`).

    Attributes:
        scalars: ``{name: [M] float64}`` for :data:`DIAGNOSTIC_NAMES` (and for HIQL
            :data:`~gcrl_hpo.metrics.diagnostic_names.LEVEL_DIAGNOSTIC_NAMES`), the mean over the M_b batches.
        per_batch: ``{name: [M, M_b] float64}``, D(λ, k, T, m).
        adv_matched: A⁺ ``[M, N]`` float32 (anchor n = m · B + i).
        matched_rank: r_n ``[M, N]`` float32, rank of g_n⁺ among its K + 1 candidates (1 = best, ties averaged).
        fr_win_rate: ``[M, N]`` float32, K⁻¹ Σ_j 1[ΔA^FR_nj > 0].
        fr_mean_delta: ``[M, N]`` float32, K⁻¹ Σ_j ΔA^FR_nj.
        temperatures: α ``[M]``. w_max: the clip, a float (every member's) or ``[M]`` float64 (members with their
            own w_max, :mod:`gcrl_hpo.agents.hyper`). evaluated: ``[M]`` bool, False for diverged members (NaN rows)
            and members whose advantages were not finite.
        oracle_advantage: ``[N]`` A*(s, s', g⁺) (mazes) or ``None``; shared by all members.
        batches: the probe data's sizes and fingerprint (``num_batches``, ``batch_size``, ``num_negatives``,
            ``negatives``, ``seed``, ``fingerprint``).
    """

    scalars: dict[str, np.ndarray]
    per_batch: dict[str, np.ndarray]
    adv_matched: np.ndarray
    matched_rank: np.ndarray
    fr_win_rate: np.ndarray
    fr_mean_delta: np.ndarray
    temperatures: np.ndarray
    w_max: float | np.ndarray
    evaluated: np.ndarray
    oracle_advantage: np.ndarray | None
    batches: dict[str, Any]

    @property
    def num_members(self) -> int:
        return int(self.adv_matched.shape[0])

    def select(self, rows: Sequence[int]) -> MemberDiagnostics:
        """The diagnostics of members ``rows`` (e.g. one configuration's seeds), in that order."""
        index = np.asarray(list(rows), dtype=np.int64)
        return dataclasses.replace(
            self,
            scalars={k: v[index] for k, v in self.scalars.items()},
            per_batch={k: v[index] for k, v in self.per_batch.items()},
            adv_matched=self.adv_matched[index],
            matched_rank=self.matched_rank[index],
            fr_win_rate=self.fr_win_rate[index],
            fr_mean_delta=self.fr_mean_delta[index],
            temperatures=self.temperatures[index],
            w_max=self.w_max[index] if isinstance(self.w_max, np.ndarray) else self.w_max,
            evaluated=self.evaluated[index],
        )

    def per_member(self) -> dict[str, list[float]]:
        """``{name: [value per member]}`` as Python floats (NaN for members not evaluated)."""
        return {name: [float(v) for v in values] for name, values in self.scalars.items()}

    def arrays(self, seeds: Sequence[int] | None = None) -> dict[str, np.ndarray]:
        """Every array as a flat ``{name: ndarray}`` (no object dtypes), the content of the raw-array artifact.

        Keys: ``format``, ``seeds`` ``[S]`` (if given), ``awr_temperature`` ``[S]``, ``w_max`` (a scalar, or ``[S]``
        where members have their own), ``evaluated`` ``[S]``,
        each diagnostic ``<name>`` ``[S]`` and ``<name>_per_batch`` ``[S, M_b]``, ``adv_matched``, ``matched_rank``,
        ``fr_win_rate``, ``fr_mean_delta`` ``[S, N]``, ``oracle_advantage`` ``[N]`` (mazes only), and the probe's
        ``num_batches``, ``batch_size``, ``num_negatives``, ``negatives``, ``probe_seed``, ``fingerprint``.
        """
        out: dict[str, np.ndarray] = {"format": np.array(ARTIFACT_FORMAT)}
        if seeds is not None:
            if len(seeds) != self.num_members:
                raise ValueError(f"{len(seeds)} seeds for {self.num_members} members")
            out["seeds"] = np.asarray(list(seeds), dtype=np.int64)
        out["awr_temperature"] = self.temperatures.astype(np.float64)
        if isinstance(self.w_max, np.ndarray):
            out["w_max"] = self.w_max.astype(np.float64)
        else:
            out["w_max"] = np.array(float(self.w_max))
        out["evaluated"] = self.evaluated.astype(bool)
        for name, values in self.scalars.items():
            out[name] = values.astype(np.float64)
            out[f"{name}_per_batch"] = self.per_batch[name].astype(np.float64)
        out["adv_matched"] = self.adv_matched.astype(np.float32)
        out["matched_rank"] = self.matched_rank.astype(np.float32)
        out["fr_win_rate"] = self.fr_win_rate.astype(np.float32)
        out["fr_mean_delta"] = self.fr_mean_delta.astype(np.float32)
        if self.oracle_advantage is not None:
            out["oracle_advantage"] = self.oracle_advantage.astype(np.float32)
        out["num_batches"] = np.array(int(self.batches["num_batches"]))
        out["batch_size"] = np.array(int(self.batches["batch_size"]))
        out["num_negatives"] = np.array(int(self.batches["num_negatives"]))
        out["negatives"] = np.array(str(self.batches["negatives"]))
        out["probe_seed"] = np.array(int(self.batches["seed"]))
        out["fingerprint"] = np.array(str(self.batches["fingerprint"]))
        return out


def _pairs_per_call(agent: Agent, members: int, chunk: int | None) -> int:
    if chunk is not None:
        if isinstance(chunk, bool) or int(chunk) < 1:
            raise ValueError(f"chunk = {chunk!r}: must be a positive number of (anchor, goal) pairs per forward call")
        return int(chunk)
    # The widest layer output of the layout (hidden widths, latent dimensions) bounds one row's activations;
    # ~4 activations of this width per (member, pair) row: s and s' through a two-headed ensemble.
    width = max([agent.obs_dim, *(spec.shape[-1] for spec in agent.layout.specs if spec.shape)])
    return max(1, _CHUNK_ELEMENTS // (4 * width * members))


@torch.no_grad()
def _pair_advantages(
    agent: Agent, views: dict[str, torch.Tensor], batches: DiagnosticBatches, members: int, per_call: int
) -> torch.Tensor:
    """A(s_i, a_i, s'_i, g) of every distinct pair (i, g): ``[M, U]`` float32 on ``batches.device``."""
    device = batches.device
    anchor = torch.from_numpy(batches.pair_anchor).to(device)
    goal = torch.from_numpy(batches.pair_goal).to(device)
    out = torch.empty(members, batches.num_pairs, dtype=torch.float32, device=device)

    def rows(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        return table[index].unsqueeze(0).expand(members, index.shape[0], table.shape[1])

    for lo in range(0, batches.num_pairs, per_call):
        hi = min(lo + per_call, batches.num_pairs)
        i, g = anchor[lo:hi], goal[lo:hi]
        adv = agent.advantage(
            views,
            rows(batches.states, i),
            rows(batches.actions_table, i),
            rows(batches.states, i + 1),
            rows(batches.states, g),
        )
        out[:, lo:hi] = adv.float()
    return out


def _member_w_max(w_max: float | torch.Tensor | Sequence[float] | np.ndarray, members: int) -> float | np.ndarray:
    """``w_max`` as a float (a scalar given) or a per-member ``[M]`` float64 array (each value > 0)."""
    if isinstance(w_max, torch.Tensor):
        w_max = w_max.detach().cpu().double().numpy()
    values = np.asarray(w_max, dtype=np.float64)
    if values.ndim == 0:
        return float(values)
    values = values.reshape(-1)
    if values.shape[0] != members:
        raise ValueError(f"{values.shape[0]} w_max values for {members} members")
    if not np.all(values > 0):
        raise ValueError(f"w_max must be > 0 for every member, got {values.tolist()}")
    return values


def _member_vector(values: Any, members: int, dtype: type, what: str) -> np.ndarray:
    """``values`` (a tensor, an array or a sequence) as a ``[M]`` numpy vector of ``dtype``, checked for length."""
    array = np.asarray(values.detach().cpu().numpy() if isinstance(values, torch.Tensor) else values, dtype=dtype)
    array = array.reshape(-1)
    if array.shape[0] != members:
        raise ValueError(f"{array.shape[0]} {what} for {members} members")
    return array


def compute_diagnostics(
    agent: Agent,
    params: torch.Tensor,
    batches: DiagnosticBatches,
    temperatures: torch.Tensor | Sequence[float] | np.ndarray,
    w_max: float | torch.Tensor | Sequence[float] | np.ndarray = PAPER_W_MAX,
    active: torch.Tensor | Sequence[bool] | np.ndarray | None = None,
    chunk: int | None = None,
    level_temperatures: dict[str, Any] | None = None,
) -> MemberDiagnostics:
    """FR-AUC, Gap, MRR, ESS, Top-5 and saturation mass of every member, and the raw arrays behind them.

    All active members are evaluated together: one batched forward per chunk of the probe's distinct (anchor, goal)
    pairs (≤ N · (K + 1)), scattered back to ``[M, B, K + 1]`` per batch and reduced per member by the functions of
    :mod:`gcrl_hpo.metrics.goal_discrimination` and :mod:`gcrl_hpo.metrics.awr_concentration`. A member's numbers
    depend only on its own parameter row and α.

    Args:
        agent: the members' agent (its :meth:`~gcrl_hpo.agents.base.Agent.advantage` is A_alg).
        params: ``[M, P]`` flat parameters (on ``batches.device``).
        batches: the fixed probe data (:meth:`DiagnosticBatches.build`).
        temperatures: α ``[M]``, each member's AWR temperature.
        w_max: the AWR weight ceiling (100 in the paper; the trained clip): one float, or ``[M]`` (an array or a
            tensor) for members trained with their own w_max (e.g. ``trainer.hyper["w_max"]``).
        level_temperatures: HIQL only, ``{"low": [M], "high": [M]}`` the levels' temperatures α_l, α_h (default:
            ``temperatures`` for both); with them the result also holds
            :data:`~gcrl_hpo.metrics.diagnostic_names.LEVEL_DIAGNOSTIC_NAMES`
            (:mod:`gcrl_hpo.training.level_diagnostics`).
        active: ``[M]`` bool, False for diverged members (NaN diagnostics, not evaluated); default all.
        chunk: (anchor, goal) pairs per forward call (per member); default from a memory budget (~32 MiB per
            activation tensor).

    Returns:
        :class:`MemberDiagnostics` with rows in ``params`` order.
    """
    if params.ndim != 2:
        raise ValueError(f"params must be [M, P], got {tuple(params.shape)}")
    members = int(params.shape[0])
    alpha = _member_vector(temperatures, members, float, "temperatures")
    clip = _member_w_max(w_max, members)
    mask = np.ones(members, dtype=bool) if active is None else _member_vector(active, members, bool, "active flags")
    names = DIAGNOSTIC_NAMES + (LEVEL_DIAGNOSTIC_NAMES if agent.hierarchical else ())
    result = _unevaluated(names, members, batches, alpha, clip)
    rows = np.flatnonzero(mask) if agent.has_value else np.zeros(0, dtype=np.int64)
    if rows.size:
        views = agent.layout.unpack(params[torch.as_tensor(rows, device=params.device)])
        per_call = _pairs_per_call(agent, int(rows.size), chunk)
        pairs = _pair_advantages(agent, views, batches, int(rows.size), per_call)
        # A finite network with non-finite advantages is reported as not evaluated (NaN) too.
        finite = torch.isfinite(pairs).all(dim=1).cpu().numpy()
        result.evaluated[rows[finite]] = True
        if agent.hierarchical:
            levels = {
                level: _member_vector((level_temperatures or {}).get(level, alpha), members, float, f"{level} α")
                for level in ("low", "high")
            }
            found = level_concentrations(agent, views, batches, rows, levels, clip, members, per_call)
            for name, values in found.items():
                result.per_batch[name][rows[finite]] = values[rows[finite]]
        awr = getattr(agent.config, "extractor", "awr") == "awr"
        _fill_rows(result, pairs[torch.as_tensor(finite, device=pairs.device)], rows[finite], batches, awr)
    result.scalars = {name: values.mean(axis=1) for name, values in result.per_batch.items()}
    return result


def _unevaluated(
    names: Sequence[str], members: int, batches: DiagnosticBatches, alpha: np.ndarray, clip: float | np.ndarray
) -> MemberDiagnostics:
    """The diagnostics of ``members`` members none of which is evaluated yet: every number NaN."""
    n = batches.num_anchors

    def nan_rows() -> np.ndarray:
        return np.full((members, n), np.nan, dtype=np.float32)

    per_batch = {name: np.full((members, batches.num_batches), math.nan) for name in names}
    return MemberDiagnostics(
        scalars={name: values.mean(axis=1) for name, values in per_batch.items()},
        per_batch=per_batch,
        adv_matched=nan_rows(),
        matched_rank=nan_rows(),
        fr_win_rate=nan_rows(),
        fr_mean_delta=nan_rows(),
        temperatures=alpha,
        w_max=clip,
        evaluated=np.zeros(members, dtype=bool),
        oracle_advantage=batches.oracle_advantage,
        batches={
            "num_batches": batches.num_batches,
            "batch_size": batches.batch_size,
            "num_negatives": batches.num_negatives,
            "negatives": batches.negatives,
            "seed": batches.seed,
            "fingerprint": batches.fingerprint,
        },
    )


def _fill_rows(
    result: MemberDiagnostics, pairs: torch.Tensor, rows: np.ndarray, batches: DiagnosticBatches, awr: bool
) -> None:
    """Write members ``rows``' per-batch diagnostics and raw arrays into ``result`` from their pair advantages
    ``pairs`` ``[len(rows), U]``, one validation batch at a time (scattered to ``[B, K + 1]``, column 0 the matched
    goal)."""
    inverse = torch.from_numpy(batches.pair_inverse).to(pairs.device)
    b = batches.batch_size
    for m in range(batches.num_batches):
        span = slice(m * b, (m + 1) * b)
        block = pairs[:, inverse[span]].cpu().numpy()  # [rows, B, K + 1]
        for pos, row in enumerate(rows):
            matched, negatives = block[pos, :, 0], block[pos, :, 1:]
            clip = float(result.w_max[row]) if isinstance(result.w_max, np.ndarray) else result.w_max
            alpha = float(result.temperatures[row]) if awr else None
            for name, value in _batch_values(matched, negatives, alpha, clip).items():
                result.per_batch[name][row, m] = value
            delta = matched.astype(np.float64)[:, None] - negatives
            result.adv_matched[row, span] = matched
            result.matched_rank[row, span] = matched_ranks(matched, negatives)
            result.fr_win_rate[row, span] = np.mean(delta > 0, axis=1)
            result.fr_mean_delta[row, span] = np.mean(delta, axis=1)


def _batch_values(matched: np.ndarray, negatives: np.ndarray, alpha: float | None, clip: float) -> dict[str, float]:
    """One member's diagnostics on one validation batch, from ``A⁺ [B]`` and ``A⁻ [B, K]``; without ``alpha`` (an
    extractor that is not AWR) no concentration diagnostics (they stay NaN)."""
    fr = future_random_separation(matched, negatives)
    values = {"fr_auc": fr.fr_auc, "gap": fr.gap, "mrr": mean_reciprocal_rank(matched, negatives)}
    if alpha is not None:
        concentration = awr_concentration(matched, alpha, clip)
        values.update(ess=concentration.ess, top5=concentration.top5, saturation=concentration.saturation)
    return values
