"""Member chunks: how many members' forward and backward passes run at once on a CPU.

A step's element-wise passes (GELU, LayerNorm, the losses) read and write every activation, and the backward pass
reads back what the forward saved. While one chunk's activations stay in the caches those passes run at the cache's
speed; once they spill, every pass streams from memory. What decides it is how much a member's losses keep for their
backward pass: :func:`saved_elements` counts it by running one member's losses once on zeros under
``torch.autograd.graph.saved_tensors_hooks``: the elements of the distinct storages autograd saves (an ensemble's
heads and the batches a loss concatenates, e.g. GCIVL's V̄ on ``[s'; s]``, included). "auto" gives chunks of about
:data:`CPU_CHUNK_ELEMENTS` of those elements, and at least :data:`MIN_CPU_CHUNK` members.
"""

from __future__ import annotations

import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.sampler import batch_shapes

__all__ = ["CPU_CHUNK_ELEMENTS", "MIN_CPU_CHUNK", "member_chunk_size", "saved_elements"]

#: Elements the losses of one member chunk save for backward, on a CPU (``member_chunk="auto"``). Measured on a
#: 2-core AMD EPYC (Zen 4), B 256, 256×2, M 16, float32 eager, member-steps/s as a multiple of M = 1's, best of 4–6
#: rounds alternating every chunk size with M = 1 in one process (2026-12-21; the machine's speed drifted a lot):
#: GCIVL (1.6 M saved elements per member) chunks of 1/2/4/8/16: 0.87/1.31/1.60/1.53/1.17, in another run 4/5:
#: 1.16/1.18; GCIQL (2.2 M) 2/4/8/16: 1.18/1.33/1.18/1.21 and 1.19/1.41/1.21/1.21, in another run 3/4: 0.91/1.09;
#: QRL (3.0 M) 1/2/4: 1.01/1.27/1.20; CRL (5.8 M) 1/2/4: 0.92/1.07/1.01. 9 · 2^20 gives GCIVL 5, GCIQL 4, QRL 3 and
#: CRL 2 (by the floor).
CPU_CHUNK_ELEMENTS = 9 << 20
#: The smallest "auto" chunk: a chunk of one member pays the whole loss's per-operator cost (Python, dispatch) for one
#: member, and measured slower than chunks of two for every agent above.
MIN_CPU_CHUNK = 2


def saved_elements(agent: Agent) -> int:
    """Elements of the distinct storages one member's losses save for their backward pass, at the agent's batch size
    (one forward pass of one member on zeros; tens of milliseconds at the landscape's sizes)."""
    shapes = batch_shapes(1, agent.config.batch_size, agent.obs_dim, agent.action_dim, agent.hierarchical)
    batch = {key: torch.zeros(shape) for key, shape in shapes.items()}
    params = torch.zeros(1, agent.layout.total, requires_grad=True)
    target = None
    if agent.target_layout is not None:
        target = agent.target_layout.unpack(torch.zeros(1, agent.target_layout.total))
    storages: dict[int, int] = {}

    def pack(tensor: torch.Tensor) -> torch.Tensor:
        storage = tensor.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes() // tensor.element_size()
        return tensor

    with torch.enable_grad(), torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        agent.losses(agent.layout.unpack(params), target, batch, torch.ones(1))
    return sum(storages.values())


def member_chunk_size(value: int | str | None, members: int, device: torch.device, agent: Agent) -> int:
    """Members per chunk: ``value`` itself (a positive int), all of them (``None``, or "auto" off the CPU), or for
    "auto" on a CPU about :data:`CPU_CHUNK_ELEMENTS` // :func:`saved_elements` members, at least
    :data:`MIN_CPU_CHUNK` and at most ``members``."""
    if value is None:
        return max(1, members)
    if value == "auto":
        if device.type != "cpu":
            return max(1, members)
        return max(1, min(members, max(MIN_CPU_CHUNK, CPU_CHUNK_ELEMENTS // saved_elements(agent))))
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"member_chunk = {value!r}: a positive number of members, 'auto' or None")
    return value
