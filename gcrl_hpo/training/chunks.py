"""Member chunks: how many members' forward and backward passes run at once on a CPU.

A step's element-wise passes (GELU, LayerNorm, the losses) read and write every activation. While one chunk's
activations stay in the caches those passes run at the cache's speed; once they spill, every pass streams from
memory. What decides it is how much a member's losses write: :func:`forward_elements` counts it by running the
agent's losses on the ``meta`` device (shapes only, no arithmetic): the elements of every tensor their operators
create (views excluded), an ensemble's heads and the batches a loss concatenates (e.g. GCIVL's V̄ on ``[s'; s]``)
included. "auto" gives chunks of about :data:`CPU_CHUNK_ELEMENTS` of those elements, and at least
:data:`MIN_CPU_CHUNK` members.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.sampler import batch_shapes

__all__ = ["CPU_CHUNK_ELEMENTS", "MIN_CPU_CHUNK", "count_created_elements", "forward_elements", "member_chunk_size"]

#: Elements the losses of one member chunk create, on a CPU (``member_chunk="auto"``). Measured on a 2-core AMD EPYC
#: (Zen 4), B 256, 256×2, M 16, float32 eager, member-steps/s as a multiple of M = 1's, best of 4–6 alternated runs:
#: GCIVL (5.7 M elements per member) chunks of 1/2/4/8/16: 0.87/1.31/1.60/1.53/1.17; GCIQL (5.1 M) 2/4/8/16:
#: 1.18/1.33/1.18/1.21 and in a second run 1.19/1.41/1.21/1.21; QRL (12.1 M) 1/2/4: 1.01/1.27/1.20; CRL (7.3 M)
#: 1/2/4: 0.92/1.07/1.01. 3·2^23 gives the best measured chunk of GCIVL (4), GCIQL (4) and QRL (2), and CRL 3.
CPU_CHUNK_ELEMENTS = 3 << 23
#: The smallest "auto" chunk: a chunk of one member pays the whole loss's per-operator cost (Python, dispatch) for one
#: member, and measured slower than chunks of two for every agent above.
MIN_CPU_CHUNK = 2


class _CreatedElements(TorchDispatchMode):
    """Adds up the elements of every tensor an operator returns, but an alias of its input (a view, an in-place
    result: the return's schema carries alias information)."""

    def __init__(self) -> None:
        super().__init__()
        self.elements = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        if all(ret.alias_info is None for ret in func._schema.returns):
            for value in out if isinstance(out, (tuple, list)) else (out,):
                if isinstance(value, torch.Tensor):
                    self.elements += value.numel()
        return out


def count_created_elements(fn: Callable[[], object]) -> int:
    """Elements of the tensors (not views) the operators inside ``fn()`` create."""
    with _CreatedElements() as recorder:
        fn()
    return recorder.elements


def forward_elements(agent: Agent) -> int:
    """Elements the losses of one member create at the agent's batch size (milliseconds: nothing is computed)."""
    meta = torch.device("meta")
    batch = {
        key: torch.empty(shape, device=meta)
        for key, shape in batch_shapes(
            1, agent.config.batch_size, agent.obs_dim, agent.action_dim, agent.hierarchical
        ).items()
    }
    params = torch.empty(1, agent.layout.total, device=meta, requires_grad=True)
    target = None
    if agent.target_layout is not None:
        target = agent.target_layout.unpack(torch.empty(1, agent.target_layout.total, device=meta))
    views = agent.layout.unpack(params)
    with torch.enable_grad():
        return count_created_elements(lambda: agent.losses(views, target, batch, torch.ones(1, device=meta)))


def member_chunk_size(value: int | str | None, members: int, device: torch.device, agent: Agent) -> int:
    """Members per chunk: ``value`` itself (a positive int), all of them (``None``, or "auto" off the CPU), or for
    "auto" on a CPU about :data:`CPU_CHUNK_ELEMENTS` // :func:`forward_elements` members, at least
    :data:`MIN_CPU_CHUNK` and at most ``members``."""
    if value is None:
        return max(1, members)
    if value == "auto":
        if device.type != "cpu":
            return max(1, members)
        return max(1, min(members, max(MIN_CPU_CHUNK, CPU_CHUNK_ELEMENTS // forward_elements(agent))))
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"member_chunk = {value!r}: a positive number of members, 'auto' or None")
    return value
