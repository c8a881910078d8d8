"""The goal rules of the batch sampler (:class:`gcrl_hpo.data.sampler.MemberBatchSampler`, spec §6): each goal's
mixture pre-digested into thresholds (:class:`GoalRule`), and the index math, vectorised over ``[M', B]``, that turns
the members' uniform rows into goal indices: the current state ``i``, a trajectory goal (geometric or uniform offset
before ``f(i)``) or a random valid state (:func:`goal_indices`), and HIQL's hierarchical goals
(:func:`hierarchical_goals`). Which uniform row each branch reads is the sampler's layout (its module docstring).

Notation (spec §6): ``i`` transition index, ``f(i)`` the last valid state of ``i``'s trajectory, ``γ`` the discount,
``u`` the uniforms ``[M', R, B]``, ``M'`` the drawn members, ``B`` batch size.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["GoalRule", "goal_indices", "hierarchical_goals", "trajectory_goals"]


def _traj_given_not_cur(p_cur: float, p_traj: float) -> float:
    return 1.0 if p_cur >= 1.0 else min(max(p_traj / (1.0 - p_cur), 0.0), 1.0)


@dataclass(frozen=True)
class GoalRule:
    """One goal's mixture, pre-digested for the index math: which branches are needed and their thresholds.

    ``p_cur`` and ``p_traj_given_not_cur`` are floats (one mixture for every member) or ``[M]`` float64 arrays (each
    member's own, computed per member with the same float arithmetic as the float)."""

    p_cur: float | np.ndarray
    p_traj_given_not_cur: float | np.ndarray
    geometric: bool
    rows: tuple[int, int, int, int]

    @classmethod
    def make(cls, p_cur: float, p_traj: float, geometric: bool, rows: tuple[int, int, int, int]) -> GoalRule:
        return cls(p_cur=p_cur, p_traj_given_not_cur=_traj_given_not_cur(p_cur, p_traj), geometric=geometric, rows=rows)

    @classmethod
    def per_member(
        cls, p_cur: Sequence[float], p_traj: Sequence[float], geometric: bool, rows: tuple[int, int, int, int]
    ) -> GoalRule:
        p_t = [_traj_given_not_cur(c, t) for c, t in zip(p_cur, p_traj, strict=True)]
        return cls(
            p_cur=np.asarray(p_cur, dtype=np.float64),
            p_traj_given_not_cur=np.asarray(p_t, dtype=np.float64),
            geometric=geometric,
            rows=rows,
        )


def _rows_of(value: float | np.ndarray, positions: np.ndarray | None) -> float | np.ndarray:
    """A float as it is; a per-member ``[M]`` array as the ``[M', 1]`` column of the drawn members."""
    if isinstance(value, np.ndarray):
        return (value if positions is None else value[positions])[:, None]
    return value


def goal_indices(
    rule: GoalRule,
    u: np.ndarray,
    i: np.ndarray,
    f_i: np.ndarray,
    out: np.ndarray,
    rows: np.ndarray | None = None,
    *,
    valid: np.ndarray,
    num_valid: float,
    inv_log_discount: float | np.ndarray,
) -> None:
    """Goal indices ``j`` ``[M', B]`` of one goal kind (spec §6 mixing), written into ``out``.

    Random goals are ``valid[⌊u · num_valid⌋]``; trajectory goals as :func:`trajectory_goals` with
    ``inv_log_discount`` (1 / log γ: a float, or each member's ``[M]``). With per-member thresholds (``[M', 1]``
    columns of the members ``rows``, all members if ``None``), a branch is computed when some member needs it and each
    member's threshold picks its own: since ``u ∈ [0, 1)``, a threshold of 1 always and one of 0 never selects, so
    every member gets what the float rule gives it."""
    r_choice, r_cur, r_offset, r_random = rule.rows
    p_cur = _rows_of(rule.p_cur, rows)
    if np.all(p_cur >= 1.0):
        out[...] = i
        return
    p_t = _rows_of(rule.p_traj_given_not_cur, rows)
    traj = (
        trajectory_goals(u[:, r_offset], i, f_i, rule.geometric, inv_log_discount, rows) if np.any(p_t > 0.0) else None
    )
    rand = np.take(valid, (u[:, r_random] * num_valid).astype(np.int64), mode="clip") if np.any(p_t < 1.0) else None
    if traj is None:
        out[...] = rand
    elif rand is None:
        out[...] = traj
    else:
        np.copyto(out, rand)
        np.copyto(out, traj, where=u[:, r_choice] < p_t)
    if np.any(p_cur > 0.0):
        np.copyto(out, i, where=u[:, r_cur] < p_cur)


def trajectory_goals(
    u: np.ndarray,
    i: np.ndarray,
    f_i: np.ndarray,
    geometric: bool,
    inv_log_discount: float | np.ndarray,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """Trajectory goals ``[M', B]`` int64 from one uniform row ``u`` ``[M', B]``.

    Geometric (``inv_log_discount`` = 1 / log γ, a float or each member's ``[M]``, of which ``rows`` are drawn):
    ``k = ⌊log(1 − u) / log γ⌋ + 1`` ~ Geom(1 − γ) on {1, 2, …} (``1 − u`` ∈ (0, 1], so ``k`` is finite
    and ≥ 1), ``j = min(i + k, f(i))``. Uniform: ``j = round(u · min(i + 1, f(i)) + (1 − u) · f(i))``
    (= ``round(f(i) − u · max(f(i) − i − 1, 0))``; half weight on both endpoints, ``j = i`` when ``i = f(i)``).
    """
    if geometric:
        # log1p(-u) ≤ 0 and 1/log γ < 0, so the product is ≥ 0 and truncation is the floor.
        k = np.log1p(-u)
        k *= _rows_of(inv_log_discount, rows)  # 1 / log γ: a float, or each member's [M', 1]
        j = k.astype(np.int64)
        j += i
        j += 1
        np.minimum(j, f_i, out=j)
        return j
    span = f_i - i
    span -= 1
    np.maximum(span, 0, out=span)
    x = u * span
    np.subtract(f_i, x, out=x)
    np.rint(x, out=x)
    return x.astype(np.int64)


def hierarchical_goals(
    actor_rule: GoalRule,
    subgoal_steps: int,
    u: np.ndarray,
    i: np.ndarray,
    f_i: np.ndarray,
    out: np.ndarray,
    rows: np.ndarray | None,
) -> None:
    """Rows 4 and 5 of the index array ``out`` (row 3 the actor goals ``j_π``), with ``k = subgoal_steps``:
    ``min(i + k, f(i))``, and ``min(i + k, j_π)`` where the actor rule took its trajectory branch
    (``u < p_traj / (1 − p_cur)`` with ``p_cur = 0``), ``min(i + k, f(i))`` where it took the random one."""
    np.add(i, subgoal_steps, out=out[4])
    np.minimum(out[4], f_i, out=out[4])
    np.minimum(i + subgoal_steps, out[3], out=out[5])
    r_choice = actor_rule.rows[0]
    random_goal = u[:, r_choice] >= _rows_of(actor_rule.p_traj_given_not_cur, rows)
    np.copyto(out[5], out[4], where=random_goal)
