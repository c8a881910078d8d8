"""What a ``gcrl-hpo submit`` job asks of SLURM and submitit: the resources (:class:`Resources`), the scheduler
parameters of the manager job and of the worker array, the submitit executor that submits them, and the sbatch
script SLURM gets for them.

The submission itself: :mod:`gcrl_hpo.orchestration.slurm`.
"""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcrl_hpo.orchestration.submit_checks import SubmitError

__all__ = [
    "EXECUTORS",
    "Resources",
    "make_executor",
    "manager_parameters",
    "preview_sbatch_script",
    "sbatch_script",
    "worker_parameters",
]

#: The submitit executors ``submit`` can use: SLURM, or processes on this machine (for tests and single machines).
EXECUTORS = ("slurm", "local")


@dataclass(frozen=True)
class Resources:
    """What each job asks the scheduler for.

    Attributes:
        partition: the SLURM partition (required for the SLURM executor).
        time_minutes: each job's time limit; a worker reaching it is requeued (see
            :mod:`gcrl_hpo.orchestration.slurm_jobs`).
        gpus_per_worker: GPUs per worker job (``--gpus-per-node``); the manager gets none unless it calibrates.
        cpus_per_worker: CPUs per worker job (``--cpus-per-task``), also the worker's torch threads.
        mem_gb: memory per worker job in GB (``--mem``).
        account, qos: SLURM ``--account`` / ``--qos``.
        signal_delay_s: seconds before the time limit at which SLURM sends ``USR2`` (``--signal=USR2@<s>``).
        max_requeues: how many times a job that reached its time limit is requeued (submitit's ``max_num_timeout``;
            a preemption does not count).
    """

    partition: str | None = None
    time_minutes: int = 240
    gpus_per_worker: int = 0
    cpus_per_worker: int | None = None
    mem_gb: float | None = None
    account: str | None = None
    qos: str | None = None
    signal_delay_s: int = 120
    max_requeues: int = 10

    def check(self, executor: str) -> None:
        """Refuse settings no scheduler accepts (:class:`SubmitError` naming the option)."""
        if executor not in EXECUTORS:
            raise SubmitError(f"--executor {executor!r}: use one of {', '.join(EXECUTORS)}")
        if executor == "slurm" and not self.partition:
            raise SubmitError("the SLURM executor needs a partition: pass --slurm-partition NAME (see `sinfo -s`)")
        if not isinstance(self.time_minutes, int) or self.time_minutes < 1:
            raise SubmitError(f"--time {self.time_minutes!r}: must be a whole number of minutes ≥ 1")
        if self.gpus_per_worker < 0:
            raise SubmitError(f"--gpus-per-worker {self.gpus_per_worker}: must be ≥ 0")
        if self.cpus_per_worker is not None and self.cpus_per_worker < 1:
            raise SubmitError(f"--cpus-per-worker {self.cpus_per_worker}: must be ≥ 1")
        if self.mem_gb is not None and not self.mem_gb > 0:
            raise SubmitError(f"--mem-gb {self.mem_gb}: must be > 0")
        if self.max_requeues < 0:
            raise SubmitError(f"--max-requeues {self.max_requeues}: must be ≥ 0")
        if not 0 < self.signal_delay_s < 60 * self.time_minutes:
            raise SubmitError(
                f"--signal-delay {self.signal_delay_s}: must be > 0 and shorter than the time limit (--time "
                f"{self.time_minutes} = {60 * self.time_minutes} s), so a worker is warned before it is killed. Fix: "
                "pass a longer --time or a shorter --signal-delay"
            )


def _mem(mem_gb: float) -> str:
    return f"{int(mem_gb)}GB" if mem_gb == int(mem_gb) else f"{int(mem_gb * 1024)}MB"


def _slurm_common(resources: Resources, job_name: str) -> dict[str, Any]:
    params: dict[str, Any] = {
        "job_name": job_name,
        "partition": resources.partition,
        "time": resources.time_minutes,
        "signal_delay_s": resources.signal_delay_s,
        # submitit requeues with `scontrol requeue`, which clusters with JobRequeue=0 refuse for a job without it.
        "additional_parameters": {"requeue": True},
        "setup": ["export MUJOCO_GL=${MUJOCO_GL:-egl}"],
    }
    if resources.account:
        params["account"] = resources.account
    if resources.qos:
        params["qos"] = resources.qos
    return params


def worker_parameters(resources: Resources, landscape: str) -> dict[str, Any]:
    """The SLURM parameters (submitit's ``SlurmExecutor.update_parameters`` names) of the worker array."""
    params = _slurm_common(resources, f"gcrl-hpo-worker-{landscape}")
    if resources.cpus_per_worker:
        params["cpus_per_task"] = resources.cpus_per_worker
    if resources.gpus_per_worker:
        params["gpus_per_node"] = resources.gpus_per_worker
    if resources.mem_gb:
        params["mem"] = _mem(resources.mem_gb)
    return params


def manager_parameters(resources: Resources, landscape: str, calibrates: bool = False) -> dict[str, Any]:
    """The SLURM parameters of the manager job: one CPU, no GPU; a worker's resources when it calibrates."""
    if calibrates:
        params = worker_parameters(resources, landscape)
        params["job_name"] = f"gcrl-hpo-manager-{landscape}"
        return params
    params = _slurm_common(resources, f"gcrl-hpo-manager-{landscape}")
    params["cpus_per_task"] = 1
    params["mem"] = "4GB"
    return params


def make_executor(kind: str, folder: str | Path, parameters: dict[str, Any], resources: Resources) -> Any:
    """A submitit executor for ``kind`` (``slurm`` or ``local``) with ``parameters`` (SLURM names) applied.

    The local executor takes what it understands of them: the time limit (``timeout_min``), the signal delay and
    the GPUs (``CUDA_VISIBLE_DEVICES=0..G-1`` for every job). A SLURM executor needs ``srun`` on this machine.
    """
    import submitit

    folder = Path(folder).expanduser().absolute()
    if kind == "slurm":
        try:
            executor = submitit.SlurmExecutor(folder=folder, max_num_timeout=resources.max_requeues)
        except RuntimeError as err:
            raise SubmitError(
                f"cannot submit to SLURM from this machine: {err}. Fix: run `gcrl-hpo submit` on a SLURM login node "
                "(sbatch and srun on PATH), or pass --executor local to run the jobs here"
            ) from None
        executor.update_parameters(**parameters)
        return executor
    if kind == "local":
        executor = submitit.LocalExecutor(folder=folder, max_num_timeout=resources.max_requeues)
        executor.update_parameters(
            timeout_min=parameters["time"],
            signal_delay_s=parameters["signal_delay_s"],
            gpus_per_node=parameters.get("gpus_per_node", 0),
        )
        return executor
    raise SubmitError(f"--executor {kind!r}: use one of {', '.join(EXECUTORS)}")


def sbatch_script(executor: Any, array_size: int | None = None) -> str:
    """The sbatch script submitit writes for ``executor`` (a ``SlurmExecutor``), submitting nothing.

    ``array_size``: the script of a job array of that many tasks, as ``SlurmExecutor`` writes for an array
    submission (``#SBATCH --array=0-<n-1>%<n>``, per-task log files).
    """
    from submitit.slurm.slurm import _make_sbatch_string

    parameters = dict(executor.parameters)
    if array_size is not None and array_size > 1:
        parameters["map_count"] = array_size
    return _make_sbatch_string(command=executor._submitit_command_str, folder=executor.folder, **parameters)


def _preview_command(folder: Path) -> str:
    return " ".join([shlex.quote(sys.executable), "-u -m submitit.core._submit", shlex.quote(str(folder))])


def preview_sbatch_script(folder: str | Path, parameters: dict[str, Any], array_size: int | None = None) -> str:
    """The sbatch script :func:`sbatch_script` gives, built without a SLURM executor (no ``srun`` needed here)."""
    from submitit.slurm.slurm import _make_sbatch_string

    folder = Path(folder).expanduser().absolute()
    parameters = dict(parameters)
    if array_size is not None and array_size > 1:
        parameters["map_count"] = array_size
    return _make_sbatch_string(command=_preview_command(folder), folder=folder, **parameters)
