"""``gcrl-hpo submit`` on a real single-node SLURM without accounting (tests/slurm_cluster.py starts it), faults
injected as an operator meets them: a worker's time-limit signal (USR2: snapshot, release, requeue), a ``scancel`` of
a worker and of the manager mid-phase (a new manager submitted on its own), and ``--wait`` ending by itself, with
each configuration trained once; and ``--wait`` giving its verdict when every job is gone."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from factories import tiny_spec_dict
from optuna.trial import TrialState
from slurm_cluster import SlurmCluster

from gcrl_hpo.storage.rdb import StorageMissingError, open_storage
from gcrl_hpo.storage.schema import TrialAttr

# One cluster on the machine at a time: under pytest-xdist these tests all run in one worker (--dist loadgroup).
pytestmark = [pytest.mark.filterwarnings("ignore:Heartbeat of storage"), pytest.mark.xdist_group("slurm")]


@pytest.fixture(scope="module")
def slurm_cluster():
    cluster = SlurmCluster()
    cluster.start()
    try:
        yield cluster
    finally:
        cluster.stop()


def _toml(data: dict) -> str:
    lines, tables = [], []
    for key, value in data.items():
        (tables if isinstance(value, dict) else lines).append((key, value))
    text = "\n".join(f"{k} = {_value(v)}" for k, v in lines) + "\n"
    for name, table in tables:
        text += f"[{name}]\n" + "\n".join(f"{k} = {_value(v)}" for k, v in table.items()) + "\n"
    return text


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return str(value)


def _cli() -> str:
    return str(Path(sys.executable).with_name("gcrl-hpo"))


def _squeue() -> dict[str, str]:
    out = subprocess.run(["squeue", "-h", "-o", "%i %T %j"], capture_output=True, text=True, check=True)
    return {line.split()[0]: line.split()[1] for line in out.stdout.splitlines() if line.strip()}


def _wait_for(predicate, timeout: float, what: str, interval: float = 0.5):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}; queue: {_squeue()}")


def _trials(url: str, name: str, phase: int) -> list:
    try:
        study = optuna.load_study(study_name=f"{name}/phase-{phase}", storage=open_storage(url, create=False))
    except (KeyError, StorageMissingError):
        return []
    return study.get_trials(deepcopy=False)


def _job_pid(job_id: str) -> int | None:
    """The process (on this one node) that runs the submitit job ``job_id`` (``123`` or an array task ``123_4``)."""
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            if b"submitit.core._submit" not in argv or Path(argv[0].decode()).name == "srun":
                continue
            env = dict(v.split("=", 1) for v in (proc / "environ").read_text().split("\0") if "=" in v)
        except OSError:
            continue
        ids = {env.get("SLURM_JOB_ID"), f"{env.get('SLURM_ARRAY_JOB_ID')}_{env.get('SLURM_ARRAY_TASK_ID')}"}
        if job_id in ids:
            return int(proc.name)
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _submit(spec_file: Path, url: str, tmp_path: Path, *args: str, wait: bool = False) -> subprocess.Popen:
    command = [_cli(), "submit", str(spec_file), "--storage", url, "--artifacts", str(tmp_path / "artifacts")]
    command += ["--folder", str(tmp_path / "logs"), "--time", "30", "--cpus-per-worker", "1", "--signal-delay", "60"]
    command += ["--slurm-partition", "debug"]
    command += [*args, *(["--wait"] if wait else [])]
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "250"}
    return subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _job_ids(output: str) -> dict[str, list[str]]:
    ids: dict[str, list[str]] = {"manager": [], "workers": []}
    for line in output.splitlines():
        words = line.split()
        if line.strip().startswith("manager job"):
            ids["manager"].append(words[-1])
        elif line.strip().startswith("worker jobs"):
            ids["workers"] += [w.strip(",") for w in words[2:]]
        elif line.strip().startswith("worker array"):
            first, last = words[3].strip("("), words[5].rstrip(":")
            base = first.split("_")[0]
            ids["workers"] += [f"{base}_{i}" for i in range(int(first.split("_")[1]), int(last.split("_")[1]) + 1)]
    return ids


def _read_until(process: subprocess.Popen, marker: str, timeout: float) -> str:
    text, deadline = "", time.monotonic() + timeout
    while marker not in text and time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        text += line
    assert marker in text, text
    return text


def test_faults_on_a_real_slurm_leave_each_configuration_trained_once(
    slurm_cluster, tmp_path, dataset_dir, fresh_postgres_url
):
    url = fresh_postgres_url
    data = tiny_spec_dict(
        dataset_dir, "onslurm", size=4, steps=(3000, 3100), members=4, worker={"snapshot_seconds": 0.5}
    )
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(_toml(data))
    first = _submit(spec_file, url, tmp_path, "--workers", "2", wait=True)
    try:
        ids = _job_ids(_read_until(first, "follow it:", 180))
        (manager,), (worker_a, worker_b) = ids["manager"], ids["workers"]
        # Both workers hold a claim (two configurations of two seeds each: members = 4), so the signalled one has
        # trials to give back whichever of the two array tasks started first.
        running = lambda: [t for t in _trials(url, "onslurm", 1) if t.state == TrialState.RUNNING]  # noqa: E731
        _wait_for(lambda: len(running()) >= 4, 180, "a claim by each worker")
        time.sleep(1.0)
        pid = _wait_for(lambda: _job_pid(worker_a), 10, "the process of the first worker job")
        # The time-limit signal: the worker snapshots, gives its trials back and submitit requeues the job.
        signalled = time.time()
        subprocess.run(["scancel", "--signal=USR2", worker_a], check=True)
        _wait_for(lambda: not _alive(pid), 30, "the signalled worker to end", 0.02)
        ended = time.time()
        pid_b = _wait_for(lambda: _job_pid(worker_b), 30, "the process of the second worker job")
        cancelled = time.time()
        subprocess.run(["scancel", worker_b], check=True)  # an operator cancels a worker
        _wait_for(lambda: not _alive(pid_b), 30, "the cancelled worker to end", 0.02)
        ended_b = time.time()
        subprocess.run(["scancel", manager], check=True)  # and the manager, mid-phase
        _wait_for(lambda: manager not in _squeue() and worker_b not in _squeue(), 60, "the cancelled jobs to end")
        # SLURM holds a requeued job for 120 s (BeginTime); let it start at once, as an operator would.
        _wait_for(lambda: _squeue().get(worker_a) == "PENDING", 120, "the signalled worker to be requeued")
        subprocess.run(["scontrol", "update", f"JobId={worker_a}", "StartTime=now"], check=True)
        replacement = _submit(spec_file, url, tmp_path, "--manager-only")
        out, _ = replacement.communicate(timeout=180)
        assert replacement.returncode == 0, out
        output, _ = first.communicate(timeout=600)  # --wait returns by itself once the landscape is complete
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, output
    assert "landscape onslurm complete" in output
    for phase in (1, 2):
        trials = _trials(url, "onslurm", phase)
        complete = sorted(int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in trials if t.state == TrialState.COMPLETE)
        assert complete == [0, 1, 2, 3], f"phase {phase}: {complete}"
    released = [t for t in _trials(url, "onslurm", 1) if TrialAttr.RELEASED in t.user_attrs]
    assert released, "the signalled worker gave its trials back"
    by_usr2 = [t for t in released if "USR2" in t.user_attrs[TrialAttr.RELEASED]["reason"]]
    assert by_usr2, [t.user_attrs[TrialAttr.RELEASED] for t in released]
    for name, trials, start, end in (
        ("USR2", by_usr2, signalled, ended),
        (
            "scancel",
            [t for t in released if "SIGTERM" in t.user_attrs[TrialAttr.RELEASED]["reason"]],
            cancelled,
            ended_b,
        ),
    ):
        release = max((t.datetime_complete.timestamp() for t in trials), default=start)  # an idle worker: none
        print(f"{name}: {len(trials)} trials released {release - start:.2f} s after the signal, ", end="")
        print(f"the process ended {end - release:.2f} s later")
        assert end - release < 1.0, f"{name}: the job ended {end - release:.2f} s after the release"
    logs = "".join(p.read_text(errors="replace") for p in (tmp_path / "logs").glob("*.out"))
    assert "submitit requeues this job" in logs


def test_wait_ends_with_a_verdict_when_every_job_is_gone(slurm_cluster, tmp_path, dataset_dir, fresh_postgres_url):
    data = tiny_spec_dict(dataset_dir, "gone", size=4, steps=(100_000, 100_100), members=4)
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(_toml(data))
    waiting = _submit(spec_file, fresh_postgres_url, tmp_path, "--workers", "1", wait=True)
    try:
        ids = _job_ids(_read_until(waiting, "follow it:", 180))
        _wait_for(lambda: all(i in _squeue() for i in ids["manager"] + ids["workers"]), 60, "the jobs to be queued")
        subprocess.run(["scancel", *ids["manager"], *ids["workers"]], check=True)
        output, _ = waiting.communicate(timeout=120)
    finally:
        if waiting.poll() is None:
            waiting.kill()
    assert waiting.returncode == 2, output
    assert "ended before it was complete" in output and "accounting storage is disabled" not in output.lower()
