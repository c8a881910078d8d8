"""A real single-node SLURM for the tests: munge, slurmctld and slurmd (Debian's ``slurm-wlm`` and ``munge``) with a
minimal ``slurm.conf`` in a temporary folder, on free loopback ports, without accounting (as many small clusters run).

Import it as ``from slurm_cluster import SlurmCluster`` (``tests/`` is on the import path). Where the daemons are
missing or cannot start, the tests that need them are skipped with the reason, except on CI (``CI=true``), where
they fail.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

SLURM_INSTALL_HINT = "apt-get update && apt-get install -y slurm-wlm munge"
_MUNGE_SOCKET = Path("/run/munge/munge.socket.2")


def _unavailable(reason: str) -> None:
    message = f"the SLURM tests need a local SLURM: {reason}. Install it with: {SLURM_INSTALL_HINT}"
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(message, pytrace=False)
    pytest.skip(message)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _memory_mb() -> int:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemTotal:"):
            return int(line.split()[1]) // 1024
    return 1024


def _ensure_munge() -> None:
    """Start the system's munged (its key from the package) unless it answers already."""
    if subprocess.run(["munge", "-n"], capture_output=True).returncode == 0:
        return
    _MUNGE_SOCKET.parent.mkdir(parents=True, exist_ok=True)
    shutil.chown(_MUNGE_SOCKET.parent, "munge", "munge")
    subprocess.run(["runuser", "-u", "munge", "--", "munged"], capture_output=True, timeout=30)
    deadline = time.monotonic() + 20
    while subprocess.run(["munge", "-n"], capture_output=True).returncode != 0:
        if time.monotonic() > deadline:
            _unavailable("munged did not start (is /etc/munge/munge.key there?)")
        time.sleep(0.2)


class SlurmCluster:
    """slurmctld and slurmd of one node ``localhost`` (all its CPUs, partition ``debug``), as root, in ``root``.

    ``env`` is what a command needs to reach it (``SLURM_CONF``); :meth:`start` sets it in this process too, since
    submitit calls sbatch, squeue and scontrol from here."""

    def __init__(self) -> None:
        for binary in ("slurmctld", "slurmd", "sbatch", "squeue", "scontrol", "munged", "munge"):
            if shutil.which(binary) is None:
                _unavailable(f"{binary} was not found on PATH")
        if os.geteuid() != 0:
            _unavailable("the test cluster runs its daemons as root (SlurmUser=root)")
        self.root = Path(tempfile.mkdtemp(prefix="gcrl-hpo-slurm-"))
        self.conf = self.root / "slurm.conf"
        self.processes: list[subprocess.Popen] = []
        cpus = os.cpu_count() or 1
        for folder in ("state", "spool"):
            (self.root / folder).mkdir()
        r = self.root
        self.conf.write_text(
            "\n".join(
                [
                    "ClusterName=gcrltest",
                    "SlurmctldHost=localhost(127.0.0.1)",
                    "SlurmUser=root",
                    "SlurmdUser=root",
                    f"SlurmctldPort={_free_port()}",
                    f"SlurmdPort={_free_port()}",
                    "AuthType=auth/munge",
                    f"StateSaveLocation={r}/state",
                    f"SlurmdSpoolDir={r}/spool",
                    f"SlurmctldPidFile={r}/slurmctld.pid",
                    f"SlurmdPidFile={r}/slurmd.pid",
                    f"SlurmctldLogFile={r}/slurmctld.log",
                    f"SlurmdLogFile={r}/slurmd.log",
                    "ProctrackType=proctrack/linuxproc",
                    "TaskPlugin=task/none",
                    "ReturnToService=2",
                    "SchedulerType=sched/backfill",
                    "SelectType=select/cons_tres",
                    "SelectTypeParameters=CR_Core",
                    "AccountingStorageType=accounting_storage/none",
                    "JobAcctGatherType=jobacct_gather/none",
                    "JobCompType=jobcomp/none",
                    "MpiDefault=none",
                    "KillWait=5",
                    "MinJobAge=5",
                    f"NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={max(256, _memory_mb() // 2)} "
                    "State=UNKNOWN",
                    "PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP OverSubscribe=FORCE:8",
                    "",
                ]
            )
        )
        self.env = {"SLURM_CONF": str(self.conf)}

    def start(self) -> None:
        _ensure_munge()
        os.environ.update(self.env)
        env = {**os.environ, **self.env}
        for command in (["slurmctld", "-D", "-i"], ["slurmd", "-D", "-N", "localhost"]):
            log = open(self.root / f"{command[0]}.out", "wb")  # noqa: SIM115 - kept open for the daemon's life
            self.processes.append(subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 60
        while True:
            out = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True, env=env)
            if out.returncode == 0 and out.stdout.strip() in ("idle", "mixed", "allocated"):
                return
            if time.monotonic() > deadline or any(p.poll() is not None for p in self.processes):
                logs = "\n".join(
                    (self.root / name).read_text(errors="replace")[-2000:]
                    for name in ("slurmctld.out", "slurmd.out", "slurmctld.log", "slurmd.log")
                    if (self.root / name).exists()
                )
                self.stop()
                _unavailable(f"slurmctld/slurmd did not come up: {out.stdout.strip()} {out.stderr.strip()}\n{logs}")
            time.sleep(0.3)

    def stop(self) -> None:
        subprocess.run(["scancel", "--full", "-u", "root"], capture_output=True, env={**os.environ, **self.env})
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
        self.processes = []
        os.environ.pop("SLURM_CONF", None)
        shutil.rmtree(self.root, ignore_errors=True)
