"""The fixed probe data of the policy-extraction diagnostics (paper, "Diagnostic measurement"): the same anchors,
matched goals and negatives for every member and configuration of a landscape.

* anchors: ``M_b = 10`` batches of ``B = 256`` transitions ``(s_i, a_i, s'_i)`` of the ``-val`` split, drawn by
  :func:`~gcrl_hpo.data.sampler.validation_batches` (seed 0), ``N = M_b · B = 2560`` anchors in all;
* the **matched goal** ``g_i⁺`` of anchor i is its *actor goal* drawn with the agent's actor relabelling forced to
  future states of the same trajectory (``actor_p_trajgoal = 1``; uniform over the future unless the agent samples
  actor goals geometrically). This is the paper's "matched future goal", and the goal the AWR actor is trained on
  (OGBench's defaults already use ``actor_p_trajgoal = 1`` for every agent);
* the **negatives** ``g_ij⁻``, ``j = 1 … K``: by default (``negatives="cross"``) the paper's implementation, the
  ``B × B`` cross-goal matrix of the batch, whose negatives are the *other anchors'* matched goals (K = B − 1 = 255;
  :func:`~gcrl_hpo.metrics.goal_discrimination.split_cross_goal_matrix`'s layout); with ``negatives="random"``, K
  uniformly random valid states of the ``-val`` split, drawn independently for every anchor from a fixed seed. A
  landscape's spec names the kind (``[diagnostics] negative_goals``; a stored spec without it that carries
  ``negatives`` is ``"random"``), and the raw-array artifact records it (``negatives``, ``num_negatives``);
* for mazes only, the Euclidean oracle advantage A*(s, s', g⁺) = ‖p(s) − p(g⁺)‖ − ‖p(s') − p(g⁺)‖ on the anchors
  (:func:`~gcrl_hpo.metrics.rank_stability.euclidean_progress_oracle`). ``p`` is the agent's xy position, ``obs[:2]``:
  a pointmaze observation *is* the xy, an antmaze / humanoidmaze observation starts with the torso's xy (qpos[:2]).
  Other datasets (manipulation, antsoccer, pixels) have no oracle.

:func:`~gcrl_hpo.training.diagnostics.compute_diagnostics` evaluates every member on it.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.data.names import DatasetName, parse_dataset_name
from gcrl_hpo.data.sampler import MemberBatchSampler
from gcrl_hpo.metrics.goal_discrimination import PAPER_K
from gcrl_hpo.metrics.rank_stability import euclidean_progress_oracle

__all__ = ["DiagnosticBatches", "Negatives", "maze_xy_dims"]

#: Spawn key of the random-negative generator (separate from the sampler's streams of the same seed).
_NEGATIVE_STREAM_TAG = 0x5A3D_0D1A
#: Families whose observation starts with the agent's xy position (the Euclidean oracle's p(s)).
_XY_FAMILIES = ("pointmaze", "antmaze", "humanoidmaze")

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
        _check_build_args(batch_size, num_batches, num_negatives, negatives)
        anchors, matched = _anchors_and_matched_goals(val_dataset, config, batch_size, int(num_batches), seed)
        if negatives == "random":
            negative = _random_negatives(val_dataset, anchors.shape[0], int(num_negatives), seed)
        else:
            negative = _cross_negatives(matched, int(num_batches), batch_size)
        goal_index = np.concatenate([matched[:, None], negative], axis=1)
        states_np = np.ascontiguousarray(val_dataset.observations, dtype=np.float32)
        actions_np = np.ascontiguousarray(val_dataset.actions, dtype=np.float32)
        pair_anchor, pair_goal, pair_inverse = _distinct_pairs(anchors, goal_index, states_np.shape[0])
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
            pair_anchor=pair_anchor,
            pair_goal=pair_goal,
            pair_inverse=pair_inverse,
            num_batches=int(num_batches),
            batch_size=int(batch_size),
            negatives=negatives,
            seed=int(seed),
            oracle_advantage=oracle,
            fingerprint=fingerprint,
            trajectory_end=np.asarray(val_dataset.trajectory_end, dtype=np.int64)[anchors],
        )


def _check_build_args(batch_size: int, num_batches: int, num_negatives: int, negatives: str) -> None:
    """Refuse an unknown negatives kind, a non-positive K (random) or M_b, and B < 2 for cross negatives."""
    if negatives not in ("random", "cross"):
        raise ValueError(f"negatives must be 'random' or 'cross', got {negatives!r}")
    if negatives == "random" and (isinstance(num_negatives, bool) or int(num_negatives) < 1):
        raise ValueError(f"num_negatives = {num_negatives!r}: must be a positive integer")
    if negatives == "cross" and batch_size < 2:
        raise ValueError("negatives='cross' needs batch_size ≥ 2")
    if isinstance(num_batches, bool) or int(num_batches) < 1:
        raise ValueError(f"num_batches = {num_batches!r}: must be a positive integer")


def _anchors_and_matched_goals(
    val_dataset: GoalDataset, config: GoalSamplingConfig, batch_size: int, num_batches: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``[N]`` anchor transition indices and ``[N]`` matched-goal state indices: validation_batches' one-member
    sampler with actor goals forced to future states, drawn the same way but read as indices."""
    future = dataclasses.replace(config, actor_p_curgoal=0.0, actor_p_trajgoal=1.0, actor_p_randomgoal=0.0)
    # validation_batches' sampler, drawn the same way, but as indices (i, j_v, j_π) [1, B] per batch.
    sampler = MemberBatchSampler(val_dataset, future, [seed])
    drawn = [sampler.sample_indices(batch_size) for _ in range(num_batches)]
    anchors = np.concatenate([i[0] for i, _, _ in drawn]).astype(np.int64)
    matched = np.concatenate([j_pi[0] for _, _, j_pi in drawn]).astype(np.int64)
    return anchors, matched


def _distinct_pairs(
    anchors: np.ndarray, goal_index: np.ndarray, num_states: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct (anchor transition, goal state) pairs ``[U]`` (anchors, goals) and each (anchor, candidate)'s pair
    ``[N, K + 1]``."""
    # Distinct (anchor transition, goal state) pairs: key = i · S + j.
    keys = anchors[:, None] * np.int64(num_states) + goal_index
    unique, inverse = np.unique(keys.reshape(-1), return_inverse=True)
    pair_anchor = (unique // num_states).astype(np.int64)
    pair_goal = (unique % num_states).astype(np.int64)
    return pair_anchor, pair_goal, inverse.reshape(goal_index.shape).astype(np.int64)


def _random_negatives(val_dataset: GoalDataset, anchors: int, k: int, seed: int) -> np.ndarray:
    """``[N, K]`` state indices: K uniformly random valid states of the split per anchor, from the probe's own
    stream of ``seed``."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(_NEGATIVE_STREAM_TAG,))))
    valid = np.asarray(val_dataset.valid_indices, dtype=np.int64)
    return valid[rng.integers(0, valid.shape[0], size=(anchors, k))]


def _cross_negatives(matched: np.ndarray, num_batches: int, b: int) -> np.ndarray:
    """``[N, B − 1]`` state indices: for anchor i of batch m, the matched goals of the batch's other anchors, in
    order (the B × B cross-goal matrix without its diagonal)."""
    others = np.broadcast_to(np.arange(b), (b, b))[~np.eye(b, dtype=bool)].reshape(b, b - 1)
    return matched[(np.arange(num_batches)[:, None, None] * b + others[None]).reshape(num_batches * b, b - 1)]
