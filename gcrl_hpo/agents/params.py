"""Parameters of M members as one flat ``[M, P]`` tensor, with named views for the networks.

Every member's parameters are one row of a single tensor. The optimiser, the target-network EMA, divergence checks,
checkpoints and "copy the best member's state into every member" are then single tensor operations, and the member
axis stays batched end to end. Networks read their weights through :meth:`ParamLayout.unpack`, which splits the row
into named views (``torch.split`` is differentiable, and its backward is one concatenation into ``[M, P]``).

A layout is a list of named tensors in groups (``value``, ``critic``, ``actor``, …); every group occupies one contiguous
column range, so a target network over one group is a slice.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch


@dataclass(frozen=True)
class ParamSpec:
    """One named parameter tensor of one member.

    Attributes:
        name: ``<group>/<net>/<layer>/<kind>``, e.g. ``value/v/0/w``.
        shape: per-member shape, e.g. ``(2, 512, 512)`` for an ensemble of two 512×512 weights.
        init: ``xavier`` (Glorot-uniform over the last two axes), ``zeros`` or ``ones``.
        gain: multiplies the Xavier bound (0.1 for the actor's mean head, i.e. variance scaling 0.01).
    """

    name: str
    shape: tuple[int, ...]
    init: str = "xavier"
    gain: float = 1.0

    @property
    def numel(self) -> int:
        return math.prod(self.shape)

    @property
    def group(self) -> str:
        return self.name.split("/", 1)[0]


@dataclass
class ParamLayout:
    """Where each named tensor sits in a member's flat parameter row."""

    specs: list[ParamSpec]
    sizes: list[int] = field(init=False)
    groups: dict[str, tuple[int, int]] = field(init=False)

    def __post_init__(self) -> None:
        self.sizes = [spec.numel for spec in self.specs]
        self.groups = {}
        offset = 0
        for spec, size in zip(self.specs, self.sizes, strict=True):
            start, end = self.groups.get(spec.group, (offset, offset))
            if end != offset:
                raise ValueError(f"group {spec.group!r} is not contiguous in the layout (at {spec.name})")
            self.groups[spec.group] = (start, offset + size)
            offset += size
        names = [spec.name for spec in self.specs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate parameter names in layout")

    @property
    def total(self) -> int:
        """P, parameters per member."""
        return sum(self.sizes)

    def group_slice(self, group: str) -> slice:
        start, end = self.groups[group]
        return slice(start, end)

    def group_sizes(self) -> dict[str, int]:
        return {group: end - start for group, (start, end) in self.groups.items()}

    def unpack(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Named views ``[M, *shape]`` of ``flat`` ``[M, P]`` (differentiable)."""
        members = flat.shape[0]
        pieces = flat.split(self.sizes, dim=1)
        return {spec.name: piece.view(members, *spec.shape) for spec, piece in zip(self.specs, pieces, strict=True)}

    def sub_layout(self, group: str) -> ParamLayout:
        """The layout of one group alone (for a target network over that group)."""
        return ParamLayout([spec for spec in self.specs if spec.group == group])

    def init(self, seeds: Sequence[int], device: torch.device | str = "cpu") -> torch.Tensor:
        """``[M, P]`` initial parameters; member m's row depends only on ``seeds[m]``.

        Xavier-uniform weights (bound ``gain·sqrt(6 / (fan_in + fan_out))`` over the last two axes, each ensemble
        copy drawn independently), zero biases, unit LayerNorm scales. Drawn on the CPU with one generator per member,
        so the result is the same on every device and for every batch composition.
        """
        rows = []
        for seed in seeds:
            generator = torch.Generator().manual_seed(int(seed))
            parts = []
            for spec in self.specs:
                if spec.init == "zeros":
                    parts.append(torch.zeros(spec.numel))
                elif spec.init == "ones":
                    parts.append(torch.ones(spec.numel))
                elif spec.init == "xavier":
                    fan_in, fan_out = spec.shape[-2], spec.shape[-1]
                    bound = spec.gain * math.sqrt(6.0 / (fan_in + fan_out))
                    values = torch.rand(spec.numel, generator=generator, dtype=torch.float32)
                    parts.append(values.mul_(2 * bound).sub_(bound))
                else:
                    raise ValueError(f"unknown init {spec.init!r} for {spec.name}")
            rows.append(torch.cat(parts))
        return torch.stack(rows).to(device)
