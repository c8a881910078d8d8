"""``gcrl-hpo gc``: every kind of leak is found, nothing referenced is touched, and no write leaves a partial file."""

from __future__ import annotations

import errno
import io
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.storage.artifact_gc import find_orphans
from gcrl_hpo.storage.artifacts import (
    PARTIAL_PREFIX,
    AtomicFileSystemArtifactStore,
    download_bytes,
    open_artifact_store,
    put_bytes,
    upload_bytes,
)
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr, snapshot_artifact_id, write_trial_attrs
from gcrl_hpo.storage.trial_ids import storage_trial_id

pytestmark = pytest.mark.filterwarnings("ignore:Heartbeat of storage")


def leaky_landscape(url: str, store, name: str) -> dict[str, str]:
    """A stored landscape (raw-array artifacts on its trials) plus each kind of leak; returns their artifact ids."""
    build_synthetic_landscape(
        url, name, dataset="pointmaze-medium-navigate-v0", n_configs=4, n_phases=2, n_seeds=2, artifact_store=store,
        raw_batch=8,
    )  # fmt: skip
    rdb = open_storage(url)
    study = optuna.load_study(study_name=f"{name}/phase-2", storage=rdb)
    figure, _ = upload_bytes(study, store, b"a figure", "figure.png", rdb)  # a study's artifact: kept by its record
    # A worker's trial: two snapshots (the first superseded; its worker was killed before removing it) and a
    # checkpoint upload whose record failed. The trial was then failed as stale; a copy carries its snapshot on.
    trial = study.ask()
    superseded, latest = snapshot_artifact_id(name, 2, 0, 5), snapshot_artifact_id(name, 2, 0, 9)
    put_bytes(store, superseded, b"snapshot at step 5")
    digest = put_bytes(store, latest, b"snapshot at step 9")
    failed_record, _ = upload_bytes(trial, store, b"checkpoint", f"{name}-p2-c0-seed0.safetensors", rdb)
    record = {"artifact_id": latest, "sha256": digest, "step": 9, "trial_number": trial.number, "bytes": 18}
    write_trial_attrs(rdb, storage_trial_id(trial), snapshot=record)
    rdb.set_trial_state_values(storage_trial_id(trial), TrialState.FAIL)
    return {"figure": figure, "superseded": superseded, "latest": latest, "failed_record": failed_record}


@pytest.fixture
def leaky(tmp_path):
    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    folder = tmp_path / "artifacts"
    store = open_artifact_store(str(folder))
    ids = leaky_landscape(url, store, "leaky")
    other = leaky_landscape(url, store, "other")  # another landscape's leaks are not this one's
    store.write("0b1d2c3e-unrecorded", io.BytesIO(b"uploaded, but its record failed"))
    (folder / f"{PARTIAL_PREFIX}4f00-1234").write_bytes(b"half a checkp")
    return url, folder, ids, other


def test_each_kind_of_orphan_is_found_and_nothing_referenced_is(leaky):
    url, folder, ids, other = leaky
    found = {(o.kind, o.artifact_id) for o in find_orphans(open_storage(url), "leaky", str(folder), min_age=0)}
    assert found == {
        ("unreferenced", ids["superseded"]),
        ("unreferenced", ids["failed_record"]),
        ("unrecorded", "0b1d2c3e-unrecorded"),
        ("partial", f"{PARTIAL_PREFIX}4f00-1234"),
    }
    other_found = {o.artifact_id for o in find_orphans(open_storage(url), "other", str(folder), min_age=0)}
    assert {other["superseded"], other["failed_record"]} <= other_found
    assert not other_found & {ids["superseded"], ids["failed_record"]}
    # A fresh object is never a candidate: an upload is recorded a moment after it is written.
    assert find_orphans(open_storage(url), "leaky", str(folder)) == []


def test_gc_lists_by_default_and_deletes_only_the_orphans_with_delete(leaky):
    url, folder, ids, other = leaky
    before = {p.name for p in folder.iterdir()}

    def gc(*extra: str) -> subprocess.CompletedProcess:
        script = Path(sys.executable).with_name("gcrl-hpo")
        args = [str(script), "gc", "leaky", "--storage", url, "--artifacts", str(folder), "--min-age", "0", *extra]
        return subprocess.run(args, capture_output=True, text=True, env={**os.environ, "COLUMNS": "250"}, timeout=120)

    listed = gc()
    assert listed.returncode == 0, listed.stderr
    assert "4 objects" in listed.stdout and "dry run" in listed.stdout and "unrecorded" in listed.stdout
    assert {p.name for p in folder.iterdir()} == before
    deleted = gc("--delete")
    assert deleted.returncode == 0, deleted.stderr
    assert "removed 4 objects" in deleted.stdout
    after = {p.name for p in folder.iterdir()}
    gone = {ids["superseded"], ids["failed_record"], "0b1d2c3e-unrecorded", f"{PARTIAL_PREFIX}4f00-1234"}
    assert after == before - gone
    assert {ids["figure"], ids["latest"], other["superseded"]} <= after
    rdb = open_storage(url)
    for trial in optuna.load_study(study_name="leaky/phase-1", storage=rdb).get_trials(states=[TrialState.COMPLETE]):
        ref = trial.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT]
        download_bytes(open_artifact_store(str(folder)), ref["artifact_id"], ref["sha256"])  # still there, whole
    again = gc()
    assert again.returncode == 0 and "no unreferenced artifacts" in again.stdout


def test_unknown_landscape_is_a_clear_error(leaky):
    url, folder, _, _ = leaky
    script = Path(sys.executable).with_name("gcrl-hpo")
    result = subprocess.run(
        [str(script), "gc", "nope", "--storage", url, "--artifacts", str(folder)], capture_output=True, text=True
    )
    assert result.returncode == 2 and "no landscape named 'nope'" in result.stderr


class _FullDisk(io.RawIOBase):
    """A body that gives 4 KiB and then fails as a full disk would."""

    def __init__(self) -> None:
        self.sent = False

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        if self.sent:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.sent = True
        buffer[:4096] = b"x" * 4096
        return 4096


def test_an_interrupted_folder_write_leaves_neither_the_artifact_nor_a_partial_file(tmp_path):
    store = AtomicFileSystemArtifactStore(tmp_path)
    with pytest.raises(OSError, match="No space left"):
        store.write("abc", _FullDisk())
    assert list(tmp_path.iterdir()) == []
    store.write("abc", io.BytesIO(b"whole"))
    assert (tmp_path / "abc").read_bytes() == b"whole" and [p.name for p in tmp_path.iterdir()] == ["abc"]
