"""The torch measurement of the extraction diagnostics: building the spec's probe, and computing on a reduced one.

:func:`measure_diagnostics` times building the spec's probe (once per phase job) and
:func:`~gcrl_hpo.training.diagnostics.compute_diagnostics` on one batch of at most 32 anchors with the spec's negatives,
per member and per (anchor, goal) pair.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.names import DatasetName
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.plan.machine import synchronize
from gcrl_hpo.orchestration.plan.results import DiagnosticsCost

if TYPE_CHECKING:
    from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches

__all__ = ["DIAGNOSTICS_MEASURE_ANCHORS", "DIAGNOSTICS_MEASURE_MEMBERS", "measure_diagnostics"]

#: Anchors of the reduced diagnostics probe, and members it is measured with.
DIAGNOSTICS_MEASURE_ANCHORS = 32
DIAGNOSTICS_MEASURE_MEMBERS = 2


def _probe(
    spec: LandscapeSpec,
    name: DatasetName,
    agent: Agent,
    val: GoalDataset,
    device: torch.device,
    batch_size: int,
    num_batches: int,
) -> DiagnosticBatches:
    """A diagnostics probe of the spec's negatives over ``num_batches`` batches of ``batch_size`` anchors."""
    from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches, maze_xy_dims

    probe_spec = spec.diagnostics
    return DiagnosticBatches.build(
        val,
        agent.config.sampling,
        batch_size=batch_size,
        num_batches=num_batches,
        num_negatives=probe_spec.negatives,
        negatives=probe_spec.negative_goals,
        xy_dims=maze_xy_dims(name),
        device=device,
    )


def measure_diagnostics(
    spec: LandscapeSpec,
    name: DatasetName,
    agent: Agent,
    val: GoalDataset,
    device: torch.device,
    progress: Callable[[str], None],
) -> DiagnosticsCost:
    """The seconds of building the spec's probe and of computing the diagnostics per member and (anchor, goal) pair."""
    from gcrl_hpo.training.diagnostics import compute_diagnostics

    probe_spec = spec.diagnostics
    progress(f"diagnostics: probe {probe_spec.batches} × {probe_spec.batch_size} anchors × {probe_spec.negatives}")
    start = time.perf_counter()
    probe = _probe(spec, name, agent, val, device, probe_spec.batch_size, probe_spec.batches)
    build_seconds = time.perf_counter() - start
    pairs = probe.num_pairs
    del probe
    small = _probe(spec, name, agent, val, device, min(probe_spec.batch_size, DIAGNOSTICS_MEASURE_ANCHORS), 1)
    members = DIAGNOSTICS_MEASURE_MEMBERS
    params = agent.layout.init(range(members), device)
    temperatures = torch.full((members,), 3.0, device=device)
    compute_diagnostics(agent, params, small, temperatures, w_max=agent.config.w_max)  # warm-up
    synchronize(device)
    start = time.perf_counter()
    compute_diagnostics(agent, params, small, temperatures, w_max=agent.config.w_max)
    synchronize(device)
    seconds = time.perf_counter() - start
    return DiagnosticsCost(
        pairs=pairs,
        build_seconds=build_seconds,
        seconds_per_member_pair=seconds / (members * small.num_pairs),
        measured={"members": members, "pairs": small.num_pairs, "seconds": seconds},
    )
