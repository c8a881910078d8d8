"""Local CPU workers share one machine: how much slower each trains than the plan's single measuring process.

``run --workers N`` (N > 1) starts N worker processes on this machine, each with ``cpu_count // N`` torch threads,
beside whatever else the machine runs; one worker trains in ``run``'s own process. The plan measures in one process.
When the processes' threads and the other work want more cores than there are, each gets a share, and its rates drop
by the ratio of its share to the measuring process's share (:func:`cpu_slowdown`). Other work is measured as the
machine's busy cores over a short window while the plan's own process sleeps (:func:`background_cpus`, from
``/proc/stat``). Without ``/proc/stat`` the background is taken as 0.
"""

from __future__ import annotations

import os
import time

__all__ = ["background_cpus", "cpu_share", "cpu_slowdown"]


def _busy_and_total_jiffies() -> tuple[int, int] | None:
    try:
        with open("/proc/stat") as handle:
            fields = handle.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    values = [int(v) for v in fields[1:]]
    idle = values[3] + (values[4] if len(values) > 4 else 0)  # idle + iowait
    return sum(values) - idle, sum(values)


def background_cpus(seconds: float = 1.0) -> float:
    """How many cores other work keeps busy: the machine's busy share over ``seconds`` while this process sleeps,
    times the core count (0 where ``/proc/stat`` cannot be read)."""
    before = _busy_and_total_jiffies()
    time.sleep(seconds)
    after = _busy_and_total_jiffies()
    if before is None or after is None or after[1] <= before[1]:
        return 0.0
    busy = (after[0] - before[0]) / (after[1] - before[1])
    return max(0.0, busy * (os.cpu_count() or 1))


def cpu_share(demand: float, background: float, cores: int) -> float:
    """The share of a core each of ``demand`` runnable threads gets beside ``background`` busy cores on ``cores``."""
    return min(1.0, cores / max(demand + background, 1e-9))


def cpu_slowdown(workers: int, plan_threads: int, background: float, cores: int | None = None) -> float:
    """How many times longer a local worker's work takes than the plan measured (≥ 1 when workers crowd the cores).

    One worker trains in the process that runs it, with its threads (``plan_threads``, as the plan measured); each
    of several runs ``max(1, cores // workers)`` threads (what ``run --workers`` gives them). Each thread is compared
    by its share of a core, beside the same ``background`` as measured."""
    cores = cores or os.cpu_count() or 1
    threads = plan_threads if workers == 1 else max(1, cores // workers)
    measured = cpu_share(plan_threads, background, cores)
    run = cpu_share(workers * threads, background, cores)
    return max(1.0, measured / run)
