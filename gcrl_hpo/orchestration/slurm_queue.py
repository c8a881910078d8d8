"""Whether a submitted job has ended, on clusters with and without SLURM accounting.

submitit reads a SLURM job's state from ``sacct``. Without accounting (``accounting_storage/none``, common on small
clusters) ``sacct`` only answers "Slurm accounting storage is disabled", every job stays UNKNOWN, and a ``--wait``
would wait forever on an empty queue. :func:`job_ended` asks ``squeue`` instead there: a job it no
longer lists as pending, running, requeued or suspended (or no longer knows at all) has ended. With accounting, and
for submitit's local jobs, submitit's own answer is used.
"""

from __future__ import annotations

import functools
import subprocess
from typing import Any

__all__ = ["accounting_available", "job_ended", "squeue_states"]

# squeue's long state names of a job that is still coming or going (everything else has ended).
_ALIVE = {
    "PENDING", "RUNNING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED", "RESIZING", "SUSPENDED", "CONFIGURING",
    "COMPLETING", "SIGNALING", "STAGE_OUT", "STOPPED", "RESV_DEL_HOLD",
}  # fmt: skip
_TIMEOUT = 30


@functools.cache
def accounting_available() -> bool:
    """Whether ``sacct`` answers on this machine (cached for the process)."""
    try:
        out = subprocess.run(["sacct", "-n", "-X", "-o", "JobID"], capture_output=True, text=True, timeout=_TIMEOUT)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and "accounting storage is disabled" not in (out.stdout + out.stderr).lower()


def squeue_states(job_id: str) -> list[str] | None:
    """squeue's states of ``job_id`` (an array task ``<id>_<i>`` too): ``[]`` when SLURM no longer knows the job,
    ``None`` when squeue cannot be asked (no SLURM here, or it timed out)."""
    try:
        out = subprocess.run(
            ["squeue", "-h", "-j", str(job_id), "-o", "%T"], capture_output=True, text=True, timeout=_TIMEOUT
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        return [] if "invalid job id" in out.stderr.lower() else None
    return out.stdout.split()


def job_ended(job: Any) -> bool:
    """Whether the submitit ``job`` has ended (finished, failed, cancelled or timed out for good)."""
    import submitit

    if not isinstance(job, submitit.SlurmJob) or accounting_available():
        return bool(job.done())
    if job.paths.result_pickle.exists():
        return True
    states = squeue_states(job.job_id)
    if states is None:
        return False  # cannot tell now: ask again at the next poll
    return not any(state in _ALIVE for state in states)
