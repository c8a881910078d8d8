"""The structural axes of a landscape in a plan: the costliest structure it measures, and the batches of one structure.

Structural axes (:data:`~gcrl_hpo.landscape.axes.STRUCTURAL_FIELDS`: network widths, batch size, latent size) change a
member's cost, and only configurations of one structure share a worker batch; per-member axes change no cost.
"""

from __future__ import annotations

from gcrl_hpo.agents.base import AgentConfig
from gcrl_hpo.landscape.axes import STRUCTURAL_FIELDS, apply_point, structure_key
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.plan.projection import batch_sizes

__all__ = ["costliest_config", "structural_axes", "structure_batches"]


def structural_axes(spec: LandscapeSpec) -> list[str]:
    """The spec's search-space axes that are structural, in search-space order."""
    return [name for name in spec.search_space.names if name in STRUCTURAL_FIELDS]


def costliest_config(spec: LandscapeSpec) -> tuple[AgentConfig, dict[str, int]]:
    """The configuration of the landscape's costliest batch, and its structural axes' values (``{}`` without any).

    Every structural axis (widths, batch size, latent size) costs more time and memory the larger it is, so each is
    taken at its largest value among the design's points (a tuning study has no design: at its search space's upper
    bound); per-member axes stay at the base configuration's values, they change no cost. Without a structural axis
    this is the spec's agent config."""
    base = spec.agent_config()
    names = structural_axes(spec)
    if not names:
        return base, {}
    if spec.tuning is None:
        from gcrl_hpo.landscape.design import landscape_design

        design = landscape_design(spec)
        values = {name: max(int(point.values[name]) for point in design) for name in names}
    else:
        dims = spec.search_space.dimensions()
        values = {name: int(dims[name].high) for name in names}
    return apply_point(base, values), values


def structure_batches(spec: LandscapeSpec) -> list[int]:
    """Member counts of a phase's worker batches in claim order.

    A worker claims WAITING trials in trial-number (design) order: the first one and the next ones of its network
    structure, up to ⌊members_per_worker / seeds⌋ configurations. Without structural axes that is
    :func:`batch_sizes`; a tuning study's proposals are unknown beforehand, so it gets :func:`batch_sizes` too."""
    mpw, seeds = spec.worker.members_per_worker, spec.seeds
    if not structural_axes(spec) or spec.tuning is not None:
        return batch_sizes(spec.design.size, seeds, mpw)
    from gcrl_hpo.landscape.design import landscape_design

    base = spec.agent_config()
    keys = [structure_key(apply_point(base, point.values)) for point in landscape_design(spec)]
    per_claim = max(1, mpw // seeds)
    waiting = list(range(len(keys)))
    sizes = []
    while waiting:
        claim = [i for i in waiting if keys[i] == keys[waiting[0]]][:per_claim]
        sizes.append(len(claim) * seeds)
        taken = set(claim)
        waiting = [i for i in waiting if i not in taken]
    return sizes
