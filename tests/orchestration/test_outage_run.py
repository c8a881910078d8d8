"""A database restart under a running landscape: PostgreSQL stopped for a while and started again under
``run --workers 2`` (its manager, a worker polling between claims, a worker training). Everything carries on by
itself: the run ends with exit code 0, each configuration of each phase is COMPLETE exactly once, and the snapshots
taken during the outage waited on local disk while training went on."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState
from test_landscape_run import assert_each_config_once, tiny_spec

from gcrl_hpo.storage.rdb import StorageMissingError, open_storage
from gcrl_hpo.storage.schema import TrialAttr

OUTAGE_SECONDS = 20.0  # as long as the restart the cluster operator saw

RUN = """
import sys
from factories import tiny_spec
from gcrl_hpo.orchestration.runner import run_landscape
spec = tiny_spec(sys.argv[1], size=4, steps=(800, 1000), members=2, worker={"snapshot_seconds": 0.2})
run_landscape(spec, sys.argv[2], sys.argv[3], workers=2)
"""


def _a_batch_done_and_one_early_in_training(url: str, name: str) -> bool:
    """Phase 1 has a COMPLETE trial, and a RUNNING one snapshotted less than half-way: its worker trains on through
    the outage (so it snapshots during it), while the other is between claims."""
    try:
        study = optuna.load_study(study_name=f"{name}/phase-1", storage=open_storage(url, create=False))
    except (KeyError, StorageMissingError):  # not created yet
        return False
    trials = study.get_trials(deepcopy=False)
    early = [
        t
        for t in trials
        if t.state == TrialState.RUNNING and t.user_attrs.get(TrialAttr.SNAPSHOT, {"step": 1e9})["step"] < 400
    ]
    return any(t.state == TrialState.COMPLETE for t in trials) and bool(early)


def test_run_with_two_workers_carries_on_through_a_database_restart(restartable_postgres, dataset_dir, tmp_path):
    cluster, url = restartable_postgres
    tests = str(Path(__file__).parents[1])
    run = subprocess.Popen(
        [sys.executable, "-c", RUN, str(dataset_dir), url, str(tmp_path / "artifacts")],
        env={**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": tests},
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while (
            not _a_batch_done_and_one_early_in_training(url, "tiny")
            and run.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.05)
        assert run.poll() is None, f"the run ended before the outage:\n{run.stdout.read()}"
        cluster.stop()
        time.sleep(OUTAGE_SECONDS)
        cluster.start()
        output, _ = run.communicate(timeout=600)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, output
    assert "unreachable" in output and "is back after" in output, output
    assert "s3cret" not in output
    # Snapshots taken during the outage waited on local disk (training went on) and are gone once their trial is done.
    assert "until the storage is back" in output, output
    assert not list((tmp_path / "gcrl-hpo-data" / "pending-snapshots").glob("*"))
    spec = tiny_spec(dataset_dir, size=4, steps=(800, 1000), members=2)
    assert_each_config_once(open_storage(url), spec, allow_failed=True)
