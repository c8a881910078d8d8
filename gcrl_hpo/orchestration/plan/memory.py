"""From the measured training step to memory: bytes of one member, of a worker batch, and the largest batch that fits.

On CUDA the training peak of M members is fitted through the measured peaks at M = 1 and the measured M; elsewhere it
is the training state plus the step's tensors ``A·min(M, chunk) + G·M`` (member chunks bound the activations on a
CPU), fitted through the tracked steps at those member counts. The diagnostics afterwards need ``M × pairs`` float32
advantages; on a CPU device the dataset arrays and the evaluation envs share the worker's RAM.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.plan.data import dataset_bytes
from gcrl_hpo.orchestration.plan.measure_training import TrainingMeasurement
from gcrl_hpo.orchestration.plan.results import DiagnosticsCost, EvaluationRate, MemoryEstimate

__all__ = ["estimate_memory"]


@dataclass(frozen=True)
class _Footprint:
    """A worker's peak of m members: ``host_fixed`` + its env lanes' bytes + the larger of training
    (``train_fixed + m · train_per_member``) and diagnostics (``diag_fixed + m · diag_per_member``), in
    ``device_memory`` bytes of ``source`` (``None``: unknown)."""

    train_fixed: int
    train_per_member: int
    diag_fixed: int
    diag_per_member: int
    host_fixed: int
    lane_bytes: int
    device_memory: int | None
    source: str

    def need(self, members: int, evaluation: EvaluationRate) -> int:
        envs = evaluation.lanes(members) * self.lane_bytes
        train = self.train_fixed + members * self.train_per_member
        return self.host_fixed + envs + max(train, self.diag_fixed + members * self.diag_per_member)

    def max_members(self, evaluation: EvaluationRate) -> int | None:
        """The most members whose :meth:`need` fits the device memory (``None`` if it is unknown)."""
        if self.device_memory is None:
            return None
        slope = max(self.train_per_member, self.diag_per_member, 1)
        base = self.host_fixed + evaluation.max_envs * self.lane_bytes + max(self.train_fixed, self.diag_fixed)
        members = max(0, int((self.device_memory - base) // slope))
        while members > 0 and self.need(members, evaluation) > self.device_memory:
            members -= 1
        return members


def _cuda_footprint(tm: TrainingMeasurement, device: torch.device, diag_per_member: int) -> _Footprint:
    """Training bytes per member and fixed, from the CUDA peaks at M = 1 and at the measured M."""
    measured = tm.rate.members
    peak_one, peak_m = int(tm.peak_one or 0), int(tm.peak_measured or 0)
    if measured > 1:
        per_member = max(0, (peak_m - peak_one) // (measured - 1))
    else:
        per_member = max(0, peak_one - tm.dataset_device_bytes)
    return _Footprint(
        train_fixed=max(0, peak_one - per_member),
        train_per_member=per_member,
        diag_fixed=tm.dataset_device_bytes,
        diag_per_member=diag_per_member,
        host_fixed=0,
        lane_bytes=0,
        device_memory=int(torch.cuda.get_device_properties(device).total_memory),
        source="GPU memory (total)",
    )


def _tracked_footprint(
    tm: TrainingMeasurement,
    device: torch.device,
    batch: int,
    host_dataset: int,
    rss_lane: int,
    diag_per_member: int,
    available_ram: int | None,
) -> _Footprint:
    """Training bytes per member and fixed, from the training state and the tracked steps at M = 1 and the measured
    M: the step's transients ``A·min(M, chunk) + G·M``."""
    measured = tm.rate.members
    one, at_m = tm.step_bytes_one, tm.step_bytes_measured
    chunk = tm.chunk_at_batch
    activation, growth = 0.0, float(one)
    if measured > 1 and min(measured, chunk) != measured:
        # one = A + G; at_m = A·c + G·M  →  A (c − M) = at_m − M·one
        c = min(measured, chunk)
        activation = max(0.0, (at_m - measured * one) / (c - measured))
        growth = max(0.0, one - activation)
    elif measured > 1:
        growth = at_m / measured
    cpu = device.type == "cpu"
    return _Footprint(
        train_fixed=int(round(activation * min(chunk, batch))) + tm.dataset_device_bytes,
        train_per_member=tm.state_bytes_per_member + int(round(growth)),
        diag_fixed=0,
        diag_per_member=diag_per_member,
        host_fixed=host_dataset if cpu else 0,
        lane_bytes=rss_lane if cpu else 0,  # the envs share a CPU device's RAM
        device_memory=available_ram if cpu else None,
        source="RAM available (MemAvailable)" if cpu else f"{device.type} memory (unknown)",
    )


def estimate_memory(
    spec: LandscapeSpec,
    agent: Agent,
    tm: TrainingMeasurement,
    train: GoalDataset,
    val: GoalDataset,
    evaluation: EvaluationRate,
    rss_lane: int,
    diagnostics: DiagnosticsCost,
    device: torch.device,
    batch: int,
    available_ram: int | None,
) -> MemoryEstimate:
    """The memory of one member and of a worker batch of ``batch`` members, and the largest batch that fits."""
    cuda = device.type == "cuda"
    measured = tm.rate.members
    state = tm.state_bytes_per_member
    host_dataset = dataset_bytes(train) + dataset_bytes(val)
    diag_probe = 4 * diagnostics.pairs + 4 * spec.diagnostics.batch_size * (spec.diagnostics.negatives + 1)
    if cuda:
        footprint = _cuda_footprint(tm, device, state + diag_probe)
    else:
        footprint = _tracked_footprint(tm, device, batch, host_dataset, rss_lane, state + diag_probe, available_ram)
    worker_measured = cuda and measured == batch
    worker = footprint.need(batch, evaluation)
    if worker_measured:
        diag_peak = footprint.diag_fixed + batch * footprint.diag_per_member
        worker = footprint.host_fixed + max(int(tm.peak_measured or 0), diag_peak)
    # One member alone: its training state and one step's tensors (on CUDA its peak above the dataset).
    one_member = max(0, int(tm.peak_one or 0) - tm.dataset_device_bytes) if cuda else state + tm.step_bytes_one
    max_members = footprint.max_members(evaluation)
    return MemoryEstimate(
        method=tm.method,
        params_per_member=agent.layout.total,
        target_per_member=agent.target_layout.total if agent.target_layout is not None else 0,
        state_bytes_per_member=state,
        step_bytes_one_member=int(tm.step_bytes_one if not cuda else (tm.peak_one or 0)),
        step_bytes_measured=int(tm.step_bytes_measured if not cuda else (tm.peak_measured or 0)),
        measured_members=measured,
        dataset_device_bytes=tm.dataset_device_bytes,
        dataset_host_bytes=host_dataset,
        eval_env_host_bytes=evaluation.lanes(batch) * rss_lane,
        train_fixed_bytes=footprint.train_fixed,
        train_bytes_per_member=footprint.train_per_member,
        diagnostics_fixed_bytes=footprint.diag_fixed,
        diagnostics_bytes_per_member=footprint.diag_per_member,
        one_member_bytes=int(one_member),
        worker_members=batch,
        worker_bytes=int(worker),
        worker_measured=worker_measured,
        device_memory_bytes=footprint.device_memory,
        device_memory_source=footprint.source,
        max_members_per_worker=max_members,
        max_members_per_worker_whole=None if max_members is None else max_members // spec.seeds * spec.seeds,
    )
