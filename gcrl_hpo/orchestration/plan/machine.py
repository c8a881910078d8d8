"""Probes of the machine a plan measures on: the device (checked, named, synchronised) and its host memory."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import torch

from gcrl_hpo.orchestration.plan.errors import PlanError

__all__ = ["available_ram", "check_device", "device_name", "rss_bytes", "synchronize", "worker_import_seconds"]


def check_device(device: str) -> torch.device:
    """``device`` as a :class:`torch.device`; :class:`PlanError` if this machine lacks it."""
    kind = device.partition(":")[0]
    if kind == "cuda" and not torch.cuda.is_available():
        raise PlanError(
            f"device {device!r} is not available on this machine (torch.cuda.is_available() is False); plan for "
            "this machine's CPU with --device cpu, or run the plan on the GPU machine"
        )
    if kind == "cuda":
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise PlanError(f"device {device!r} does not exist: {torch.cuda.device_count()} CUDA device(s) here")
    if kind == "mps" and not torch.backends.mps.is_available():
        raise PlanError("device 'mps' is not available on this machine; use --device cpu")
    return torch.device(device)


def device_name(device: torch.device) -> str:
    """The GPU's name, or the CPU and torch thread counts, or the device type."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    if device.type == "cpu":
        return f"{os.cpu_count()} CPU(s), {torch.get_num_threads()} torch thread(s)"
    return device.type


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (a no-op off CUDA), so that a timer reads the work done."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def rss_bytes() -> int:
    """This process's resident memory (``/proc/self/statm``); 0 where it cannot be read."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def available_ram() -> int | None:
    """RAM available for new work: ``MemAvailable`` of ``/proc/meminfo``, else the free pages; ``None`` if unknown."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return None


def worker_import_seconds() -> float:
    """Wall seconds a fresh worker process takes to import what it trains with (torch, the worker, the agents): a
    worker process's start-up before it loads its data, timed in a child interpreter as a worker starts."""
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", "import gcrl_hpo.orchestration.worker, gcrl_hpo.agents.registry"],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return time.perf_counter() - start
