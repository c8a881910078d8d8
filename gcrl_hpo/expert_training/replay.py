"""A replay buffer per member, stored as one ``[M, capacity, ·]`` tensor per field on the training device.

All members step in lockstep, so every member's slice holds the same number of transitions; each member samples its
own indices from its own generator (OGBench's ``ReplayBuffer``: uniform over the filled part, overwriting the oldest
transition once full).
"""

from __future__ import annotations

import numpy as np
import torch


class MemberReplayBuffer:
    """Transitions of M members: ``observations`` / ``next_observations`` ``[M, C, obs]``, ``actions`` ``[M, C, A]``,
    ``rewards`` / ``masks`` ``[M, C]`` (float32)."""

    def __init__(self, members: int, capacity: int, obs_dim: int, action_dim: int, device: torch.device | str):
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.device = torch.device(device)
        shapes = {
            "observations": (obs_dim,),
            "actions": (action_dim,),
            "rewards": (),
            "masks": (),
            "next_observations": (obs_dim,),
        }
        self.fields = {
            key: torch.zeros((members, capacity, *shape), dtype=torch.float32, device=self.device)
            for key, shape in shapes.items()
        }
        self._members = torch.arange(members, device=self.device).unsqueeze(1)  # [M, 1]
        self.size = 0
        self.pointer = 0

    def add(self, **transition: np.ndarray) -> None:
        """Append one transition per member (each field ``[M, ·]``)."""
        for key, buffer in self.fields.items():
            buffer[:, self.pointer] = torch.as_tensor(transition[key], dtype=torch.float32).to(self.device)
        self.pointer = (self.pointer + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, indices: torch.Tensor) -> dict[str, torch.Tensor]:
        """Gather ``[M, B, ·]`` at ``indices`` ``[M, B]`` (int64, each row from its member's slice)."""
        return {key: buffer[self._members, indices] for key, buffer in self.fields.items()}
