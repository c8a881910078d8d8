"""An OGBench dataset in compact form, with the index arrays the goal-conditioned sampler needs.

OGBench's loader, called with ``compact_dataset=True``, returns ``observations``, ``actions``, ``terminals`` and
``valids`` (no ``next_observations``): ``terminals`` is 1 on the **last two** states of every trajectory and
``valids`` is 0 on the last one, so ``observations[i + 1]`` is the next state of every valid index ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class GoalDataset:
    """Compact OGBench arrays plus derived trajectory indices.

    Attributes:
        observations: ``[N, obs_dim]`` float32.
        actions: ``[N, act_dim]`` float32.
        terminals: ``[N]`` float32, 1 on the last two states of each trajectory.
        valids: ``[N]`` float32, 0 on the last state of each trajectory.
        source: where the arrays came from (a file path), for messages.
        valid_indices: ``[N_valid]`` int64, indices ``i`` with ``valids[i] == 1`` (transition starts).
        trajectory_end: ``[N]`` int64, ``f(i)``: the first index ``>= i`` with ``terminals == 1``, i.e. the last
            *valid* state of ``i``'s trajectory.
    """

    observations: np.ndarray
    actions: np.ndarray
    terminals: np.ndarray
    valids: np.ndarray
    source: str = ""
    valid_indices: np.ndarray = field(init=False, repr=False)
    trajectory_end: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.valid_indices = np.flatnonzero(self.valids > 0.5).astype(np.int64)
        self.trajectory_end = trajectory_ends(self.terminals)

    @property
    def num_states(self) -> int:
        return int(self.observations.shape[0])

    @property
    def num_transitions(self) -> int:
        """Valid transitions (s, a, s'): every state but each trajectory's last."""
        return int(self.valid_indices.shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.observations.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.actions.shape[1])

    def episode_lengths(self) -> np.ndarray:
        """Stored states per episode (OGBench stores ``max_episode_steps`` states per episode, the last invalid)."""
        last_states = np.flatnonzero(self.valids < 0.5)
        starts = np.concatenate([[0], last_states[:-1] + 1])
        return (last_states - starts + 1).astype(np.int64)


def trajectory_ends(terminals: np.ndarray) -> np.ndarray:
    """``f(i)`` = the first index ``j >= i`` with ``terminals[j] == 1`` (``[N]`` int64).

    With compact terminals this is the last valid state of ``i``'s trajectory; for the never-valid last state it is
    that state itself.
    """
    n = terminals.shape[0]
    terminal_idx = np.flatnonzero(terminals > 0.5)
    if terminal_idx.size == 0 or terminal_idx[-1] != n - 1:
        terminal_idx = np.concatenate([terminal_idx, [n - 1]])
    positions = np.searchsorted(terminal_idx, np.arange(n), side="left")
    return terminal_idx[positions].astype(np.int64)
