"""The ``s3://bucket/prefix`` artifact store against a real S3-compatible HTTP server (moto's, on a loopback port).

boto3 reaches the server only through its ordinary configuration (``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_DEFAULT_REGION``), exactly as a user's MinIO / Ceph / R2 endpoint would be reached.
"""

from __future__ import annotations

import json
import socket
import time
import urllib.error
import urllib.request
import uuid
from pathlib import Path

import optuna
import pytest
import torch
from factories import tiny_spec as make_tiny_spec
from optuna.artifacts import get_all_artifact_meta
from optuna.trial import TrialState

from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.orchestration.events import SnapshotWritten, TrialResumed
from gcrl_hpo.storage.artifacts import (
    ArtifactError,
    PrefixedArtifactStore,
    download_bytes,
    open_artifact_store,
    sha256_hex,
    upload_bytes,
)
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr
from gcrl_hpo.storage.trial_queue import claim_waiting_trials
from gcrl_hpo.training.checkpoint import CheckpointError, member_checkpoint_bytes, read_member_checkpoint
from gcrl_hpo.training.train import Member, MemberTrainer

boto3 = pytest.importorskip("boto3")
moto_server = pytest.importorskip("moto.server")

optuna.logging.set_verbosity(optuna.logging.WARNING)

BUCKET = "gcrl-hpo-test"
NAME = "pointmaze-medium-navigate-v0"
PAYLOAD = bytes(range(256)) * 64 + b"\x00checkpoint-like bytes\xff"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_until_it_answers(endpoint: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback: never through a proxy
    while True:
        try:
            with opener.open(f"{endpoint}/moto-api/", timeout=2):
                return
        except urllib.error.HTTPError:
            return  # any HTTP answer means the server is up
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


@pytest.fixture(scope="module")
def s3_server():
    """moto's S3 server on a free loopback port, boto3 pointed at it by its environment; yields a boto3 client.

    The environment (and boto3's cached default session, which caches credentials) is restored at the end.
    """
    port = _free_port()
    endpoint = f"http://127.0.0.1:{port}"
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    try:
        _wait_until_it_answers(endpoint)
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("AWS_ENDPOINT_URL", endpoint)
            mp.setenv("AWS_ACCESS_KEY_ID", "testing")
            mp.setenv("AWS_SECRET_ACCESS_KEY", "testing")
            mp.setenv("AWS_DEFAULT_REGION", "us-east-1")
            for name in ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL_S3", "GCRL_HPO_ARTIFACTS"):
                mp.delenv(name, raising=False)
            mp.setenv("NO_PROXY", "127.0.0.1,localhost")
            mp.setenv("no_proxy", "127.0.0.1,localhost")
            mp.setattr(boto3, "DEFAULT_SESSION", None)
            client = boto3.client("s3")
            assert client.meta.endpoint_url == endpoint
            client.create_bucket(Bucket=BUCKET)
            yield client
    finally:
        server.stop()


@pytest.fixture
def prefix() -> str:
    """A prefix of its own for each test (the bucket is shared by the module)."""
    return f"tests/{uuid.uuid4().hex[:8]}"


def keys(client, prefix: str = "") -> set[str]:
    pages = client.get_paginator("list_objects_v2").paginate(Bucket=BUCKET, Prefix=prefix)
    return {obj["Key"] for page in pages for obj in page.get("Contents", [])}


def put(client, key: str, data: bytes) -> None:
    client.put_object(Bucket=BUCKET, Key=key, Body=data)


@pytest.fixture
def running_trial(tmp_path):
    """(storage, study, RUNNING trial) on a fresh SQLite file."""
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    study = optuna.create_study(storage=storage, study_name="land/phase-1", direction="maximize")
    study.enqueue_trial({"learning_rate": 1e-4, "awr_temperature": 1.0}, user_attrs={"config_index": 0})
    (trial_id,) = claim_waiting_trials(storage, study._study_id, 1)
    return storage, study, storage.get_trial(trial_id)


def test_round_trip_on_trial_and_study_lies_under_the_prefix(s3_server, prefix, running_trial):
    storage, study, trial = running_trial
    store = open_artifact_store(f"s3://{BUCKET}/{prefix}")
    assert isinstance(store, PrefixedArtifactStore) and store.prefix == prefix

    artifact_id, digest = upload_bytes(trial, store, PAYLOAD, "land_phase-1_config-0_seed-0.safetensors", storage)
    assert digest == sha256_hex(PAYLOAD)
    figure_id, figure_digest = upload_bytes(study, store, b"\x89PNG not really", "landscape_land.png")
    assert keys(s3_server) >= {f"{prefix}/{artifact_id}", f"{prefix}/{figure_id}"}
    assert keys(s3_server, prefix) == {f"{prefix}/{artifact_id}", f"{prefix}/{figure_id}"}  # nothing else
    assert artifact_id not in keys(s3_server, artifact_id)  # not at the bucket's top level

    stored = s3_server.get_object(Bucket=BUCKET, Key=f"{prefix}/{artifact_id}")["Body"].read()
    assert stored == PAYLOAD and sha256_hex(stored) == digest
    assert download_bytes(store, artifact_id, digest) == PAYLOAD
    assert download_bytes(store, figure_id, figure_digest) == b"\x89PNG not really"
    (meta,) = get_all_artifact_meta(trial, storage=storage)
    assert meta.artifact_id == artifact_id and meta.filename == "land_phase-1_config-0_seed-0.safetensors"
    assert [m.artifact_id for m in get_all_artifact_meta(study)] == [figure_id]


def test_bucket_without_prefix(s3_server, running_trial):
    storage, _, trial = running_trial
    store = open_artifact_store(f"s3://{BUCKET}")
    artifact_id, digest = upload_bytes(trial, store, PAYLOAD, "ckpt.safetensors", storage)
    assert artifact_id in keys(s3_server, artifact_id)
    assert download_bytes(store, artifact_id, digest) == PAYLOAD
    store.remove(artifact_id)
    assert artifact_id not in keys(s3_server, artifact_id)


def test_replaced_object_fails_the_sha256_check(s3_server, prefix, running_trial):
    storage, _, trial = running_trial
    store = open_artifact_store(f"s3://{BUCKET}/{prefix}")
    artifact_id, digest = upload_bytes(trial, store, PAYLOAD, "ckpt.safetensors", storage)
    put(s3_server, f"{prefix}/{artifact_id}", PAYLOAD[:-1] + b"\x00")
    with pytest.raises(ArtifactError, match="sha256") as info:
        download_bytes(store, artifact_id, digest)
    assert artifact_id in str(info.value) and f"s3://{BUCKET}/{prefix}" in str(info.value)


def test_missing_object_is_reported_as_not_in_the_store(s3_server, prefix):
    store = open_artifact_store(f"s3://{BUCKET}/{prefix}")
    missing = "0b9e9a1c-0000-4000-8000-000000000000"
    with pytest.raises(ArtifactError, match="is not in the artifact store") as info:
        download_bytes(store, missing, sha256_hex(b""))
    message = str(info.value)
    assert missing in message and f"s3://{BUCKET}/{prefix}" in message
    assert s3_server.meta.endpoint_url in message  # which server was asked


def test_missing_bucket_is_named_on_download_and_upload(s3_server, running_trial):
    storage, _, trial = running_trial
    store = open_artifact_store("s3://no-such-bucket-here/p")
    with pytest.raises(ArtifactError, match="bucket does not exist") as info:
        download_bytes(store, "0b9e9a1c-0000-4000-8000-000000000000", sha256_hex(b""))
    assert f"s3://no-such-bucket-here/p at {s3_server.meta.endpoint_url}" in str(info.value)
    with pytest.raises(ArtifactError, match="ckpt.safetensors cannot be written") as info:
        upload_bytes(trial, store, PAYLOAD, "ckpt.safetensors", storage)
    assert "s3://no-such-bucket-here/p" in str(info.value) and "NoSuchBucket" in str(info.value)
    assert get_all_artifact_meta(trial, storage=storage) == []  # nothing recorded for what was not stored


def test_remove_works_through_the_prefix(s3_server, prefix, running_trial):
    storage, _, trial = running_trial
    store = open_artifact_store(f"s3://{BUCKET}/{prefix}")
    kept, kept_digest = upload_bytes(trial, store, b"kept", "a.npz", storage)
    gone, gone_digest = upload_bytes(trial, store, b"gone", "b.npz", storage)
    store.remove(gone)
    assert keys(s3_server, prefix) == {f"{prefix}/{kept}"}
    with pytest.raises(ArtifactError, match="is not in the artifact store"):
        download_bytes(store, gone, gone_digest)
    assert download_bytes(store, kept, kept_digest) == b"kept"


def test_member_checkpoint_through_s3(s3_server, prefix, running_trial, goal_dataset_factory):
    storage, _, trial = running_trial
    dataset = goal_dataset_factory()
    config = GCIVL.default_config().replace(actor_hidden=(8, 8), value_hidden=(8, 8), batch_size=16)
    agent = make_agent("gcivl", config, dataset.obs_dim, dataset.action_dim)
    trainer = MemberTrainer(agent, dataset, [Member(0, 3, 1e-3, 3.0)])
    trainer.train(3)
    blob = member_checkpoint_bytes(trainer, 0, extra={"phase": 1})
    store = open_artifact_store(f"s3://{BUCKET}/{prefix}")
    artifact_id, digest = upload_bytes(trial, store, blob, "land_phase-1_config-0_seed-3.safetensors", storage)

    checkpoint = read_member_checkpoint(download_bytes(store, artifact_id, digest), agent="gcivl")
    assert checkpoint.step == 3 and checkpoint.member == trainer.members[0]
    assert checkpoint.metadata["extra"] == {"phase": 1}
    assert torch.equal(checkpoint.tensors["params"], trainer.state.params[0])
    assert torch.equal(checkpoint.tensors["adam/exp_avg_sq"], trainer.state.adam.exp_avg_sq[0])

    tampered = bytearray(blob)
    tampered[-5] ^= 0xFF  # a bit of the last tensor
    put(s3_server, f"{prefix}/{artifact_id}", bytes(tampered))
    with pytest.raises(ArtifactError, match="sha256"):
        download_bytes(store, artifact_id, digest)
    with pytest.raises(CheckpointError, match="sha256"):  # the checkpoint's own digest refuses it as well
        read_member_checkpoint(s3_server.get_object(Bucket=BUCKET, Key=f"{prefix}/{artifact_id}")["Body"].read())


# ---------------------------------------------------------------------------------------------------------------------
# A small real landscape with every artifact in the bucket, then ``gcrl-hpo report --artifacts s3://…``.


def tiny_spec(dataset_dir: Path, name: str):
    return make_tiny_spec(dataset_dir, name)


def test_landscape_and_report_with_every_artifact_in_the_bucket(s3_server, dataset_dir, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from gcrl_hpo.cli.app import app
    from gcrl_hpo.orchestration.runner import run_landscape

    monkeypatch.chdir(tmp_path)  # a local default artifact folder would appear here
    monkeypatch.delenv("GCRL_HPO_STORAGE", raising=False)
    monkeypatch.setenv("COLUMNS", "200")
    spec = tiny_spec(dataset_dir, "s3tiny")
    storage_url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    uri = f"s3://{BUCKET}/landscape"
    run_landscape(spec, storage_url=storage_url, artifact_uri=uri)

    storage = open_storage(storage_url)
    in_bucket = keys(s3_server, "landscape/")
    store = open_artifact_store(uri)
    expected = set()
    for phase in (1, 2):
        trials = optuna.load_study(study_name=spec.study_name(phase), storage=storage).get_trials()
        assert sorted(t.user_attrs[TrialAttr.CONFIG_INDEX] for t in trials) == [0, 1, 2, 3]
        assert all(t.state == TrialState.COMPLETE for t in trials)
        for trial in trials:
            records = trial.user_attrs[TrialAttr.CHECKPOINTS]
            assert sorted(r["seed"] for r in records) == [0, 1]
            refs = [
                *records,
                trial.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT],
                trial.user_attrs[TrialAttr.CURVES_ARTIFACT],
            ]
            for ref in refs:
                assert f"landscape/{ref['artifact_id']}" in in_bucket
                assert sha256_hex(download_bytes(store, ref["artifact_id"], ref["sha256"])) == ref["sha256"]
            expected |= {f"landscape/{ref['artifact_id']}" for ref in refs}
            assert {m.artifact_id for m in get_all_artifact_meta(trial, storage=storage)} == {
                ref["artifact_id"] for ref in refs
            }
    assert in_bucket == expected
    assert not (tmp_path / "storage").exists(), "nothing may be written to a local artifact folder"

    out = tmp_path / "report"
    args = ["report", spec.name, "--storage", storage_url, "--artifacts", uri, "--out", str(out)]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "report written to" in result.output
    assert (out / "index.md").is_file() and (out / "analysis.json").is_file()
    assert (out / "tables" / "01_final_landscape.csv").is_file()
    assert (out / "figures" / f"landscape_{spec.name}.png").is_file()
    index = (out / "index.md").read_text()
    assert "no artifact store given" not in index  # the raw arrays were read, from the bucket
    analysis = json.loads((out / "analysis.json").read_text())
    assert not [n for n in analysis.get("notes", []) if "raw arrays" in n], analysis.get("notes")
    assert (out / "tables" / "04_advantage_rank.csv").read_text().count("\n") > 1  # a table of the raw arrays

    figures = set()
    for phase in (1, 2):
        study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
        pngs = [m for m in get_all_artifact_meta(study, storage=storage) if m.filename.endswith(".png")]
        assert f"landscape_{spec.name}.png" in {m.filename for m in pngs}
        figures |= {f"landscape/{m.artifact_id}" for m in pngs}
    assert figures and figures <= keys(s3_server, "landscape/") - expected
    assert not (tmp_path / "storage").exists()


def test_snapshots_live_in_the_bucket_and_a_stopped_trial_resumes_from_there(s3_server, dataset_dir, tmp_path):
    from gcrl_hpo.landscape.spec import spec_from_dict
    from gcrl_hpo.orchestration.manager import advance
    from gcrl_hpo.orchestration.stopping import StopRequest, WorkerStopped
    from gcrl_hpo.orchestration.worker import WorkerContext, work_once
    from gcrl_hpo.storage.schema import TrialAttr

    data = tiny_spec(dataset_dir, "s3snap").to_dict()
    data["phases"] = {"steps": [12]}
    data["design"] = {"size": 2}
    data["worker"] = {"members_per_worker": 4, "snapshot_seconds": 1e-4}  # a snapshot at every step
    spec = spec_from_dict(data)
    prefix = f"tests/{uuid.uuid4().hex[:8]}"
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    store = open_artifact_store(f"s3://{BUCKET}/{prefix}")
    advance(storage, spec)
    stop, events = StopRequest(), []

    def on_event(event):
        events.append(event)
        if isinstance(event, SnapshotWritten) and event.step >= 5:
            stop.request("test stop")

    with pytest.raises(WorkerStopped) as stopped:
        work_once(WorkerContext(storage, store, stop=stop), spec.name, on_event)
    assert stopped.value.released == [0, 1]
    trials = optuna.load_study(study_name=spec.study_name(1), storage=storage).get_trials()
    copies = [t for t in trials if t.state == optuna.trial.TrialState.WAITING]
    records = [t.user_attrs[TrialAttr.SNAPSHOT] for t in copies]
    # Only each trial's latest snapshot is in the bucket, under the prefix.
    assert keys(s3_server, prefix) == {f"{prefix}/{r['artifact_id']}" for r in records}
    step = records[0]["step"]
    assert step >= 5 and all(r["step"] == step for r in records)

    resumer: list = []
    assert work_once(WorkerContext(storage, store), spec.name, resumer.append) == 2
    assert sorted(e.step for e in resumer if isinstance(e, TrialResumed)) == [step, step]
    done = [t for t in optuna.load_study(study_name=spec.study_name(1), storage=storage).get_trials()]
    complete = [t for t in done if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2 and all(t.user_attrs[TrialAttr.RESUMED_FROM]["step"] == step for t in complete)
    # The completed trials' snapshots are gone from the bucket: checkpoints, diagnostics and curves remain.
    kept = {ref["artifact_id"] for t in complete for ref in t.user_attrs[TrialAttr.CHECKPOINTS]}
    kept |= {t.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT]["artifact_id"] for t in complete}
    kept |= {t.user_attrs[TrialAttr.CURVES_ARTIFACT]["artifact_id"] for t in complete}
    assert keys(s3_server, prefix) == {f"{prefix}/{artifact_id}" for artifact_id in kept}


def test_gc_finds_and_removes_the_orphans_in_a_bucket_and_keeps_what_is_referenced(s3_server, prefix, tmp_path):
    import io

    from test_artifact_gc import leaky_landscape

    from gcrl_hpo.storage.artifact_gc import find_orphans, remove_orphans

    url, uri = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}", f"s3://{BUCKET}/{prefix}"
    store = open_artifact_store(uri)
    ids = leaky_landscape(url, store, "leaky")
    store.write("0b1d2c3e-unrecorded", io.BytesIO(b"uploaded, but its record failed"))
    put(s3_server, f"{prefix}-elsewhere/not-ours", b"another prefix")  # outside the store: never looked at
    before = keys(s3_server, f"{prefix}/")
    orphans = find_orphans(open_storage(url), "leaky", uri, min_age=0)
    expected = {("unreferenced", ids["superseded"]), ("unreferenced", ids["failed_record"])}
    assert {(o.kind, o.artifact_id) for o in orphans} == expected | {("unrecorded", "0b1d2c3e-unrecorded")}
    assert remove_orphans(store, orphans) == sum(o.size for o in orphans)
    gone = {f"{prefix}/{o.artifact_id}" for o in orphans}
    assert keys(s3_server, f"{prefix}/") == before - gone
    assert f"{prefix}/{ids['latest']}" in keys(s3_server, f"{prefix}/")
    assert f"{prefix}-elsewhere/not-ours" in keys(s3_server)
