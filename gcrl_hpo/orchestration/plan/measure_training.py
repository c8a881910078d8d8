"""The torch measurements of training: the update-step rate, its memory, and one member's checkpoint.

:func:`measure_training` times real :meth:`MemberTrainer.step <gcrl_hpo.training.train.MemberTrainer.step>` calls
of M members after one warm-up step, and measures the step's memory at M and at one member: on CUDA the
``torch.cuda.max_memory_allocated`` peak, elsewhere the tensors one eager step allocates (tracked by a
``TorchDispatchMode``). It also serialises one member's checkpoint (bytes and seconds).
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.orchestration.plan.machine import synchronize
from gcrl_hpo.orchestration.plan.results import CheckpointCost, TrainingRate

__all__ = ["CPU_MEASURE_MEMBERS", "TrainingMeasurement", "measure_training"]

#: Members measured at most on a CPU (the rate is scaled per member to the worker batch).
CPU_MEASURE_MEMBERS = 8

CUDA_METHOD = "measured: torch.cuda.max_memory_allocated over real steps (peak statistics reset first)"
TRACKED_METHOD = "accounted: training state from the [M, P] tensors + the tensors one eager step allocates (tracked)"


class _TensorPeak:
    """Peak bytes of the tensors allocated (and not yet freed) while active, by every operator dispatched.

    Outputs that alias an input (views, in-place ops) and storages seen before are not counted again; a storage's
    bytes are released when its last reference dies (weak references to the storage objects)."""

    def __init__(self) -> None:
        from torch.utils._python_dispatch import TorchDispatchMode
        from torch.utils._pytree import tree_leaves

        tracker = self

        class Mode(TorchDispatchMode):
            def __torch_dispatch__(self, func, types, args=(), kwargs=None):
                out = func(*args, **(kwargs or {}))
                inputs = {
                    t.untyped_storage().data_ptr() for t in tree_leaves((args, kwargs)) if isinstance(t, torch.Tensor)
                }
                for t in tree_leaves(out):
                    if isinstance(t, torch.Tensor):
                        tracker._allocated(t, inputs)
                return out

        self._mode = Mode()
        self._live: dict[int, int] = {}
        self.current = 0
        self.peak = 0

    def _allocated(self, tensor: torch.Tensor, inputs: set[int]) -> None:
        storage = tensor.untyped_storage()
        key = id(storage)
        if key in self._live or storage.data_ptr() in inputs:
            return
        size = int(storage.nbytes())
        self._live[key] = size
        self.current += size
        self.peak = max(self.peak, self.current)
        weakref.finalize(storage, self._freed, key)

    def _freed(self, key: int) -> None:
        self.current -= self._live.pop(key, 0)

    def __enter__(self) -> _TensorPeak:
        self._mode.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._mode.__exit__(*exc)


@dataclass
class TrainingMeasurement:
    """What :func:`measure_training` measured: the step rate, the step's memory, and one member's checkpoint.

    ``peak_one`` / ``peak_measured``: on CUDA, the peak above the allocations before the trainer, at M = 1 and at the
    measured M (``None`` elsewhere); ``step_bytes_one`` / ``step_bytes_measured``: elsewhere, the tracked tensors of one
    eager step at those member counts. ``chunk_at_batch`` is the member chunk of a full worker batch."""

    rate: TrainingRate
    state_bytes_per_member: int
    step_bytes_one: int
    step_bytes_measured: int
    peak_one: int | None
    peak_measured: int | None
    dataset_device_bytes: int
    chunk_at_batch: int
    checkpoint: CheckpointCost
    method: str


def _tracked_step(trainer: Any) -> int:
    """Peak bytes of the tensors one eager :meth:`MemberTrainer.step` allocates."""
    with _TensorPeak() as tracker:
        trainer.step()
    return tracker.peak


def _state_bytes(trainer: Any) -> int:
    state = trainer.state
    tensors = [state.params, state.adam.exp_avg, state.adam.exp_avg_sq, state.adam.count, state.steps]
    tensors.append(state.diverged_at)
    if state.target is not None:
        tensors.append(state.target)
    return int(sum(t.numel() * t.element_size() for t in tensors))


def _members(count: int) -> list[Any]:
    from gcrl_hpo.training.train import Member

    return [Member(init_seed=i, data_seed=i, learning_rate=3e-4, awr_temperature=3.0) for i in range(count)]


def _trainer(agent: Agent, dataset: GoalDataset, members: int, device: torch.device, **options: Any) -> Any:
    from gcrl_hpo.training.train import MemberTrainer

    return MemberTrainer(agent, dataset, _members(members), device=device, **options)


def measure_training(
    agent: Agent,
    dataset: GoalDataset,
    device: torch.device,
    members: int,
    batch_members: int,
    compile: bool,
    min_steps: int,
    min_seconds: float,
    progress: Callable[[str], None],
    precision: str = "float32",
) -> TrainingMeasurement:
    """Time real steps at ``members`` members (halving on a CUDA out-of-memory error) and measure their memory."""
    while True:
        try:
            return _measure_training_at(
                agent, dataset, device, members, batch_members, compile, min_steps, min_seconds, progress, precision
            )
        except torch.cuda.OutOfMemoryError:
            if device.type != "cuda" or members <= 1:
                raise
            torch.cuda.empty_cache()
            progress(f"out of GPU memory at M = {members}; measuring at {members // 2}")
            members //= 2


def _dataset_device_bytes(trainer: Any, device: torch.device) -> int:
    """Bytes of the sampler's tables on the device (0 on a CPU, where they share the dataset's arrays)."""
    if device.type == "cpu":
        return 0
    tables = [t for t in vars(trainer.sampler).values() if isinstance(t, torch.Tensor)]
    return int(sum(t.untyped_storage().nbytes() for t in tables))


def _timed_steps(
    trainer: Any, device: torch.device, compile: bool, min_steps: int, min_seconds: float
) -> tuple[float, int, int, float]:
    """``(warm-up seconds, tracked step bytes, timed steps, their seconds)``: one warm-up step, then (on CUDA) the
    peak statistics reset or (eager, elsewhere) one tracked step, then at least ``min_steps`` timed steps lasting at
    least ``min_seconds`` (at most 1000 steps for the seconds)."""
    start = time.perf_counter()
    trainer.step()
    synchronize(device)
    warmup = time.perf_counter() - start
    step_measured = 0
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    elif not compile:
        step_measured = _tracked_step(trainer)
    steps, start = 0, time.perf_counter()
    while steps < min_steps or (time.perf_counter() - start < min_seconds and steps < 1000):
        trainer.step()
        steps += 1
    synchronize(device)
    return warmup, step_measured, steps, time.perf_counter() - start


def _checkpoint_cost(trainer: Any) -> CheckpointCost:
    """Bytes and seconds of serialising the trainer's first member."""
    from gcrl_hpo.training.checkpoint import member_checkpoint_bytes

    start = time.perf_counter()
    blob = member_checkpoint_bytes(trainer, 0, extra={"landscape": "plan", "phase": 1, "config_index": 0, "seed": 0})
    return CheckpointCost(len(blob), time.perf_counter() - start)


def _one_member_step(agent: Agent, dataset: GoalDataset, device: torch.device, precision: str) -> int:
    """One member's step alone, after a warm-up step: its CUDA peak above the allocations before it, or elsewhere
    the tensors its eager step allocates."""
    cuda = device.type == "cuda"
    if cuda:
        torch.cuda.empty_cache()
        base = torch.cuda.memory_allocated(device)
    one = _trainer(agent, dataset, 1, device, precision=precision)
    one.step()
    synchronize(device)
    if cuda:
        torch.cuda.reset_peak_memory_stats(device)
        one.step()
        synchronize(device)
        return torch.cuda.max_memory_allocated(device) - base
    return _tracked_step(one)


def _measure_training_at(
    agent: Agent,
    dataset: GoalDataset,
    device: torch.device,
    members: int,
    batch_members: int,
    compile: bool,
    min_steps: int,
    min_seconds: float,
    progress: Callable[[str], None],
    precision: str = "float32",
) -> TrainingMeasurement:
    from gcrl_hpo.training.chunks import member_chunk_size

    cuda = device.type == "cuda"
    mode = "compiled" if compile else "eager"
    progress(f"training: {mode} {precision} update steps of {members} member(s) on {device}")
    base = torch.cuda.memory_allocated(device) if cuda else 0
    trainer = _trainer(agent, dataset, members, device, compile=compile, precision=precision)
    dataset_device = _dataset_device_bytes(trainer, device)
    warmup, step_measured, steps, seconds = _timed_steps(trainer, device, compile, min_steps, min_seconds)
    peak_measured = torch.cuda.max_memory_allocated(device) - base if cuda else None
    state_per_member = _state_bytes(trainer) // members
    checkpoint = _checkpoint_cost(trainer)
    rate = TrainingRate(members, steps, seconds, compile, warmup, trainer.member_chunk)
    del trainer
    if compile and not cuda:  # the tracker needs eager operators: the same step, uncompiled
        step_measured = _tracked_step(_trainer(agent, dataset, members, device, precision=precision))
    # One member alone: its CUDA peak, or its tracked step.
    step_one, peak_one = step_measured, peak_measured
    if members > 1:
        if cuda:
            peak_one = _one_member_step(agent, dataset, device, precision)
        else:
            step_one = _one_member_step(agent, dataset, device, precision)
    return TrainingMeasurement(
        rate=rate,
        state_bytes_per_member=state_per_member,
        step_bytes_one=step_one,
        step_bytes_measured=step_measured,
        peak_one=peak_one,
        peak_measured=peak_measured,
        dataset_device_bytes=dataset_device,
        chunk_at_batch=member_chunk_size("auto", batch_members, device, agent),
        checkpoint=checkpoint,
        method=CUDA_METHOD if cuda else TRACKED_METHOD,
    )
