"""``gcrl-hpo submit``: a manager job and a worker array through submitit, run here by submitit's LocalExecutor on a
real PostgreSQL; the refusals before anything is submitted; the sbatch scripts the SLURM executor would write; and
the time-limit path (submitit's USR2 → stop, release, requeue)."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from pathlib import Path

import optuna
import pytest
import submitit
from factories import tiny_spec as make_tiny_spec
from optuna.trial import TrialState
from typer.testing import CliRunner

from gcrl_hpo.cli.app import app
from gcrl_hpo.orchestration import slurm
from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.orchestration.slurm import submit_landscape
from gcrl_hpo.orchestration.slurm_jobs import WorkerJob
from gcrl_hpo.orchestration.slurm_resources import (
    Resources,
    make_executor,
    manager_parameters,
    preview_sbatch_script,
    sbatch_script,
    worker_parameters,
)
from gcrl_hpo.orchestration.submit_checks import SubmitError
from gcrl_hpo.storage.rdb import StorageMissingError, StorageUnreachableError, open_storage
from gcrl_hpo.storage.schema import TrialAttr
from gcrl_hpo.storage.schema.attributes import RELEASED_FROM_ATTR
from gcrl_hpo.storage.trial_queue import RELEASED_ATTR

NAME = "pointmaze-medium-navigate-v0"

SPEC_TOML = """
name = "{name}"
agent = "gcivl"
dataset = "{dataset}"
dataset_dir = "{data}"
seeds = 2
[design]
size = 4
[phases]
steps = [{steps}]
[evaluation]
episodes_per_task = 1
max_episode_steps = 30
[agent_config]
actor_hidden = [8, 8]
value_hidden = [8, 8]
batch_size = 16
[worker]
members_per_worker = 4
"""


def tiny_spec(dataset_dir: Path, name: str = "subtiny", steps=(10, 20)):
    return make_tiny_spec(dataset_dir, name, steps=steps)


def phase_trials(storage, spec, phase):
    return optuna.load_study(study_name=spec.study_name(phase), storage=storage).get_trials(deepcopy=False)


def assert_each_config_once(storage, spec):
    for phase in range(1, spec.num_phases + 1):
        trials = phase_trials(storage, spec, phase)
        complete = [int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in trials if t.state == TrialState.COMPLETE]
        assert sorted(complete) == list(range(spec.design.size)), f"phase {phase}: {sorted(complete)}"
        others = [(t.number, t.state) for t in trials if t.state != TrialState.COMPLETE]
        assert not others, f"phase {phase} holds unexpected trials {others}"


@pytest.fixture
def submissions(monkeypatch):
    """Every Submission made through slurm.submit_landscape during the test; their jobs are cancelled at the end."""
    made = []
    real = slurm.submit_landscape

    def recording(*args, **kwargs):
        submission = real(*args, **kwargs)
        made.append(submission)
        return submission

    monkeypatch.setattr(slurm, "submit_landscape", recording)
    yield made
    for submission in made:
        for job in submission.jobs:
            if not job.done():
                job.cancel()


@pytest.fixture
def no_submission(monkeypatch):
    """Fail the test if any executor is built (nothing may be submitted)."""

    def refuse(*args, **kwargs):
        raise AssertionError("an executor was built: something would have been submitted")

    monkeypatch.setattr(slurm, "make_executor", refuse)


def test_submit_local_runs_the_manager_and_two_workers_to_completion(
    tmp_path, dataset_dir, fresh_postgres_url, submissions
):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC_TOML.format(name="subtiny", dataset=NAME, data=dataset_dir, steps="10, 20"))
    artifacts, logs = tmp_path / "artifacts", tmp_path / "logs"
    args = ["submit", str(spec_file), "--executor", "local", "--workers", "2", "--storage", fresh_postgres_url]
    args += ["--artifacts", str(artifacts), "--folder", str(logs), "--cpus-per-worker", "1", "--time", "10", "--wait"]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output + repr(result.exception)
    (submission,) = submissions
    assert len(submission.workers) == 2 and submission.manager is not None
    for job_id in [submission.manager_id, *submission.worker_ids]:
        assert job_id in result.output
    assert str(logs) in result.output
    assert "gcrl-hpo status subtiny --storage" in result.output
    assert "landscape subtiny complete" in result.output
    storage = open_storage(fresh_postgres_url, create=False)
    assert_each_config_once(storage, tiny_spec(dataset_dir))
    assert submission.manager.result() is True  # the manager saw the landscape complete
    assert sum(job.result() for job in submission.workers) == 2 * 4  # every trial completed by one of the workers
    manager_log = Path(submission.manager.paths.stdout).read_text()
    assert "landscape complete" in manager_log


def test_the_manager_and_the_workers_can_be_submitted_on_their_own(
    tmp_path, dataset_dir, fresh_postgres_url, submissions
):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC_TOML.format(name="subparts", dataset=NAME, data=dataset_dir, steps="10, 20"))
    common = ["--executor", "local", "--storage", fresh_postgres_url, "--artifacts", str(tmp_path / "artifacts")]
    common += ["--folder", str(tmp_path / "logs"), "--cpus-per-worker", "1", "--time", "10"]

    def submit(*args: str):
        return CliRunner().invoke(app, ["submit", str(spec_file), *args, *common], env={"COLUMNS": "200"})

    both = submit("--manager-only", "--workers-only", "2")
    assert both.exit_code == 2 and "exactly one of --workers N" in both.output
    early = submit("--workers-only", "2")  # nothing to join yet
    assert early.exit_code == 2 and "--manager-only" in early.output and "not in the storage" in early.output
    assert submissions == []
    manager = submit("--manager-only")
    assert manager.exit_code == 0, manager.output + repr(manager.exception)
    assert submissions[0].manager is not None and submissions[0].workers == []
    assert "worker jobs" not in manager.output and "worker array" not in manager.output
    joined = submit("--workers-only", "2", "--wait")
    assert joined.exit_code == 0, joined.output + repr(joined.exception)
    assert submissions[1].manager is None and len(submissions[1].workers) == 2
    assert "landscape subparts complete" in joined.output
    assert submissions[0].manager.result() is True  # the manager submitted first saw the workers finish it
    assert_each_config_once(open_storage(fresh_postgres_url, create=False), tiny_spec(dataset_dir, name="subparts"))


def test_sqlite_and_missing_urls_are_refused_for_the_slurm_executor(tmp_path, dataset_dir, no_submission, monkeypatch):
    monkeypatch.delenv("GCRL_HPO_STORAGE", raising=False)
    monkeypatch.delenv("GCRL_HPO_ARTIFACTS", raising=False)
    spec = tiny_spec(dataset_dir)
    db = tmp_path / "storage" / "gcrl_hpo.db"
    resources = Resources(partition="gpu")
    with pytest.raises(SubmitError, match="SQLite file, which SLURM jobs cannot share") as err:
        submit_landscape(spec, 2, resources, f"sqlite:///{db}", str(tmp_path / "art"), executor="slurm")
    assert "--executor local" in str(err.value) and "postgresql://" in str(err.value)
    with pytest.raises(SubmitError, match="needs a storage every job can reach"):
        submit_landscape(spec, 2, resources, None, str(tmp_path / "art"), executor="slurm")
    with pytest.raises(SubmitError, match="needs an artifact store"):
        submit_landscape(spec, 2, resources, "postgresql://u@db.example/x", None, executor="slurm")
    with pytest.raises(SubmitError, match="--slurm-partition"):
        submit_landscape(spec, 2, Resources(), "postgresql://u@db.example/x", str(tmp_path / "art"))
    with pytest.raises(SubmitError, match="--gpus-per-worker"):
        submit_landscape(spec, 2, resources, "postgresql://u@db.example/x", str(tmp_path / "art"), execution=_cuda())
    # Through the CLI: one red line, exit code 2, nothing written.
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC_TOML.format(name="subtiny", dataset=NAME, data=dataset_dir, steps="10, 20"))
    result = CliRunner().invoke(
        app,
        ["submit", str(spec_file), "--workers", "2", "--slurm-partition", "gpu", "--storage", str(db)],
        env={"COLUMNS": "300"},
    )
    assert result.exit_code == 2 and "SQLite" in result.output
    assert not db.exists() and not (tmp_path / "art").exists() and not (tmp_path / "logs").exists()


def _cuda():
    from gcrl_hpo.landscape.execution import Execution

    return Execution(device="cuda")


def test_an_unreachable_postgresql_is_refused_before_anything_is_submitted(tmp_path, dataset_dir, no_submission):
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # nothing listens there once closed
    url = f"postgresql://gcrl:secret@127.0.0.1:{port}/landscapes"
    started = time.perf_counter()
    with pytest.raises(StorageUnreachableError) as err:
        spec = tiny_spec(dataset_dir)
        submit_landscape(spec, 2, Resources(), url, str(tmp_path / "art"), folder=tmp_path / "logs", executor="local")
    message = str(err.value)
    assert f"127.0.0.1:{port}" in message and "secret" not in message and "Fix:" in message
    assert time.perf_counter() - started < 15
    assert not (tmp_path / "logs").exists() and not (tmp_path / "art").exists()


def test_the_slurm_scripts_carry_partition_time_gpus_cpus_account_array_signal_and_requeue(tmp_path, monkeypatch):
    # SlurmExecutor refuses to exist without srun; the script text is what it would write, nothing is submitted.
    monkeypatch.setattr(submitit.SlurmExecutor, "affinity", classmethod(lambda cls: 2))
    resources = Resources(
        partition="gpu-long",
        time_minutes=90,
        gpus_per_worker=2,
        cpus_per_worker=8,
        mem_gb=32,
        account="rl-lab",
        qos="high",
        signal_delay_s=150,
        max_requeues=7,
    )
    folder = tmp_path / "logs"
    executor = make_executor("slurm", folder, worker_parameters(resources, "tiny"), resources)
    assert isinstance(executor, submitit.SlurmExecutor) and executor.max_num_timeout == 7
    params = executor.parameters
    assert params["partition"] == "gpu-long" and params["time"] == 90 and params["gpus_per_node"] == 2
    assert params["cpus_per_task"] == 8 and params["account"] == "rl-lab" and params["qos"] == "high"
    script = sbatch_script(executor, array_size=4)
    for line in (
        "#SBATCH --partition=gpu-long",
        "#SBATCH --time=90",
        "#SBATCH --gpus-per-node=2",
        "#SBATCH --cpus-per-task=8",
        "#SBATCH --mem=32GB",
        "#SBATCH --account=rl-lab",
        "#SBATCH --qos=high",
        "#SBATCH --array=0-3%4",
        "#SBATCH --signal=USR2@150",
        "#SBATCH --requeue",
        "#SBATCH --job-name=gcrl-hpo-worker-tiny",
    ):
        assert line in script.splitlines(), f"{line} not in\n{script}"
    assert "submitit.core._submit" in script and str(folder) in script
    # The dry run's script (built without srun) is the same text.
    assert preview_sbatch_script(folder, worker_parameters(resources, "tiny"), array_size=4) == script
    # The manager: same partition, account, time, signal and requeue; one CPU and no GPU.
    manager = sbatch_script(make_executor("slurm", folder, manager_parameters(resources, "tiny"), resources))
    lines = manager.splitlines()
    assert "#SBATCH --partition=gpu-long" in lines and "#SBATCH --cpus-per-task=1" in lines
    assert "#SBATCH --signal=USR2@150" in lines and "#SBATCH --requeue" in lines
    assert not any("gpus" in line or "--array" in line for line in lines)
    assert "gpus_per_node" in manager_parameters(resources, "tiny", calibrates=True)


def test_dry_run_checks_everything_prints_the_scripts_and_submits_nothing(
    tmp_path, dataset_dir, fresh_postgres_url, no_submission
):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC_TOML.format(name="subdry", dataset=NAME, data=dataset_dir, steps="10, 20"))
    args = ["submit", str(spec_file), "--workers", "3", "--slurm-partition", "cpu", "--storage", fresh_postgres_url]
    args += ["--artifacts", str(tmp_path / "art"), "--folder", str(tmp_path / "logs"), "--dry-run", "--time", "30"]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    assert "nothing submitted" in result.output and "#SBATCH --array=0-2%3" in result.output
    assert "#SBATCH --partition=cpu" in result.output and "#SBATCH --time=30" in result.output
    # A dry run on an empty database creates nothing there, not even Optuna's tables.
    with pytest.raises(StorageMissingError, match="holds no Optuna storage"):
        open_storage(fresh_postgres_url, create=False)


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _wait_for(predicate, timeout: float, what: str, step: float = 0.3):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def test_the_time_limit_signal_releases_the_claimed_trials_and_requeues_the_worker(
    tmp_path, dataset_dir, fresh_postgres_url
):
    spec = tiny_spec(dataset_dir, name="sublimit", steps=(3000, 3010))  # long enough to be signalled mid-training
    storage = open_storage(fresh_postgres_url)
    advance(storage, spec)
    resources = Resources(time_minutes=10, max_requeues=3)
    executor = make_executor("local", tmp_path / "logs", worker_parameters(resources, spec.name), resources)
    job = executor.submit(
        WorkerJob(spec.name, fresh_postgres_url, str(tmp_path / "art"), threads=1, on_event=slurm_job_log())
    )
    try:
        running = _wait_for(
            lambda: [t for t in phase_trials(storage, spec, 1) if t.state == TrialState.RUNNING], 90, "a claim"
        )
        (task,) = _children(job._process.pid)
        time.sleep(0.5)
        os.kill(task, signal.SIGUSR2)  # what SLURM sends signal_delay_s before the time limit
        claimed = {t.number for t in running}

        def released():
            trials = {t.number: t for t in phase_trials(storage, spec, 1)}
            return all(trials[n].state == TrialState.FAIL and RELEASED_ATTR in trials[n].user_attrs for n in claimed)

        _wait_for(released, 30, "the claimed trials to be released")

        def copies():  # each released trial is set FAIL, then its WAITING copy is enqueued
            found = [t for t in phase_trials(storage, spec, 1) if t.system_attrs.get(RELEASED_FROM_ATTR) in claimed]
            return found if len(found) == len(claimed) else None

        # The worker snapshots at the step boundary where it stops; the copies resume there.
        made = _wait_for(copies, 30, "a copy of each released trial")
        assert all((t.user_attrs.get(TrialAttr.SNAPSHOT) or {}).get("step", 0) > 0 for t in made), made
        # submitit requeued it (the local controller restarts the task) from the checkpoint's fresh copy.
        restarted = _wait_for(lambda: [p for p in _children(job._process.pid) if p != task], 30, "the requeued task")
        assert restarted
        requeued = submitit.helpers.DelayedSubmission.load(job.paths.submitted_pickle)
        assert isinstance(requeued.function, WorkerJob) and requeued.function.stop_reason is None
        assert requeued.function.landscape == spec.name and requeued._timeout_countdown == 2
        # The requeued worker claims again (the released trials are FAIL: whatever runs now is its claim).
        _wait_for(
            lambda: [t for t in phase_trials(storage, spec, 1) if t.state == TrialState.RUNNING], 60, "a new claim"
        )
        log = Path(job.paths.stdout).read_text() + Path(job.paths.stderr).read_text()
        assert "Requeued job" in log and "submitit requeues this job" in log, log[-3000:]
    finally:
        job.cancel()
        _wait_for(lambda: job.done(), 120, "the job to end")


def test_sigterm_ends_the_manager_job_at_once(tmp_path, dataset_dir, fresh_postgres_url):
    from gcrl_hpo.orchestration.slurm_jobs import ManagerJob

    spec = tiny_spec(dataset_dir, name="submanager")  # no worker: the manager waits on phase 1 until stopped
    storage = open_storage(fresh_postgres_url)
    resources = Resources(time_minutes=10)
    executor = make_executor("local", tmp_path / "logs", manager_parameters(resources, spec.name), resources)
    job = executor.submit(
        ManagerJob(
            spec.to_dict(), fresh_postgres_url, str(tmp_path / "art"), poll_seconds=0.2, on_event=slurm_job_log()
        )
    )
    try:

        def enqueued() -> bool:
            try:
                return len(phase_trials(storage, spec, 1)) == spec.design.size
            except KeyError:  # the manager has not created the phase yet
                return False

        _wait_for(enqueued, 90, "the manager to enqueue")
        (task,) = _children(job._process.pid)
        signalled = time.monotonic()
        os.kill(task, signal.SIGTERM)  # scancel
        _wait_for(lambda: task not in _children(job._process.pid), 30, "the manager to exit")
        ended = time.monotonic() - signalled
    finally:
        job.cancel()
        _wait_for(lambda: job.done(), 120, "the job to end")
    log = Path(job.paths.stdout).read_text() + Path(job.paths.stderr).read_text()
    assert ended < 5.0, f"the manager took {ended:.1f} s to exit after SIGTERM"
    assert "manager stopped (SIGTERM)" in log, log[-3000:]
    assert len(phase_trials(storage, spec, 1)) == spec.design.size  # nothing enqueued twice by the restart


def slurm_job_log():
    from gcrl_hpo.cli.submit import job_log

    return job_log


def test_checkpoint_while_training_releases_the_trials_and_returns_the_requeue_submission(
    tmp_path, dataset_dir, fresh_postgres_url
):
    from gcrl_hpo.orchestration.stopping import STOP

    spec = tiny_spec(dataset_dir, name="subckpt", steps=(3000, 3010))
    storage = open_storage(fresh_postgres_url)
    advance(storage, spec)
    job = WorkerJob(spec.name, fresh_postgres_url, str(tmp_path / "art"), threads=1)
    outcome = {}
    thread = threading.Thread(target=lambda: outcome.update(done=job()), daemon=True)
    thread.start()
    try:
        running = _wait_for(
            lambda: [t for t in phase_trials(storage, spec, 1) if t.state == TrialState.RUNNING], 60, "a claim"
        )
        submission = job.checkpoint()
        thread.join(timeout=30)
        assert not thread.is_alive(), "the worker did not stop"
        assert outcome == {"done": 0}
        trials = {t.number: t for t in phase_trials(storage, spec, 1)}
        assert all(trials[t.number].state == TrialState.FAIL for t in running)
        assert all(RELEASED_ATTR in trials[t.number].user_attrs for t in running)
        assert isinstance(submission.function, WorkerJob) and submission.function.stop_reason is None
        assert submission.function == dataclasses.replace(job, stop_reason=None)
    finally:
        STOP.request("test over")
        thread.join(timeout=30)
        STOP.clear()
