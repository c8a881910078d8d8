"""The artifact store: checkpoint bytes in and out, verified by sha256; clear errors for missing or tampered files."""

from __future__ import annotations

import io
import os
import sys

import optuna
import pytest
from optuna.artifacts import Boto3ArtifactStore, FileSystemArtifactStore, get_all_artifact_meta

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.artifacts import (
    ArtifactError,
    PrefixedArtifactStore,
    download_bytes,
    open_artifact_store,
    sha256_hex,
    upload_bytes,
)
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.trial_queue import claim_waiting_trials

optuna.logging.set_verbosity(optuna.logging.WARNING)

PAYLOAD = os.urandom(4096) + b"\x00safetensors-like bytes\xff"


@pytest.fixture
def running_trial(storage_url):
    """(storage, study, FrozenTrial of a claimed RUNNING trial)."""
    storage = open_storage(storage_url)
    study = optuna.create_study(storage=storage, study_name="land/phase-1", direction="maximize")
    study.enqueue_trial({"learning_rate": 1e-4, "awr_temperature": 1.0}, user_attrs={"config_index": 0})
    (trial_id,) = claim_waiting_trials(storage, storage.get_study_id_from_name("land/phase-1"), 1)
    return storage, study, storage.get_trial(trial_id)


def test_round_trip_on_trial_and_study(running_trial, tmp_path):
    storage, study, trial = running_trial
    store = open_artifact_store(str(tmp_path / "new" / "artifacts"))
    assert isinstance(store, FileSystemArtifactStore) and (tmp_path / "new" / "artifacts").is_dir()

    artifact_id, digest = upload_bytes(trial, store, PAYLOAD, "land_phase-1_config-0_seed-0.safetensors", storage)
    assert digest == sha256_hex(PAYLOAD)
    assert download_bytes(store, artifact_id, digest) == PAYLOAD
    (meta,) = get_all_artifact_meta(trial, storage=storage)
    assert meta.artifact_id == artifact_id and meta.filename == "land_phase-1_config-0_seed-0.safetensors"

    figure_id, figure_digest = upload_bytes(study, store, b"<svg/>", "report.svg")
    assert download_bytes(store, figure_id, figure_digest) == b"<svg/>"
    assert [m.artifact_id for m in get_all_artifact_meta(study)] == [figure_id]
    assert sorted(os.listdir(tmp_path / "new" / "artifacts")) == sorted([artifact_id, figure_id])  # no temp files


def test_tampered_artifact_is_refused(running_trial, tmp_path):
    storage, _, trial = running_trial
    store = open_artifact_store(str(tmp_path))
    artifact_id, digest = upload_bytes(trial, store, PAYLOAD, "ckpt.safetensors", storage)
    path = tmp_path / artifact_id
    data = bytearray(path.read_bytes())
    data[100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match="failed its sha256 check") as info:
        download_bytes(store, artifact_id, digest)
    assert artifact_id in str(info.value) and isinstance(info.value, GcrlHpoError)


def test_missing_artifact_is_reported(tmp_path):
    store = open_artifact_store(str(tmp_path))
    with pytest.raises(ArtifactError, match="is not in the artifact store") as info:
        download_bytes(store, "0b9e9a1c-0000-4000-8000-000000000000", sha256_hex(b""))
    assert "0b9e9a1c-0000-4000-8000-000000000000" in str(info.value) and str(tmp_path) in str(info.value)


def test_unusable_artifact_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ArtifactError, match="cannot create the artifact folder"):
        open_artifact_store(str(blocker / "artifacts"))


def test_s3_store(monkeypatch):
    monkeypatch.setenv("AWS_DEFAULT_REGION", "us-east-1")
    try:
        import boto3  # noqa: F401
    except ImportError:
        pass
    else:
        assert isinstance(open_artifact_store("s3://bucket"), Boto3ArtifactStore)
        prefixed = open_artifact_store("s3://bucket/landscapes/a")
        assert isinstance(prefixed, PrefixedArtifactStore) and prefixed.prefix == "landscapes/a"
        assert isinstance(prefixed.store, Boto3ArtifactStore)
    monkeypatch.setitem(sys.modules, "boto3", None)  # as if boto3 were not installed
    with pytest.raises(ArtifactError, match=r"needs boto3.*gcrl-hpo\[s3\]"):
        open_artifact_store("s3://bucket")


def test_prefixed_store_keeps_keys_under_the_prefix(tmp_path):
    (tmp_path / "pre").mkdir()
    store = PrefixedArtifactStore(FileSystemArtifactStore(tmp_path), "/pre/")
    store.write("abc", io.BytesIO(b"data"))
    assert (tmp_path / "pre" / "abc").read_bytes() == b"data"
    assert download_bytes(store, "abc", sha256_hex(b"data")) == b"data"
    store.remove("abc")
    with pytest.raises(ArtifactError, match="not in the artifact store"):
        download_bytes(store, "abc", sha256_hex(b"data"))
