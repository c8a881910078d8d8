"""Policy-extraction diagnostics of trained members, computed where the parameters are (paper, "Policy-extraction
diagnostics" and "Diagnostic measurement"; appendix "Robustness and Sensitivity Analyses").

At the end of every trial, every member (one (configuration, seed) pair of the batched model) is probed with its
agent's AWR advantage ``A_alg(s, a, s', g)`` (:meth:`~gcrl_hpo.agents.base.Agent.advantage`) on **fixed** validation
data that is the same for every member and configuration:

* anchors: ``M_b = 10`` batches of ``B = 256`` transitions ``(s_i, a_i, s'_i)`` of the ``-val`` split, drawn by
  :func:`~gcrl_hpo.data.sampler.validation_batches` (seed 0), ``N = M_b · B = 2560`` anchors in all;
* the **matched goal** ``g_i⁺`` of anchor i is its *actor goal* drawn with the agent's actor relabelling forced to
  future states of the same trajectory (``actor_p_trajgoal = 1``; uniform over the future unless the agent samples
  actor goals geometrically). This is the paper's "matched future goal", and the goal the AWR actor is trained on
  (OGBench's defaults already use ``actor_p_trajgoal = 1`` for every agent);
* the **negatives** ``g_ij⁻``, ``j = 1 … K``: by default (``negatives="cross"``) the paper's implementation, the
  ``B × B`` cross-goal matrix of the batch, whose negatives are the *other anchors'* matched goals (K = B − 1 = 255;
  :func:`~gcrl_hpo.metrics.extraction.split_cross_goal_matrix`'s layout); with ``negatives="random"``, K uniformly
  random valid states of the ``-val`` split, drawn independently for every anchor from a fixed seed. A landscape's
  spec names the kind (``[diagnostics] negative_goals``; a stored spec without it that carries ``negatives`` is
  ``"random"``), and
  the raw-array artifact records it (``negatives``, ``num_negatives``).

For every member and batch m this gives ``A⁺ [B]`` and ``A⁻ [B, K]``, reduced by the pure functions of
:mod:`gcrl_hpo.metrics.extraction` to the per-batch diagnostics D(λ, k, T, m):

* ``fr_auc`` = Pr(ΔA^FR > 0) and ``gap`` = E[ΔA^FR], ΔA^FR_ij = A(s_i, a_i, g_i⁺) − A(s_i, a_i, g_ij⁻)
  (:func:`~gcrl_hpo.metrics.extraction.future_random_separation`);
* ``mrr`` = B⁻¹ Σ_i 1/r_i, r_i the rank of g_i⁺ among the K + 1 candidates (fractional ranks for ties;
  :func:`~gcrl_hpo.metrics.extraction.mean_reciprocal_rank`); a random ranking gives H_256/256 ≈ 0.024;
* ``ess``, ``top5``, ``saturation`` of w_i = min{exp(α A⁺_i), w_max} with the member's α and w_max = 100
  (:func:`~gcrl_hpo.metrics.extraction.awr_concentration`); AWR-only: NaN for an agent whose ``extractor`` is not
  ``"awr"`` (DDPG+BC weighs no samples).

A member's value of each diagnostic is the mean over the M_b batches, D(λ, k) = M_b⁻¹ Σ_m D(λ, k, T, m) (the inner
mean of the appendix's D̃(λ)); the per-batch values are kept as well.

Raw arrays (what the appendix tables need and the scalars cannot give back): the matched-goal advantages
``A⁺ [N]`` per member (the w_max sweep and the normalisation check concatenate them over seeds and batches; seed rank
stability correlates them across seeds — all members of a trial, indeed of a landscape, are evaluated on the same
anchors and matched goals, so A⁺ *is* the "shared batch" the seed Spearman r needs), the matched-goal ranks r_i and
the per-anchor FR win rate and mean ΔA (to recompute MRR, FR-AUC and Gap over any subset), and — for mazes only —
the Euclidean oracle advantage A*(s, s', g⁺) = ‖p(s) − p(g⁺)‖ − ‖p(s') − p(g⁺)‖ on the anchors
(:func:`~gcrl_hpo.metrics.extraction.euclidean_progress_oracle`), shared by all members. ``p`` is the agent's
xy position, ``obs[:2]``: a pointmaze observation *is* the xy, an antmaze / humanoidmaze observation starts with the
torso's xy (qpos[:2]). Other datasets (manipulation, antsoccer, pixels) have no oracle.

Diverged (inactive) members are not evaluated: their diagnostics are NaN and their raw arrays NaN rows. Neither are
the members of an agent that learns no value (GCBC, :attr:`~gcrl_hpo.agents.base.Agent.has_value`): there is no
advantage to probe, and every diagnostic is NaN (the analysis prints them n/a).

Cost: at most M · N · (K + 1) = M · 655 360 advantage evaluations (the distinct (anchor, goal) pairs), batched over
members and chunked over pairs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.names import DatasetName, parse_dataset_name
from gcrl_hpo.data.sampler import GoalSamplingConfig, MemberBatchSampler
from gcrl_hpo.metrics.extraction import (
    DIAGNOSTIC_NAMES,
    LEVEL_DIAGNOSTIC_NAMES,
    PAPER_K,
    PAPER_W_MAX,
    awr_concentration,
    euclidean_progress_oracle,
    future_random_separation,
    matched_ranks,
    mean_reciprocal_rank,
)
from gcrl_hpo.storage.raw_arrays import (
    ARTIFACT_FORMAT,
    diagnostics_npz_bytes,
    json_diagnostics,
    read_diagnostics_npz,
)
from gcrl_hpo.training.level_diagnostics import level_concentrations

__all__ = [
    "ARTIFACT_FORMAT",
    "DIAGNOSTIC_NAMES",
    "DiagnosticBatches",
    "MemberDiagnostics",
    "compute_diagnostics",
    "diagnostics_npz_bytes",
    "json_diagnostics",
    "maze_xy_dims",
    "read_diagnostics_npz",
]

#: Spawn key of the random-negative generator (separate from the sampler's streams of the same seed).
_NEGATIVE_STREAM_TAG = 0x5A3D_0D1A
#: Families whose observation starts with the agent's xy position (the Euclidean oracle's p(s)).
_XY_FAMILIES = ("pointmaze", "antmaze", "humanoidmaze")
#: Float32 elements one hidden activation of a chunk may hold (bounds the memory of one forward call).
_CHUNK_ELEMENTS = 1 << 23

Negatives = Literal["random", "cross"]


def maze_xy_dims(dataset: DatasetName | str) -> int | None:
    """How many leading observation entries are the agent's position p(s) (2), or ``None`` without an oracle.

    Non-visual pointmaze (obs = xy), antmaze and humanoidmaze (obs[:2] = the torso's xy) have one; antsoccer (the
    task is the ball's position), the manipulation suites and pixel observations do not.
    """
    name = parse_dataset_name(dataset) if isinstance(dataset, str) else dataset
    return 2 if name.family in _XY_FAMILIES and not name.visual else None


def _fingerprint(*arrays: np.ndarray) -> str:
    digest = hashlib.sha256()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def _table(array: np.ndarray, device: torch.device) -> torch.Tensor:
    """A float32 host array as a tensor on ``device`` (shares memory on CPU unless the array is read-only)."""
    return torch.from_numpy(array if array.flags.writeable else array.copy()).to(device)


@dataclass
class DiagnosticBatches:
    """Fixed diagnostic data shared by every member: N = num_batches · B anchors, each with K + 1 candidate goals.

    Build it with :meth:`build`. Anchor n = m · B + i is transition i of validation batch m. Everything is held as
    indices into the ``-val`` split's tables (resident on the members' device), and the (anchor, goal) pairs are
    deduplicated: identical inputs are evaluated once (the advantage is a function of (s, a, s', g)), which only
    matters for small ``-val`` splits where anchors and goals repeat.

    Attributes:
        states: ``[S, obs_dim]`` float32, the ``-val`` observations. actions_table: ``[S, act_dim]`` float32.
        anchor_index: ``[N]`` int64 transition indices i_n (s = states[i_n], a = actions_table[i_n],
            s' = states[i_n + 1]).
        goal_index: ``[N, K + 1]`` int64 state indices of the candidates G_n: column 0 the matched goal g_n⁺ (the
            future-state actor goal), columns 1 … K the negatives g_nj⁻.
        pair_anchor, pair_goal: ``[U]`` int64 (numpy), the distinct (i_n, goal) pairs.
        pair_inverse: ``[N, K + 1]`` int64 (numpy), the pair of each (anchor, candidate).
        num_batches: M_b. batch_size: B. negatives: ``"random"`` or ``"cross"``. seed: the probe's seed.
        oracle_advantage: ``[N]`` float64 A*(s, s', g⁺) for mazes, else ``None``.
        fingerprint: sha256 of (s, a, s', g⁺) and the negatives' states: equal fingerprints, same probe.
        trajectory_end: ``[N]`` int64 f(i_n), the last valid state of each anchor's trajectory (HIQL's subgoals,
            :mod:`gcrl_hpo.training.level_diagnostics`).
    """

    states: torch.Tensor
    actions_table: torch.Tensor
    anchor_index: np.ndarray
    goal_index: np.ndarray
    pair_anchor: np.ndarray
    pair_goal: np.ndarray
    pair_inverse: np.ndarray
    num_batches: int
    batch_size: int
    negatives: Negatives
    seed: int
    oracle_advantage: np.ndarray | None
    fingerprint: str
    trajectory_end: np.ndarray | None = None

    @property
    def num_anchors(self) -> int:
        """N = M_b · B."""
        return int(self.anchor_index.shape[0])

    @property
    def num_negatives(self) -> int:
        """K."""
        return int(self.goal_index.shape[1]) - 1

    @property
    def num_pairs(self) -> int:
        """U ≤ N · (K + 1): distinct (anchor, goal) pairs, the advantage evaluations per member."""
        return int(self.pair_anchor.shape[0])

    @property
    def device(self) -> torch.device:
        return self.states.device

    def _rows(self, table: torch.Tensor, index: np.ndarray) -> torch.Tensor:
        return table[torch.from_numpy(np.ascontiguousarray(index)).to(table.device)]

    @property
    def observations(self) -> torch.Tensor:
        """s ``[N, obs_dim]``."""
        return self._rows(self.states, self.anchor_index)

    @property
    def actions(self) -> torch.Tensor:
        """a ``[N, act_dim]``."""
        return self._rows(self.actions_table, self.anchor_index)

    @property
    def next_observations(self) -> torch.Tensor:
        """s' ``[N, obs_dim]``."""
        return self._rows(self.states, self.anchor_index + 1)

    @property
    def matched_goals(self) -> torch.Tensor:
        """g⁺ ``[N, obs_dim]``."""
        return self._rows(self.states, self.goal_index[:, 0])

    @classmethod
    def build(
        cls,
        val_dataset: GoalDataset,
        config: GoalSamplingConfig,
        batch_size: int = 256,
        num_batches: int = 10,
        num_negatives: int = PAPER_K,
        seed: int = 0,
        negatives: Negatives = "cross",
        xy_dims: int | None = None,
        device: str | torch.device = "cpu",
    ) -> DiagnosticBatches:
        """Draw the diagnostic data from the ``-val`` split.

        The anchors and matched goals are exactly those of :func:`~gcrl_hpo.data.sampler.validation_batches`
        ``(val_dataset, future, batch_size, num_batches, seed)`` (the same one-member sampler, read as indices).

        Args:
            val_dataset: the ``-val`` split.
            config: the agent's sampling configuration; its actor goals are forced to future states
                (``future``: ``actor_p_curgoal = actor_p_randomgoal = 0``, ``actor_p_trajgoal = 1``;
                ``actor_geom_sample`` kept). The anchors do not depend on the goal probabilities.
            batch_size: B (256 in the paper). num_batches: M_b (10).
            num_negatives: K (255) for ``"random"``; ``"cross"`` (the default) always has K = B − 1.
            seed: seed of the validation batches and of the random negatives.
            negatives: ``"cross"`` (the other anchors' matched goals of the same batch: the paper's B × B cross-goal
                matrix) or ``"random"`` (uniform valid ``-val`` states, independently per anchor).
            xy_dims: leading observation entries that are the xy position (:func:`maze_xy_dims`), ``None``: no oracle.
            device: where the tables live (the members' device).
        """
        if negatives not in ("random", "cross"):
            raise ValueError(f"negatives must be 'random' or 'cross', got {negatives!r}")
        if negatives == "random" and (isinstance(num_negatives, bool) or int(num_negatives) < 1):
            raise ValueError(f"num_negatives = {num_negatives!r}: must be a positive integer")
        if negatives == "cross" and batch_size < 2:
            raise ValueError("negatives='cross' needs batch_size ≥ 2")
        if isinstance(num_batches, bool) or int(num_batches) < 1:
            raise ValueError(f"num_batches = {num_batches!r}: must be a positive integer")
        future = dataclasses.replace(config, actor_p_curgoal=0.0, actor_p_trajgoal=1.0, actor_p_randomgoal=0.0)
        # validation_batches' sampler, drawn the same way, but as indices (i, j_v, j_π) [1, B] per batch.
        sampler = MemberBatchSampler(val_dataset, future, [seed])
        drawn = [sampler.sample_indices(batch_size) for _ in range(int(num_batches))]
        anchors = np.concatenate([i[0] for i, _, _ in drawn]).astype(np.int64)
        matched = np.concatenate([j_pi[0] for _, _, j_pi in drawn]).astype(np.int64)
        n = anchors.shape[0]
        if negatives == "random":
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(_NEGATIVE_STREAM_TAG,))))
            valid = np.asarray(val_dataset.valid_indices, dtype=np.int64)
            negative = valid[rng.integers(0, valid.shape[0], size=(n, int(num_negatives)))]
        else:
            b = batch_size
            others = np.broadcast_to(np.arange(b), (b, b))[~np.eye(b, dtype=bool)].reshape(b, b - 1)
            negative = matched[(np.arange(num_batches)[:, None, None] * b + others[None]).reshape(n, b - 1)]
        goal_index = np.concatenate([matched[:, None], negative], axis=1)
        states_np = np.ascontiguousarray(val_dataset.observations, dtype=np.float32)
        actions_np = np.ascontiguousarray(val_dataset.actions, dtype=np.float32)
        # Distinct (anchor transition, goal state) pairs: key = i · S + j.
        keys = anchors[:, None] * np.int64(states_np.shape[0]) + goal_index
        unique, inverse = np.unique(keys.reshape(-1), return_inverse=True)
        oracle = None
        if xy_dims is not None:
            xy = states_np[:, :xy_dims]
            oracle = euclidean_progress_oracle(xy[anchors], xy[anchors + 1], xy[matched])
        target = torch.device(device)
        fingerprint = _fingerprint(
            states_np[anchors], actions_np[anchors], states_np[anchors + 1], states_np[matched], states_np[negative]
        )
        return cls(
            states=_table(states_np, target),
            actions_table=_table(actions_np, target),
            anchor_index=anchors,
            goal_index=goal_index,
            pair_anchor=(unique // states_np.shape[0]).astype(np.int64),
            pair_goal=(unique % states_np.shape[0]).astype(np.int64),
            pair_inverse=inverse.reshape(goal_index.shape).astype(np.int64),
            num_batches=int(num_batches),
            batch_size=int(batch_size),
            negatives=negatives,
            seed=int(seed),
            oracle_advantage=oracle,
            fingerprint=fingerprint,
            trajectory_end=np.asarray(val_dataset.trajectory_end, dtype=np.int64)[anchors],
        )


@dataclass
class MemberDiagnostics:
    """Diagnostics of M members (rows follow the ``params`` rows given to :func:`compute_diagnostics`).

    Attributes:
        scalars: ``{name: [M] float64}`` for :data:`DIAGNOSTIC_NAMES` (and for HIQL
            :data:`~gcrl_hpo.metrics.extraction.LEVEL_DIAGNOSTIC_NAMES`), the mean over the M_b batches.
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
    :mod:`gcrl_hpo.metrics.extraction`. A member's numbers depend only on its own parameter row and α.

    Args:
        agent: the members' agent (its :meth:`~gcrl_hpo.agents.base.Agent.advantage` is A_alg).
        params: ``[M, P]`` flat parameters (on ``batches.device``).
        batches: the fixed probe data (:meth:`DiagnosticBatches.build`).
        temperatures: α ``[M]``, each member's AWR temperature.
        w_max: the AWR weight ceiling (100 in the paper; the trained clip): one float, or ``[M]`` (an array or a
            tensor) for members trained with their own w_max (e.g. ``trainer.hyper["w_max"]``).
        level_temperatures: HIQL only, ``{"low": [M], "high": [M]}`` the levels' temperatures α_l, α_h (default:
            ``temperatures`` for both); with them the result also holds
            :data:`~gcrl_hpo.metrics.extraction.LEVEL_DIAGNOSTIC_NAMES` (:mod:`gcrl_hpo.training.level_diagnostics`).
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
    nb, b, k = batches.num_batches, batches.batch_size, batches.num_negatives
    n = batches.num_anchors
    names = DIAGNOSTIC_NAMES + (LEVEL_DIAGNOSTIC_NAMES if agent.hierarchical else ())
    scalars_pb = {name: np.full((members, nb), math.nan) for name in names}
    adv_matched = np.full((members, n), np.nan, dtype=np.float32)
    ranks = np.full((members, n), np.nan, dtype=np.float32)
    win_rate = np.full((members, n), np.nan, dtype=np.float32)
    mean_delta = np.full((members, n), np.nan, dtype=np.float32)
    rows = np.flatnonzero(mask) if agent.has_value else np.zeros(0, dtype=np.int64)
    evaluated = np.zeros(members, dtype=bool)
    awr = getattr(agent.config, "extractor", "awr") == "awr"
    if rows.size:
        views = agent.layout.unpack(params[torch.as_tensor(rows, device=params.device)])
        per_call = _pairs_per_call(agent, int(rows.size), chunk)
        pairs = _pair_advantages(agent, views, batches, int(rows.size), per_call)
        finite = torch.isfinite(pairs).all(dim=1).cpu().numpy()
        if agent.hierarchical:
            levels = {
                level: _member_vector((level_temperatures or {}).get(level, alpha), members, float, f"{level} α")
                for level in ("low", "high")
            }
            found = level_concentrations(agent, views, batches, rows, levels, clip, members, per_call)
            for name, values in found.items():
                scalars_pb[name][rows[finite]] = values[rows[finite]]
        inverse = torch.from_numpy(batches.pair_inverse).to(pairs.device)
        # A finite network with non-finite advantages is reported as not evaluated (NaN) too.
        evaluated[rows[finite]] = True
        for m in range(nb):
            span = slice(m * b, (m + 1) * b)
            block = pairs[:, inverse[span]].cpu().numpy()  # [M_active, B, K + 1], column 0 the matched goal
            for pos, row in enumerate(rows):
                if not finite[pos]:
                    continue
                matched, negatives = block[pos, :, 0], block[pos, :, 1:]
                fr = future_random_separation(matched, negatives)
                values = {
                    "fr_auc": fr.fr_auc,
                    "gap": fr.gap,
                    "mrr": mean_reciprocal_rank(matched, negatives),
                }
                if awr:  # the concentration of AWR's weights: no meaning for another extractor (left NaN)
                    row_clip = float(clip[row]) if isinstance(clip, np.ndarray) else clip
                    conc = awr_concentration(matched, float(alpha[row]), row_clip)
                    values.update(ess=conc.ess, top5=conc.top5, saturation=conc.saturation)
                for name, value in values.items():
                    scalars_pb[name][row, m] = value
                delta = matched.astype(np.float64)[:, None] - negatives
                adv_matched[row, span] = matched
                ranks[row, span] = matched_ranks(matched, negatives)
                win_rate[row, span] = np.mean(delta > 0, axis=1)
                mean_delta[row, span] = np.mean(delta, axis=1)
    scalars = {name: values.mean(axis=1) for name, values in scalars_pb.items()}
    return MemberDiagnostics(
        scalars=scalars,
        per_batch=scalars_pb,
        adv_matched=adv_matched,
        matched_rank=ranks,
        fr_win_rate=win_rate,
        fr_mean_delta=mean_delta,
        temperatures=alpha,
        w_max=clip,
        evaluated=evaluated,
        oracle_advantage=batches.oracle_advantage,
        batches={
            "num_batches": nb,
            "batch_size": b,
            "num_negatives": k,
            "negatives": batches.negatives,
            "seed": batches.seed,
            "fingerprint": batches.fingerprint,
        },
    )
