"""Deleting a landscape removes its studies and artifacts and nothing of another landscape's."""

from __future__ import annotations

import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.storage.artifact_gc import list_stored_objects
from gcrl_hpo.storage.artifacts import open_artifact_store, put_bytes
from gcrl_hpo.storage.deletion import LandscapeBusyError, delete_landscape, plan_deletion
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr, snapshot_artifact_id, study_name
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.storage.urls import StorageError


@pytest.fixture()
def two_landscapes(tmp_path):
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    uri = str(tmp_path / "artifacts")
    store = open_artifact_store(uri)
    for name in ("gone", "kept"):
        build_synthetic_landscape(storage, name, n_configs=4, n_phases=2, n_seeds=2, artifact_store=store)
    # A snapshot of "gone" (no Optuna record: found by its id), and one of "kept".
    put_bytes(store, snapshot_artifact_id("gone", 1, 0, 10), b"snapshot of gone")
    put_bytes(store, snapshot_artifact_id("kept", 1, 0, 10), b"snapshot of kept")
    # "kept" references one artifact of "gone" (as a study continuing from another's checkpoint would).
    gone_trial = optuna.load_study(study_name=study_name("gone", 1), storage=storage).trials[0]
    shared = gone_trial.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT]["artifact_id"]
    kept_study = optuna.load_study(study_name=study_name("kept", 1), storage=storage)
    kept_study.set_user_attr("borrowed", {"artifact_id": shared})
    return storage, store, uri, shared


def _ids(storage, name):
    """Every artifact id the studies of ``name`` reference in their trial attributes."""
    out = set()
    for phase in (1, 2):
        for trial in optuna.load_study(study_name=study_name(name, phase), storage=storage).trials:
            ref = trial.user_attrs.get(TrialAttr.DIAGNOSTICS_ARTIFACT)
            if ref:
                out.add(ref["artifact_id"])
    return out


def test_deleting_a_landscape_leaves_the_other_whole(two_landscapes):
    storage, store, uri, shared = two_landscapes
    gone, kept = _ids(storage, "gone"), _ids(storage, "kept")
    assert gone and kept and shared in gone
    plan = plan_deletion(storage, "gone", uri)
    assert plan.studies == ["gone/phase-1", "gone/phase-2"] and plan.trials == 8 and plan.running == 0
    assert plan.kept == [shared]  # referenced by "kept": it stays
    snapshots = [a for a in plan.artifacts if a.startswith("snapshot_")]
    assert len(snapshots) == 1 and snapshots[0].startswith("snapshot_gone_phase-1_config-0_step-10_")
    assert set(plan.artifacts) == (gone - {shared}) | set(snapshots)
    freed = delete_landscape(storage, store, plan)
    assert freed == plan.bytes > 0
    names = {s.study_name for s in storage.get_all_studies()}
    assert names == {"kept/phase-1", "kept/phase-2"}
    left = {item.artifact_id for item in list_stored_objects(uri)}
    assert kept <= left and shared in left
    assert not (gone - {shared}) & left
    assert [a for a in left if a.startswith("snapshot_")] == [a for a in left if a.startswith("snapshot_kept_")]
    with pytest.raises(StorageError, match="no landscape 'gone'.*it holds: kept"):
        plan_deletion(storage, "gone", uri)


def test_a_landscape_with_running_trials_is_refused_unless_forced(two_landscapes):
    storage, store, uri, _ = two_landscapes
    study = optuna.load_study(study_name=study_name("gone", 2), storage=storage)
    study.enqueue_trial({"learning_rate": 1e-4, "awr_temperature": 1.0})
    (waiting,) = study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
    storage.set_trial_state_values(storage_trial_id(waiting), TrialState.RUNNING)  # a worker's claim
    before = {item.artifact_id for item in list_stored_objects(uri)}
    plan = plan_deletion(storage, "gone", uri)
    assert plan.running == 1
    with pytest.raises(LandscapeBusyError, match="1 RUNNING trial.*--force"):
        delete_landscape(storage, store, plan)
    assert {s.study_name for s in storage.get_all_studies()} >= {"gone/phase-1", "gone/phase-2"}  # nothing removed
    assert {item.artifact_id for item in list_stored_objects(uri)} == before
    delete_landscape(storage, store, plan, force=True)
    assert {s.study_name for s in storage.get_all_studies()} == {"kept/phase-1", "kept/phase-2"}
