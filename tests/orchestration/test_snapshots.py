"""Mid-phase snapshots and stop signals: a stopped worker releases its trials at once, and the next worker resumes
them from their snapshots with the result of an uninterrupted run."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
import torch
from factories import tiny_spec as make_tiny_spec
from optuna.trial import TrialState

from gcrl_hpo.landscape.execution import Execution
from gcrl_hpo.orchestration.events import SnapshotRefused, SnapshotWritten, TrialResumed
from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.orchestration.stopping import STOP, StopRequest, WorkerStopped, stop_on_signals
from gcrl_hpo.orchestration.worker import WorkerContext, work_once
from gcrl_hpo.storage.artifacts import download_bytes, open_artifact_store
from gcrl_hpo.storage.raw_arrays import read_diagnostics_npz
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.training.checkpoint import read_member_checkpoint
from gcrl_hpo.training.curves import read_curves_json

NAME = "pointmaze-medium-navigate-v0"


def tiny_spec(dataset_dir, name="snap", size=4, steps=20, seeds=2, members=4, snapshot_seconds=1e-4):
    return make_tiny_spec(
        dataset_dir,
        name,
        size=size,
        steps=(steps,),
        seeds=seeds,
        members=members,
        max_episode_steps=20,
        diagnostics={"batches": 2, "batch_size": 16, "negatives": 7},
        worker={"snapshot_seconds": snapshot_seconds},
    )


def open_landscape(tmp_path, spec):
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    store = open_artifact_store(str(tmp_path / "artifacts"))
    advance(storage, spec)
    return storage, store


def trials_of(storage, spec):
    return optuna.load_study(study_name=spec.study_name(1), storage=storage).get_trials(deepcopy=False)


def complete_by_config(storage, spec):
    return {t.user_attrs[TrialAttr.CONFIG_INDEX]: t for t in trials_of(storage, spec) if t.state == TrialState.COMPLETE}


def stop_after(stop: StopRequest, step: int, events: list):
    def on_event(event):
        events.append(event)
        if isinstance(event, SnapshotWritten) and event.step >= step:
            stop.request("test stop")

    return on_event


def assert_same_result(a, b, store_a, store_b):
    """Two COMPLETE trials of one configuration: identical results, checkpoints and diagnostic arrays."""
    for key in (TrialAttr.SUCCESS, TrialAttr.R_DIST, TrialAttr.STEPS, TrialAttr.DIVERGED_AT):
        assert a.user_attrs[key] == b.user_attrs[key], key
    da, db = a.user_attrs[TrialAttr.DIAGNOSTICS], b.user_attrs[TrialAttr.DIAGNOSTICS]
    assert da.keys() == db.keys() and "train_ess" in da
    for name in da:
        for x, y in zip(da[name], db[name], strict=True):
            assert x == y or (x is None and y is None) or (math.isnan(x) and math.isnan(y)), name
    for ref_a, ref_b in zip(a.user_attrs[TrialAttr.CHECKPOINTS], b.user_attrs[TrialAttr.CHECKPOINTS], strict=True):
        ca = read_member_checkpoint(download_bytes(store_a, ref_a["artifact_id"], ref_a["sha256"]))
        cb = read_member_checkpoint(download_bytes(store_b, ref_b["artifact_id"], ref_b["sha256"]))
        assert ca.tensors.keys() == cb.tensors.keys()
        for name in ca.tensors:
            assert torch.equal(ca.tensors[name], cb.tensors[name]), name
        assert ca.metadata["sampler_state"] == cb.metadata["sampler_state"]
    ra, rb = (t.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT] for t in (a, b))
    arrays_a = read_diagnostics_npz(download_bytes(store_a, ra["artifact_id"], ra["sha256"]))
    arrays_b = read_diagnostics_npz(download_bytes(store_b, rb["artifact_id"], rb["sha256"]))
    assert arrays_a.keys() == arrays_b.keys()
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
    # The learning curves too: a resumed trial's curve holds the points before its snapshot and after, as one run's.
    ra, rb = (t.user_attrs[TrialAttr.CURVES_ARTIFACT] for t in (a, b))
    curves_a = read_curves_json(download_bytes(store_a, ra["artifact_id"], ra["sha256"]))
    curves_b = read_curves_json(download_bytes(store_b, rb["artifact_id"], rb["sha256"]))
    assert curves_a == curves_b and curves_a["curves"][0]["steps"]
    assert a.intermediate_values == b.intermediate_values and a.intermediate_values


def test_a_stopped_trial_resumes_from_its_snapshot_with_the_uninterrupted_result(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir)
    storage, store = open_landscape(tmp_path / "a", spec)
    stop, events = StopRequest(), []
    first = WorkerContext(storage, store, stop=stop)
    with pytest.raises(WorkerStopped) as stopped:
        work_once(first, spec.name, stop_after(stop, 8, events))
    first.close()
    # The stop is noticed at the next step boundary, where a last snapshot is written before the release.
    assert stopped.value.released == [0, 1]
    snapshots = [e for e in events if isinstance(e, SnapshotWritten)]
    assert [e.step for e in snapshots] == list(range(1, 10)) and all(e.trials == [0, 1] for e in snapshots)
    by_number = {t.number: t for t in trials_of(storage, spec)}
    for number, copy in ((0, 4), (1, 5)):
        assert by_number[number].state == TrialState.FAIL and TrialAttr.RELEASED in by_number[number].user_attrs
        record = by_number[copy].user_attrs[TrialAttr.SNAPSHOT]
        assert by_number[copy].state == TrialState.WAITING
        assert record == by_number[number].user_attrs[TrialAttr.SNAPSHOT]
        assert record["step"] == 9 and record["trial_number"] == number
    # Every earlier snapshot was replaced: the store holds the two latest only.
    assert len(os.listdir(tmp_path / "a" / "artifacts")) == 2

    # A worker with room for every trial claims the two fresh ones and the two released copies: it trains them as two
    # batches (step 0 and step 9), each with the composition of the uninterrupted run's claims.
    resumer_events: list = []
    second = WorkerContext(storage, store, execution=Execution(members_per_worker=8))
    assert work_once(second, spec.name, resumer_events.append) == 4
    second.close()
    resumed = [e for e in resumer_events if isinstance(e, TrialResumed)]
    assert [(e.trial, e.trial_number, e.step) for e in resumed] == [(4, 0, 9), (5, 1, 9)]
    done = complete_by_config(storage, spec)
    assert done[0].number == 4 and done[0].user_attrs[TrialAttr.RESUMED_FROM]["step"] == 9
    assert done[1].user_attrs[TrialAttr.RESUMED_FROM] == {
        "trial_number": 1,
        "step": 9,
        "artifact_id": by_number[5].user_attrs[TrialAttr.SNAPSHOT]["artifact_id"],
    }
    # train_seconds adds up across the resume: the released run's (its snapshot records them), then the resumed run's.
    before = by_number[5].user_attrs[TrialAttr.SNAPSHOT]["train_seconds"]
    assert before > 0
    assert (
        done[1].user_attrs[TrialAttr.TRAIN_SECONDS]
        == [pytest.approx(done[1].user_attrs[TrialAttr.TRAIN_SECONDS][0])] * 2
    )
    assert done[1].user_attrs[TrialAttr.TRAIN_SECONDS][0] > before
    assert done[1].user_attrs[TrialAttr.SNAPSHOT]["train_seconds"] > before
    # It snapshotted on its own after resuming (its record is the last one it wrote, at the phase's end step).
    assert done[1].user_attrs[TrialAttr.SNAPSHOT]["trial_number"] == 5
    assert done[1].user_attrs[TrialAttr.SNAPSHOT]["step"] == spec.phases.steps[-1]
    assert TrialAttr.RESUMED_FROM not in done[2].user_attrs

    # The same landscape trained without any interruption (and without snapshots) on a separate storage.
    plain = tiny_spec(dataset_dir, snapshot_seconds=0)
    storage_b, store_b = open_landscape(tmp_path / "b", plain)
    uninterrupted = WorkerContext(storage_b, store_b)
    while work_once(uninterrupted, plain.name):
        pass
    uninterrupted.close()
    reference = complete_by_config(storage_b, plain)
    for index in range(spec.design.size):
        assert_same_result(done[index], reference[index], store, store_b)

    # Completed trials leave no snapshot behind: only checkpoints (2 per trial), diagnostics and curves remain.
    kept = set(os.listdir(tmp_path / "a" / "artifacts"))
    recorded = {ref["artifact_id"] for t in done.values() for ref in t.user_attrs[TrialAttr.CHECKPOINTS]}
    recorded |= {t.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT]["artifact_id"] for t in done.values()}
    recorded |= {t.user_attrs[TrialAttr.CURVES_ARTIFACT]["artifact_id"] for t in done.values()}
    assert kept == recorded


def test_a_worker_stopped_while_evaluating_keeps_its_finished_training(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir, snapshot_seconds=3600)  # no snapshot while training: only the stop's
    storage, store = open_landscape(tmp_path / "a", spec)
    stop = StopRequest()
    first = WorkerContext(storage, store, stop=stop)
    evaluator = first.evaluator(spec)

    def stopped_while_evaluating(*args, **kwargs):  # a signal arriving once training is over
        stop.request("SIGTERM during evaluation")
        stop.check()

    evaluator.evaluate = stopped_while_evaluating
    with pytest.raises(WorkerStopped) as stopped:
        work_once(first, spec.name)
    first.close()
    assert stopped.value.released == [0, 1]
    copies = [
        t for t in trials_of(storage, spec) if t.state == TrialState.WAITING and TrialAttr.SNAPSHOT in t.user_attrs
    ]
    assert sorted(t.user_attrs[TrialAttr.SNAPSHOT]["step"] for t in copies) == [20, 20]
    events: list = []
    second = WorkerContext(storage, store, execution=Execution(members_per_worker=8))
    while work_once(second, spec.name, events.append):
        pass
    second.close()
    assert sorted(e.step for e in events if isinstance(e, TrialResumed)) == [20, 20]  # it only evaluated them
    plain = tiny_spec(dataset_dir, snapshot_seconds=0)
    storage_b, store_b = open_landscape(tmp_path / "b", plain)
    uninterrupted = WorkerContext(storage_b, store_b)
    while work_once(uninterrupted, plain.name):
        pass
    uninterrupted.close()
    done, reference = complete_by_config(storage, spec), complete_by_config(storage_b, plain)
    for index in range(spec.design.size):
        assert_same_result(done[index], reference[index], store, store_b)


def test_sighup_stops_a_worker_and_a_tampered_or_foreign_snapshot_is_refused(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir, size=2, seeds=1, steps=6, members=2)
    storage, store = open_landscape(tmp_path, spec)
    stop = StopRequest()
    ctx = WorkerContext(storage, store, stop=stop)
    signalled = []

    def hang_up(event):
        if isinstance(event, SnapshotWritten) and event.step == 2:
            signalled.append(time.time())
            os.kill(os.getpid(), signal.SIGHUP)  # the real handler: noticed at the next step boundary

    with stop_on_signals(stop=stop), pytest.raises(WorkerStopped) as stopped:
        work_once(ctx, spec.name, hang_up)
    assert stopped.value.reason == "SIGHUP" and stopped.value.exit_code == 129 and stopped.value.released == [0, 1]
    by_number = {t.number: t for t in trials_of(storage, spec)}
    latency = max(by_number[n].datetime_complete.timestamp() for n in (0, 1)) - signalled[0]
    print(f"SIGHUP: trials [0, 1] released {latency:.2f} s after the signal")
    assert latency < 5.0
    assert [by_number[n].user_attrs[TrialAttr.SNAPSHOT]["step"] for n in (2, 3)] == [3, 3]
    record_0, record_1 = (by_number[n].user_attrs[TrialAttr.SNAPSHOT] for n in (2, 3))
    path = tmp_path / "artifacts" / record_0["artifact_id"]
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    # Config 0's copy now points at config 1's (intact) snapshot, config 1's at config 0's tampered one.
    storage.set_trial_user_attr(storage_trial_id(by_number[2]), TrialAttr.SNAPSHOT, record_1)
    storage.set_trial_user_attr(storage_trial_id(by_number[3]), TrialAttr.SNAPSHOT, record_0)
    events: list = []
    stop.clear()
    assert work_once(ctx, spec.name, events.append) == 2
    ctx.close()
    refused = {e.trial: e.reason for e in events if isinstance(e, SnapshotRefused)}
    assert "config_index=1" in refused[2] and "0 was expected" in refused[2]
    assert "sha256" in refused[3]
    assert not [e for e in events if isinstance(e, TrialResumed)]
    done = complete_by_config(storage, spec)
    assert {t.number for t in done.values()} == {2, 3}
    assert all(
        t.user_attrs[TrialAttr.STEPS] == [6] and TrialAttr.RESUMED_FROM not in t.user_attrs for t in done.values()
    )


def test_stop_on_signals_turns_sighup_into_a_stop_and_restores_the_handlers():
    stop = StopRequest()
    before = signal.getsignal(signal.SIGHUP)
    with stop_on_signals(stop=stop):
        with stop.deferred():  # inside training: only recorded, seen at the next step boundary
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)
            assert stop.requested and stop.reason == "SIGHUP"
        with pytest.raises(WorkerStopped) as stopped:
            stop.check()
        assert stopped.value.exit_code == 129
        stop.clear()
        with pytest.raises(WorkerStopped) as stopped:  # outside: raised at once, e.g. out of a sleep
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        assert stopped.value.reason == "SIGTERM" and stopped.value.exit_code == 143
        os.kill(os.getpid(), signal.SIGTERM)  # already on the way out: a second signal changes nothing
        time.sleep(0.01)
        stop.clear()
        # A request from another thread (a launcher that sees the time limit coming) interrupts the main thread too.
        timer = threading.Timer(0.05, stop.request, args=("time limit",))
        started = time.monotonic()
        timer.start()
        with pytest.raises(WorkerStopped, match="time limit"):
            time.sleep(5)
        timer.join()
        assert time.monotonic() - started < 2.5  # the blocking call was woken, not waited out
    assert signal.getsignal(signal.SIGHUP) is before
    assert not STOP.requested


def _write_spec_toml(path: Path, dataset_dir, name: str, steps: int, members: int, snapshot_seconds: float) -> Path:
    path.write_text(
        f"""name = "{name}"
agent = "gcivl"
dataset = "{NAME}"
dataset_dir = "{dataset_dir}"
seeds = 2

[design]
size = 4

[phases]
steps = [{steps}]

[evaluation]
episodes_per_task = 1
max_episode_steps = 20

[agent_config]
actor_hidden = [8, 8]
value_hidden = [8, 8]
batch_size = 16

[diagnostics]
batches = 2
batch_size = 16
negatives = 7

[worker]
members_per_worker = {members}
snapshot_seconds = {snapshot_seconds}
""",
        encoding="utf-8",
    )
    return path


def _cli() -> str:
    return str(Path(sys.executable).with_name("gcrl-hpo"))


@pytest.mark.parametrize(("signum", "exit_code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_signal_releases_the_trials_the_worker_exits_within_1_s_and_the_next_worker_resumes_them(
    tmp_path, dataset_dir, signum, exit_code
):
    spec = tiny_spec(dataset_dir, name="cli", steps=100_000, snapshot_seconds=0.05)
    storage, store = open_landscape(tmp_path, spec)
    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    worker = subprocess.Popen(
        [_cli(), "worker", spec.name, "--storage", url, "--artifacts", str(tmp_path / "artifacts")],
        env={**os.environ, "MUJOCO_GL": "egl"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 120
        running = []
        while time.time() < deadline:
            running = [t for t in trials_of(storage, spec) if t.state == TrialState.RUNNING]
            if running and all(TrialAttr.SNAPSHOT in t.user_attrs for t in running):
                break
            time.sleep(0.05)
        assert running, "the worker never wrote a snapshot"
        signalled = time.time()
        worker.send_signal(signum)
        _, err = worker.communicate(timeout=60)
        ended = time.time()
    finally:
        if worker.poll() is None:
            worker.kill()
    assert worker.returncode == exit_code, err.decode()[-2000:]
    claimed = sorted(t.number for t in running)
    assert f"released trials {', '.join(map(str, claimed))}" in err.decode(), err.decode()[-2000:]
    trials = {t.number: t for t in trials_of(storage, spec)}
    latency = max(trials[n].datetime_complete.timestamp() for n in claimed) - signalled
    assert all(trials[n].state == TrialState.FAIL and TrialAttr.RELEASED in trials[n].user_attrs for n in claimed)
    assert latency < 5.0, f"released {latency:.2f} s after the signal"
    after_release = ended - (signalled + latency)
    print(
        f"{signum.name}: the process ended {ended - signalled:.2f} s after the signal, "
        f"{after_release:.2f} s after the release"
    )
    assert after_release < 1.0, f"the process ended {after_release:.2f} s after the release"
    copies = {
        t.number: t.user_attrs[TrialAttr.SNAPSHOT]
        for t in trials.values()
        if t.state == TrialState.WAITING and TrialAttr.SNAPSHOT in t.user_attrs
    }
    print(f"{signum.name}: trials {claimed} released {latency:.2f} s after the signal; snapshots {copies}")
    snapshot_steps = {n: record["step"] for n, record in copies.items()}
    assert len(snapshot_steps) == len(claimed) and min(snapshot_steps.values()) >= 1
    # The next worker resumes the released trials from their snapshots' step (and is stopped at its first snapshot:
    # the phase is long).
    stop, events = StopRequest(), []
    ctx = WorkerContext(storage, store, stop=stop, execution=Execution(members_per_worker=8))
    with pytest.raises(WorkerStopped):
        work_once(ctx, spec.name, stop_after(stop, 0, events))
    ctx.close()
    assert {e.trial: e.step for e in events if isinstance(e, TrialResumed)} == snapshot_steps
    trials = {t.number: t for t in trials_of(storage, spec)}
    assert all(trials[n].user_attrs[TrialAttr.RESUMED_FROM]["step"] == step for n, step in snapshot_steps.items())


def test_a_worker_whose_sqlite_file_is_deleted_stops_with_a_clear_error_and_keeps_its_snapshot(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir, name="gone", steps=100_000, snapshot_seconds=0.05)
    storage, _ = open_landscape(tmp_path, spec)
    database = tmp_path / "gcrl_hpo.db"
    worker = subprocess.Popen(
        [_cli(), "worker", spec.name, "--storage", f"sqlite:///{database}", "--artifacts", str(tmp_path / "artifacts")],
        cwd=tmp_path,
        env={**os.environ, "MUJOCO_GL": "egl"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 120
        running = []
        while time.time() < deadline and not running:
            running = [t for t in trials_of(storage, spec) if TrialAttr.SNAPSHOT in t.user_attrs]
            time.sleep(0.05)
        assert running, "the worker never wrote a snapshot"
        storage.engine.dispose()
        for leftover in tmp_path.glob("gcrl_hpo.db*"):
            leftover.unlink()
        deleted = time.time()
        _, err = worker.communicate(timeout=60)
        stopped_after = time.time() - deleted
    finally:
        if worker.poll() is None:
            worker.kill()
    message = err.decode()
    assert worker.returncode == 2, message[-3000:]
    assert "error:" in message and "failed while trial" in message and "unable to open database file" in message
    assert "Traceback" not in message
    assert stopped_after < 10.0, f"the worker went on for {stopped_after:.1f} s"
    kept = list((tmp_path / "gcrl-hpo-data" / "pending-snapshots").glob("snapshot_gone_*"))
    assert kept and f"kept at gcrl-hpo-data/pending-snapshots/{kept[0].name}" in message
    assert not database.exists()


def _children(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and b"spawn_main" in cmdline:
            found.append(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (ProcessLookupError, FileNotFoundError):
        return False
    return state not in ("Z", "X")


def test_run_with_workers_killed_by_sigkill_leaves_no_worker_alive(tmp_path, dataset_dir):
    spec_path = _write_spec_toml(tmp_path / "spec.toml", dataset_dir, "killed", 100_000, 2, 0.05)
    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    parent = subprocess.Popen(
        [_cli(), "run", str(spec_path), "--storage", url, "--artifacts", str(tmp_path / "artifacts"), "--workers", "2"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    children: list[int] = []
    try:
        deadline = time.time() + 150
        running, study = [], None
        while time.time() < deadline and len(running) < 2:
            time.sleep(0.2)
            assert parent.poll() is None, parent.stderr.read().decode()[-2000:]
            if len(children) < 2:
                children = _children(parent.pid)
            if study is None:
                try:
                    study = optuna.load_study(study_name="killed/phase-1", storage=open_storage(url, create=False))
                except Exception:  # noqa: BLE001 - not created yet
                    continue
            running = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.RUNNING]
        assert len(running) == 2 and len(children) == 2, (running, children)
        killed_at = time.time()
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        killed = time.perf_counter()
        while any(_alive(pid) for pid in children):
            assert time.perf_counter() - killed < 5, f"worker processes {children} outlived their parent"
            time.sleep(0.05)
        print(f"both workers gone {time.perf_counter() - killed:.2f} s after the parent's SIGKILL")
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in children:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    # They went the clean way (SIGTERM from PR_SET_PDEATHSIG): their trials were released, not left to go stale.
    storage = open_storage(url, create=False)
    study = optuna.load_study(study_name="killed/phase-1", storage=storage)
    trials = {t.number: t for t in study.get_trials(deepcopy=False)}
    assert all(trials[t.number].state == TrialState.FAIL for t in running)
    assert all(TrialAttr.RELEASED in trials[t.number].user_attrs for t in running)
    latency = max(trials[t.number].datetime_complete.timestamp() for t in running) - killed_at
    print(f"their trials released {latency:.2f} s after the parent's SIGKILL")


def test_retry_and_release_copies_carry_the_snapshot_but_not_the_results(tmp_path):
    from gcrl_hpo.storage.heartbeats import RetryStaleTrial
    from gcrl_hpo.storage.schema import enqueue_config, param_distributions, write_trial_attrs
    from gcrl_hpo.storage.trial_queue import claim_waiting_trials, release_trials

    storage = open_storage(f"sqlite:///{tmp_path / 's.db'}")
    study = optuna.create_study(storage=storage, study_name="copies/phase-1")
    space = {"learning_rate": {"low": 1e-4, "high": 1e-2, "log": True}, "awr_temperature": {"low": 0, "high": 10}}
    for index in range(2):
        enqueue_config(study, index, {"learning_rate": 1e-3, "awr_temperature": 1.0}, param_distributions(space), [0])
    first, second = claim_waiting_trials(storage, study._study_id, 2)
    record = {"artifact_id": "a", "sha256": "b" * 64, "step": 7, "trial_number": 0, "bytes": 10}
    for trial_id in (first, second):
        write_trial_attrs(storage, trial_id, snapshot=record, resumed_from={"trial_number": 9, "step": 3}, worker="w")
    RetryStaleTrial()(study, storage.get_trial(first))  # what fail_stale does with a dead worker's trial
    release_trials(storage, study._study_id, [second])
    copies = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.WAITING]
    assert len(copies) == 2
    for copy in copies:
        assert copy.user_attrs[TrialAttr.SNAPSHOT] == record
        assert TrialAttr.RESUMED_FROM not in copy.user_attrs and TrialAttr.WORKER not in copy.user_attrs
    with pytest.raises(ValueError, match="snapshot"):
        write_trial_attrs(storage, storage_trial_id(copies[0]), snapshot={"artifact_id": "a", "step": -1})


def test_run_stops_on_request_and_releases_its_trials(tmp_path, dataset_dir):
    from gcrl_hpo.orchestration.runner import run_landscape

    spec = tiny_spec(dataset_dir, name="run-stop", steps=100_000, snapshot_seconds=0.01)
    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"

    def on_event(event):
        if isinstance(event, SnapshotWritten):
            STOP.request("test stop")

    try:
        with pytest.raises(WorkerStopped) as stopped:
            run_landscape(spec, url, str(tmp_path / "artifacts"), workers=1, on_event=on_event)
    finally:
        STOP.clear()
    assert stopped.value.released == [0, 1]
    trials = {t.number: t for t in trials_of(open_storage(url, create=False), spec)}
    assert all(TrialAttr.RELEASED in trials[n].user_attrs for n in (0, 1))
    assert all(trials[n].user_attrs[TrialAttr.SNAPSHOT]["step"] >= 1 for n in (4, 5))
