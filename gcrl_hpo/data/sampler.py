"""Goal-conditioned batch sampling for many members at once (OGBench's ``GCDataset`` relabelling, spec §6).

Every member (one (configuration, seed) pair of the batched model) owns a NumPy ``Generator`` (PCG64) seeded from a
``SeedSequence`` of its member seed and a fixed stream tag. Member m's batches therefore depend only on its seed and on
how many batches it has drawn, never on which other members are drawn with it.

Per call and per member, all uniforms are drawn in **one** generator call into a fixed layout of ``R = 9`` rows of
``B`` float64 uniforms (the layout does not depend on the configuration, so two members with the same seed and
different goal probabilities see the same transitions ``i``):

====  ===============================================================================
row   use
====  ===============================================================================
0     transition index ``i`` (uniform over valid indices)
1     value goal: trajectory goal (``u < p_traj / (1 - p_cur)``) versus random goal
2     value goal: replace by the current state ``i`` (``u < p_cur``)
3     value goal: geometric offset ``k`` (inversion) or the uniform ``u`` of the non-geometric trajectory goal
4     value goal: random goal index (uniform over valid indices)
5-8   the same four rows for the actor goal
====  ===============================================================================

The index math is vectorised over ``[M, B]`` in NumPy on the host (the goal indices are computed by
:mod:`gcrl_hpo.data.goal_rules` from rows 1-8 as laid out here); only the small integer index array ``[4, M, B]``
(``i``, ``i + 1``, ``j_v``, ``j_π``) crosses to the device, where one ``index_select`` on the resident observation
table and one on the action table build the batch.

This module holds the sampler (:class:`MemberBatchSampler`: the members' generators, the checks of its arguments, the
uniform draws, the gather and the generator states), :func:`batch_shapes` and :func:`validation_batches`.

Notation (spec §6): ``i`` transition index, ``f(i)`` the last valid state of ``i``'s trajectory, ``γ`` the discount,
``j_v`` / ``j_π`` the value / actor goal indices, ``M`` members, ``B`` batch size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.goal_rules import GoalRule, goal_indices, hierarchical_goals
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig

__all__ = ["MemberBatchSampler", "batch_shapes", "validation_batches"]

#: Spawn key that separates the sampler's streams from any other use of the same member seed.
_STREAM_TAG = 0x5A3D_0001
#: Uniform rows drawn per member and call (see the module docstring for the layout).
_NUM_STREAMS = 9
_ROW_INDEX = 0
_VALUE_ROWS = (1, 2, 3, 4)
_ACTOR_ROWS = (5, 6, 7, 8)


#: The observation-sized tensors of a batch; a hierarchical batch (``subgoal_steps``) has the last two as well.
OBSERVATION_KEYS = ("observations", "next_observations", "value_goals", "actor_goals")
HIERARCHICAL_KEYS = ("low_actor_goals", "high_actor_targets")


def batch_shapes(
    members: int, batch_size: int, obs_dim: int, action_dim: int, hierarchical: bool = False
) -> dict[str, tuple[int, ...]]:
    """The shape of every tensor of :meth:`MemberBatchSampler.sample`'s batch (all float32)."""
    rows = (members, batch_size)
    keys = OBSERVATION_KEYS + (HIERARCHICAL_KEYS if hierarchical else ())
    return {**{key: (*rows, obs_dim) for key in keys}, "actions": (*rows, action_dim), "rewards": rows, "masks": rows}


def _check_subgoal_steps(
    subgoal_steps: int | None, config: GoalSamplingConfig, member_configs: Sequence[GoalSamplingConfig] | None
) -> int | None:
    """``subgoal_steps`` as an int ≥ 1 (or ``None``); hierarchical goals need ``actor_p_curgoal = 0`` everywhere."""
    if subgoal_steps is None:
        return None
    if isinstance(subgoal_steps, bool) or not isinstance(subgoal_steps, (int, np.integer)) or subgoal_steps < 1:
        raise ValueError(f"subgoal_steps = {subgoal_steps!r}: must be a positive integer (HIQL's default is 25)")
    for c in (config, *(member_configs or ())):
        if c.actor_p_curgoal != 0.0:
            raise ValueError(
                f"actor_p_curgoal = {c.actor_p_curgoal!r} with hierarchical goals: OGBench's high-level goals are "
                "trajectory or random goals only; set sampling.actor_p_curgoal = 0"
            )
    return int(subgoal_steps)


def _member_generator(seed: int) -> np.random.Generator:
    """PCG64 generator of one member: ``SeedSequence(seed, spawn_key=(tag,))``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(_STREAM_TAG,))))


def _device_table(array: np.ndarray, device: torch.device) -> torch.Tensor:
    """``array`` as a contiguous float32 tensor on ``device`` (one copy; none on CPU when already float32)."""
    host = np.ascontiguousarray(array, dtype=np.float32)
    if not host.flags.writeable:
        host = host.copy()
    return torch.from_numpy(host).to(device)


def _checked_member_configs(
    config: GoalSamplingConfig, member_configs: Sequence[GoalSamplingConfig] | None, members: int
) -> tuple[GoalSamplingConfig, ...] | None:
    """``member_configs`` as a tuple, one per member, each with ``config``'s geometric-sampling and ``gc_negative``
    choices (members of one batch may differ only in the goal probabilities and the discount); ``None`` stays."""
    if member_configs is None:
        return None
    configs = tuple(member_configs)
    if len(configs) != members:
        raise ValueError(f"{len(configs)} member sampling configs for {members} member seeds")
    for pos, c in enumerate(configs):
        for name in ("value_geom_sample", "actor_geom_sample", "gc_negative"):
            if getattr(c, name) != getattr(config, name):
                raise ValueError(
                    f"member {pos}'s sampling config has {name}={getattr(c, name)!r} but the batch has "
                    f"{getattr(config, name)!r}: members of one batch may differ only in the goal "
                    "probabilities and the discount"
                )
    return configs


class MemberBatchSampler:
    """Draws goal-conditioned batches ``[M, B, ·]`` for ``M`` members, each from its own generator.

    The observation and action tables are held as float32 tensors on ``device`` (copied once; on CPU they share the
    dataset's memory when it is already float32). The trajectory index arrays stay on the host for the index math.

    Args:
        dataset: the training split.
        config: goal relabelling probabilities of every member (unless ``member_configs`` gives its own).
        member_seeds: one non-negative integer seed per member, ``[M]``.
        device: where the batches (and the resident data tables) live.
        member_configs: optionally one config per member, whose goal probabilities and ``discount`` (the
            geometric offsets' γ) are that member's own; their ``value_geom_sample``, ``actor_geom_sample`` and
            ``gc_negative`` must be ``config``'s. A member's uniforms are drawn as without them (the layout of the
            module docstring does not depend on the configuration), so its batches depend only on its seed and its
            own config: the same as a one-member sampler with that config.
        subgoal_steps: ``k`` of the hierarchical goals (HIQL), or ``None`` for none. With it the batch also holds
            ``low_actor_goals`` (the state ``min(i + k, f(i))``) and ``high_actor_targets`` (``min(i + k, j_π)``
            when ``j_π`` is a trajectory goal, ``min(i + k, f(i))`` when it is a random one), and ``actor_goals`` is
            the high-level goal (OGBench's ``HGCDataset``; its high-level goals have no current-state branch, so
            ``actor_p_curgoal`` must be 0). No uniform is drawn for them: every member's stream is unchanged.
    """

    def __init__(
        self,
        dataset: GoalDataset,
        config: GoalSamplingConfig,
        member_seeds: Sequence[int],
        device: str | torch.device = "cpu",
        member_configs: Sequence[GoalSamplingConfig] | None = None,
        subgoal_steps: int | None = None,
    ) -> None:
        seeds = [int(s) for s in member_seeds]
        if not seeds:
            raise ValueError("member_seeds is empty: pass one seed per member")
        for s, raw in zip(seeds, member_seeds, strict=True):
            if s != raw or s < 0:
                raise ValueError(f"member seed {raw!r}: seeds must be non-negative integers")
        if dataset.num_transitions == 0:
            raise ValueError(f"dataset {dataset.source or '<in memory>'} has no valid transitions (valids all 0)")
        self.dataset = dataset
        self.config = config
        self.subgoal_steps = _check_subgoal_steps(subgoal_steps, config, member_configs)
        self.member_seeds: tuple[int, ...] = tuple(seeds)
        self.device = torch.device(device)
        self._generators = [_member_generator(s) for s in seeds]
        self._valid = np.ascontiguousarray(dataset.valid_indices, dtype=np.int64)
        self._traj_end = np.ascontiguousarray(dataset.trajectory_end, dtype=np.int64)
        self._num_valid = float(self._valid.shape[0])
        self.member_configs = _checked_member_configs(config, member_configs, len(seeds))
        self._set_goal_rules(config, self.member_configs)
        self._observations = _device_table(dataset.observations, self.device)
        self._actions = _device_table(dataset.actions, self.device)

    def _set_goal_rules(self, config: GoalSamplingConfig, configs: tuple[GoalSamplingConfig, ...] | None) -> None:
        """The value and actor goal rules and 1 / log γ: the batch's, or each member's from ``configs``."""
        if configs is None:
            self._inv_log_discount: float | np.ndarray = 1.0 / math.log(config.discount)
            self._value_rule = GoalRule.make(
                config.value_p_curgoal, config.value_p_trajgoal, config.value_geom_sample, _VALUE_ROWS
            )
            self._actor_rule = GoalRule.make(
                config.actor_p_curgoal, config.actor_p_trajgoal, config.actor_geom_sample, _ACTOR_ROWS
            )
            return
        self._inv_log_discount = np.asarray([1.0 / math.log(c.discount) for c in configs], dtype=np.float64)
        self._value_rule = GoalRule.per_member(
            [c.value_p_curgoal for c in configs],
            [c.value_p_trajgoal for c in configs],
            config.value_geom_sample,
            _VALUE_ROWS,
        )
        self._actor_rule = GoalRule.per_member(
            [c.actor_p_curgoal for c in configs],
            [c.actor_p_trajgoal for c in configs],
            config.actor_geom_sample,
            _ACTOR_ROWS,
        )

    @property
    def num_members(self) -> int:
        """``M``."""
        return len(self._generators)

    # ------------------------------------------------------------------ sampling

    def sample(self, batch_size: int, members: Sequence[int] | None = None) -> dict[str, torch.Tensor]:
        """One batch per member, all on ``device``.

        Args:
            batch_size: ``B``.
            members: positions (0-based, into ``member_seeds``) of the members to draw for, in output order; ``None``
                means all. Only these members' generators advance (used when diverged members are frozen).

        Returns:
            ``observations`` s, ``next_observations`` s', ``value_goals`` g_v, ``actor_goals`` g_π:
            ``[M', B, obs_dim]``; ``actions`` a: ``[M', B, act_dim]``; ``rewards`` r and ``masks`` m = 1 − 1[j_v = i]:
            ``[M', B]``; all float32, ``M' = len(members)``. The four observation tensors are views into one buffer.
        """
        return self._gather(self._draw_indices(batch_size, members))

    def sample_indices(
        self, batch_size: int, members: Sequence[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The index arrays behind :meth:`sample` (advances the generators exactly as :meth:`sample` does).

        Returns:
            ``(i, j_v, j_π)``, each ``[M', B]`` int64: transition, value goal and actor goal indices into the dataset.
        """
        idx = self._draw_indices(batch_size, members)
        return idx[0], idx[2], idx[3]

    def _draw_indices(self, batch_size: int, members: Sequence[int] | None) -> np.ndarray:
        """``[4, M', B]`` int64 rows ``i``, ``i + 1``, ``j_v``, ``j_π`` (the generators advance by one batch); with
        ``subgoal_steps``, ``[6, M', B]`` with the low-level goal and the high-level target after them."""
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size = {batch_size!r}: must be a positive integer")
        positions = self._positions(members)
        b = int(batch_size)
        m = len(positions)
        u = np.empty((m, _NUM_STREAMS, b), dtype=np.float64)
        for row, pos in enumerate(positions):
            self._generators[pos].random(out=u[row])
        out = np.empty((4 if self.subgoal_steps is None else 6, m, b), dtype=np.int64)
        i = out[0]
        # u ∈ [0, 1) and N_valid < 2**52, so floor(u · N_valid) ≤ N_valid − 1 exactly (no clipping needed).
        # mode="clip" skips bounds checks and the output buffering that mode="raise" does; every index is in range.
        np.take(self._valid, (u[:, _ROW_INDEX] * self._num_valid).astype(np.int64), out=i, mode="clip")
        np.add(i, 1, out=out[1])
        f_i = np.take(self._traj_end, i, mode="clip")
        rows = None if members is None else np.asarray(positions, dtype=np.int64)
        valid, n_valid, inv_log_discount = self._valid, self._num_valid, self._inv_log_discount
        for rule, goals in ((self._value_rule, out[2]), (self._actor_rule, out[3])):
            goal_indices(
                rule, u, i, f_i, goals, rows, valid=valid, num_valid=n_valid, inv_log_discount=inv_log_discount
            )
        if self.subgoal_steps is not None:
            hierarchical_goals(self._actor_rule, self.subgoal_steps, u, i, f_i, out, rows)
        return out

    def _gather(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        """Batch tensors from ``[4, M', B]`` (or ``[6, M', B]``) indices: one ``index_select`` per data table."""
        rows, m, b = idx.shape
        idx_t = torch.from_numpy(idx).to(self.device, non_blocking=True)
        obs = self._observations.index_select(0, idx_t.view(-1)).view(rows, m, b, -1)
        actions = self._actions.index_select(0, idx_t[0].view(-1)).view(m, b, -1)
        success = (idx_t[2] == idx_t[0]).to(torch.float32)
        masks = 1.0 - success
        rewards = success - 1.0 if self.config.gc_negative else success
        batch = {
            "observations": obs[0],
            "actions": actions,
            "next_observations": obs[1],
            "value_goals": obs[2],
            "actor_goals": obs[3],
            "rewards": rewards,
            "masks": masks,
        }
        if rows == 6:
            batch.update(low_actor_goals=obs[4], high_actor_targets=obs[5])
        return batch

    def _positions(self, members: Sequence[int] | None) -> list[int]:
        if members is None:
            return list(range(len(self._generators)))
        positions = [int(p) for p in members]
        if not positions:
            raise ValueError("members is empty: pass at least one member position (or None for all)")
        for p in positions:
            if not 0 <= p < len(self._generators):
                raise ValueError(f"member position {p}: must lie in [0, {len(self._generators)})")
        if len(set(positions)) != len(positions):
            raise ValueError(f"members {positions}: a member may be drawn at most once per batch")
        return positions

    # ------------------------------------------------------------------ checkpointing

    def get_state(self) -> list[dict[str, Any]]:
        """JSON-serialisable generator states, one per member (``{"member_seed": int, "bit_generator": {...}}``)."""
        return [
            {"member_seed": seed, "bit_generator": rng.bit_generator.state}
            for seed, rng in zip(self.member_seeds, self._generators, strict=True)
        ]

    def set_state(self, states: Sequence[dict[str, Any]]) -> None:
        """Restore states from :meth:`get_state` (possibly after a JSON round trip); seeds must match."""
        if len(states) != len(self._generators):
            raise ValueError(f"got {len(states)} sampler states for {len(self._generators)} members")
        for pos, (state, seed) in enumerate(zip(states, self.member_seeds, strict=True)):
            if int(state["member_seed"]) != seed:
                raise ValueError(
                    f"sampler state {pos} belongs to member seed {state['member_seed']}, "
                    f"but this member's seed is {seed}"
                )
            if state["bit_generator"].get("bit_generator") != "PCG64":
                raise ValueError(f"sampler state {pos}: expected a PCG64 state, got {state['bit_generator']!r}")
        for rng, state in zip(self._generators, states, strict=True):
            rng.bit_generator.state = state["bit_generator"]


def validation_batches(
    val_dataset: GoalDataset,
    config: GoalSamplingConfig,
    batch_size: int = 256,
    num_batches: int = 10,
    seed: int = 0,
    device: str | torch.device = "cpu",
) -> dict[str, torch.Tensor]:
    """Fixed validation batches ``[num_batches, B, ·]`` from the ``-val`` split.

    They depend only on ``val_dataset``, ``config``, ``batch_size``, ``num_batches`` and ``seed`` (a one-member sampler
    seeded with ``seed``, drawn ``num_batches`` times), so every member and configuration is validated on the same
    data. Keys and dtypes as :meth:`MemberBatchSampler.sample`.
    """
    if isinstance(num_batches, bool) or not isinstance(num_batches, (int, np.integer)) or num_batches < 1:
        raise ValueError(f"num_batches = {num_batches!r}: must be a positive integer")
    sampler = MemberBatchSampler(val_dataset, config, [seed], device=device)
    batches = [sampler.sample(batch_size) for _ in range(int(num_batches))]
    return {key: torch.cat([b[key] for b in batches], dim=0) for key in batches[0]}
