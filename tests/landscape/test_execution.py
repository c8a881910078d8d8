"""Identity vs execution, dataset fingerprints, and validation before anything is written to the storage."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.data.errors import DatasetMissingError
from gcrl_hpo.data.fingerprint import FINGERPRINT_ALGORITHM, array_fingerprint, dataset_fingerprint, file_fingerprint
from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.landscape.execution import (
    EXECUTION_FIELDS,
    DeviceUnavailableError,
    Execution,
    identity_differences,
)
from gcrl_hpo.landscape.spec import SpecError, spec_from_dict
from gcrl_hpo.orchestration.manager import DatasetMismatchError, LandscapeConflictError, advance, landscape_complete
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.orchestration.worker import WorkerContext, work_once
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import StorageUnreachableError, open_storage
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr
from gcrl_hpo.storage.urls import StorageUrlError, resolve_storage_url

NAME = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """Folder ``a`` (seed 0), ``b`` (a byte-for-byte copy of ``a``), ``other`` (generated with seed 1)."""
    root = tmp_path_factory.mktemp("data")
    generate_dataset(NAME, episodes=3, dataset_dir=root / "a", max_episode_steps=200, seed=0)
    shutil.copytree(root / "a", root / "b")
    generate_dataset(NAME, episodes=3, dataset_dir=root / "other", max_episode_steps=200, seed=1)
    return root


def spec_dict(dataset_dir: Path, **changes) -> dict:
    data = {
        "name": "exec",
        "agent": "gcivl",
        "dataset": NAME,
        "dataset_dir": str(dataset_dir),
        "seeds": 2,
        "design": {"size": 2},
        "phases": {"steps": [4, 8]},
        "evaluation": {"episodes_per_task": 1, "max_episode_steps": 10},
        "agent_config": {"actor_hidden": [8], "value_hidden": [8], "batch_size": 8},
        "diagnostics": {"batches": 1, "batch_size": 8, "negatives": 3},
        "worker": {"members_per_worker": 4},
    }
    data.update(changes)
    return data


def urls(tmp_path: Path) -> tuple[str, str]:
    return f"sqlite:///{tmp_path / 'db' / 'gcrl_hpo.db'}", str(tmp_path / "artifacts")


def trial_states(storage_url: str, spec) -> list[TrialState]:
    storage = open_storage(storage_url, create=False)
    out = []
    for phase in range(1, spec.num_phases + 1):
        try:
            study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
        except KeyError:
            continue
        out += [t.state for t in study.get_trials(deepcopy=False)]
    return out


# --- fingerprints ----------------------------------------------------------------------------------------------------


def test_array_fingerprint_is_the_documented_sha256_and_ignores_the_zip_container(tmp_path):
    arrays = {"observations": np.arange(6, dtype=np.float32).reshape(3, 2), "terminals": np.array([0, 0, 1], np.uint8)}
    # The documented algorithm, written out: per key in sorted order, key, dtype.str, shape, each NUL-terminated,
    # then the C-order bytes and a NUL.
    expected = hashlib.sha256(
        b"observations\0<f4\x003,2\0" + arrays["observations"].tobytes() + b"\0"
        b"terminals\0|u1\x003\0" + arrays["terminals"].tobytes() + b"\0"
    ).hexdigest()
    assert array_fingerprint(arrays) == expected
    np.savez(tmp_path / "plain.npz", **arrays)
    np.savez_compressed(tmp_path / "packed.npz", terminals=arrays["terminals"], observations=arrays["observations"])
    assert file_fingerprint(tmp_path / "plain.npz") == file_fingerprint(tmp_path / "packed.npz") == expected
    changed = dict(arrays, terminals=np.array([0, 1, 1], np.uint8))
    assert array_fingerprint(changed) != expected
    # Same bytes, other dtype or shape: another fingerprint.
    assert array_fingerprint(dict(arrays, observations=arrays["observations"].reshape(2, 3))) != expected
    assert array_fingerprint(dict(arrays, terminals=arrays["terminals"].astype(np.int8))) != expected


def test_dataset_fingerprint_of_a_copy_matches_and_of_another_generation_differs(datasets):
    def fp(folder):
        return dataset_fingerprint(datasets / folder / f"{NAME}.npz", datasets / folder / f"{NAME}-val.npz")

    a, b, other = fp("a"), fp("b"), fp("other")
    assert a == b and a["algorithm"] == FINGERPRINT_ALGORITHM
    assert a["train"]["file"] == f"{NAME}.npz" and a["val"]["file"] == f"{NAME}-val.npz"
    assert a["train"]["sha256"] != other["train"]["sha256"] and a["val"]["sha256"] != other["val"]["sha256"]


# --- identity vs execution -------------------------------------------------------------------------------------------


def test_identity_ignores_exactly_the_execution_fields_and_names_every_difference(tmp_path):
    base = spec_from_dict(spec_dict(tmp_path))
    moved = spec_from_dict(
        spec_dict(
            tmp_path / "elsewhere",
            device="cuda:1",
            worker={"members_per_worker": 2, "compile": True, "snapshot_seconds": 5, "storage_outage_seconds": 9},
        )
    )
    assert identity_differences(base, moved) == []
    assert set(EXECUTION_FIELDS) == {
        "dataset_dir",
        "device",
        "worker.members_per_worker",
        "worker.compile",
        "worker.snapshot_seconds",
        "worker.storage_outage_seconds",
        "worker.env_workers",
    }
    other = spec_from_dict(spec_dict(tmp_path, seeds=3, design={"size": 2, "sobol_seed": 7}))
    assert identity_differences(base, other) == [("design.sobol_seed", 0, 7), ("seeds", 2, 3)]
    # A stored dict of an older version (no snapshot_seconds or storage_outage_seconds) has the same identity.
    stored = base.to_dict()
    del stored["worker"]["snapshot_seconds"]
    del stored["worker"]["storage_outage_seconds"]
    assert identity_differences(stored, base) == []


def test_precision_is_part_of_the_identity_and_checked(tmp_path):
    base = spec_from_dict(spec_dict(tmp_path))
    assert base.precision == "float32" and "precision" not in EXECUTION_FIELDS
    low = spec_from_dict(spec_dict(tmp_path, precision="BFloat16"))
    assert low.precision == "bfloat16" and spec_from_dict(low.to_dict()) == low
    assert identity_differences(base, low) == [("precision", "float32", "bfloat16")]
    stored = base.to_dict()
    del stored["precision"]  # a landscape stored before the field existed trained in float32
    assert identity_differences(stored, base) == []
    with pytest.raises(SpecError, match='precision: "fp16" is invalid: must be one of float32, bfloat16, tf32'):
        spec_from_dict(spec_dict(tmp_path, precision="fp16"))


def test_execution_overrides_apply_over_the_spec_and_name_the_option_when_invalid(tmp_path):
    spec = spec_from_dict(spec_dict(tmp_path))
    local = Execution(dataset_dir="/data/here", members_per_worker=8).over(Execution.of(spec)).apply(spec)
    assert local.dataset_dir == "/data/here" and local.worker.members_per_worker == 8 and local.device == "cpu"
    assert identity_differences(spec, local) == []
    with pytest.raises(SpecError, match=r"worker.members_per_worker.*seeds = 2.*--members-per-worker"):
        Execution(members_per_worker=1).apply(spec)
    with pytest.raises(SpecError, match=r"device.*--device"):
        Execution(device="gpu").apply(spec)


# --- running from other machines ------------------------------------------------------------------------------


def test_a_landscape_continues_from_another_dataset_folder_and_refuses_different_data(tmp_path, datasets):
    storage_url, artifacts = urls(tmp_path)
    spec = spec_from_dict(spec_dict(datasets / "a"))
    storage = open_storage(storage_url)
    found = dataset_fingerprint(datasets / "a" / f"{NAME}.npz", datasets / "a" / f"{NAME}-val.npz")
    advance(storage, spec, fingerprint=found)
    phase1 = optuna.load_study(study_name=spec.study_name(1), storage=storage)
    assert phase1.user_attrs[StudyAttr.DATASET_FINGERPRINT] == found

    # A machine whose files were generated differently refuses them and claims nothing.
    wrong = WorkerContext(
        storage, open_artifact_store(artifacts), execution=Execution(dataset_dir=str(datasets / "other"))
    )
    with pytest.raises(DatasetMismatchError) as err:
        work_once(wrong, spec.name)
    message = str(err.value)
    other = file_fingerprint(datasets / "other" / f"{NAME}.npz")
    assert other in message and found["train"]["sha256"] in message
    assert str(datasets / "other" / f"{NAME}.npz") in message and "--dataset-dir" in message
    assert set(trial_states(storage_url, spec)) == {TrialState.WAITING}
    # … and `run` with those files refuses before writing anything.
    with pytest.raises(DatasetMismatchError):
        run_landscape(spec, storage_url, artifacts, execution=Execution(dataset_dir=str(datasets / "other")))
    assert set(trial_states(storage_url, spec)) == {TrialState.WAITING}

    # One phase from the copied folder b through a worker with --dataset-dir, the rest through `run` with a spec file
    # naming yet another folder and other worker settings: no "different spec".
    ctx = WorkerContext(storage, open_artifact_store(artifacts), execution=Execution(dataset_dir=str(datasets / "b")))
    try:
        assert work_once(ctx, spec.name) == 2
    finally:
        ctx.close()
    moved = spec_from_dict(spec_dict(datasets / "b", worker={"members_per_worker": 2}))
    run_landscape(moved, storage_url, artifacts)
    assert landscape_complete(storage, spec.name)
    phase2 = optuna.load_study(study_name=spec.study_name(2), storage=storage)
    assert phase2.user_attrs[StudyAttr.DATASET_FINGERPRINT] == found
    done = [t for t in phase2.get_trials() if t.state == TrialState.COMPLETE]
    assert sorted(t.user_attrs[TrialAttr.CONFIG_INDEX] for t in done) == [0, 1]

    # Diagnostics recomputed elsewhere must probe the landscape's own validation data.
    from gcrl_hpo.analysis.diagnose import diagnose_landscape

    with pytest.raises(DatasetMismatchError):
        diagnose_landscape(storage, open_artifact_store(artifacts), spec.name, dataset_dir=str(datasets / "other"))

    # A spec whose identity differs is refused, naming each field with both values, and nothing is written.
    before = len(trial_states(storage_url, spec))
    changed = spec_from_dict(spec_dict(datasets / "a", seeds=3, evaluation={"episodes_per_task": 2}))
    with pytest.raises(LandscapeConflictError) as err:
        run_landscape(changed, storage_url, artifacts)
    assert "seeds: stored 2, given 3" in str(err.value)
    assert "evaluation.episodes_per_task: stored 1, given 2" in str(err.value)
    assert len(trial_states(storage_url, spec)) == before


def test_a_landscape_without_a_fingerprint_still_runs(tmp_path, datasets):
    storage_url, artifacts = urls(tmp_path)
    spec = spec_from_dict(spec_dict(datasets / "a", phases={"steps": [3]}))
    advance(open_storage(storage_url), spec)  # as created before fingerprints: none stored
    run_landscape(spec, storage_url, artifacts, execution=Execution(dataset_dir=str(datasets / "other")))
    storage = open_storage(storage_url, create=False)
    assert landscape_complete(storage, spec.name)
    assert (
        StudyAttr.DATASET_FINGERPRINT
        not in optuna.load_study(study_name=spec.study_name(1), storage=storage).user_attrs
    )


# --- validate before writing -----------------------------------------------------------------------------------------


def test_run_validates_dataset_device_and_design_before_creating_anything(tmp_path, datasets):
    storage_url, artifacts = urls(tmp_path)
    db = Path(storage_url.removeprefix("sqlite:///"))
    with pytest.raises(DatasetMissingError, match="gcrl-hpo data generate"):
        run_landscape(spec_from_dict(spec_dict(tmp_path / "empty")), storage_url, artifacts)
    assert not db.exists()
    import torch

    if not torch.cuda.is_available():
        with pytest.raises(DeviceUnavailableError, match=r"'cuda'.*--device cpu"):
            run_landscape(spec_from_dict(spec_dict(datasets / "a", device="cuda")), storage_url, artifacts)
        assert not db.exists()
    with pytest.raises(DeviceUnavailableError, match="'cuda:7' does not exist|'cuda:7' is not available"):
        run_landscape(
            spec_from_dict(spec_dict(datasets / "a")), storage_url, artifacts, execution=Execution(device="cuda:7")
        )
    assert not db.exists()
    for size in (2**30, 2**100):
        with pytest.raises(SpecError, match=r"design.size.*at most 2\^16 = 65536"):
            spec_from_dict(spec_dict(datasets / "a", design={"size": size}))
    spec_from_dict(spec_dict(datasets / "a", design={"size": 2**16}))  # the bound itself is allowed


# --- storages that do not exist --------------------------------------------------------------------------------------


def test_mistyped_storage_urls_do_not_parse(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for url in ("postgresql//host/db", "postgres:/host/db", "sqlite:/x.db", "SQLITE//x.db"):
        with pytest.raises(StorageUrlError, match="lacks '://'"):
            resolve_storage_url(url)
    assert resolve_storage_url("postgresql.db") == f"sqlite:///{tmp_path / 'postgresql.db'}"  # a real file name
    assert not any(tmp_path.iterdir())


def test_read_only_open_never_creates_a_storage(tmp_path, fresh_postgres_url):
    missing = tmp_path / "nowhere" / "gcrl_hpo.db"
    with pytest.raises(StorageUnreachableError, match=r"no storage there \(the folder .*nowhere does not exist\)"):
        open_storage(f"sqlite:///{missing}", create=False)
    with pytest.raises(StorageUnreachableError, match="does not exist"):
        open_storage(f"sqlite:///{tmp_path / 'absent.db'}", create=False)
    (tmp_path / "empty.db").write_bytes(b"")
    with pytest.raises(StorageUnreachableError, match="empty file"):
        open_storage(f"sqlite:///{tmp_path / 'empty.db'}", create=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.db"]
    with pytest.raises(StorageUnreachableError, match="holds no Optuna storage"):
        open_storage(fresh_postgres_url, create=False)
    import sqlalchemy

    engine = sqlalchemy.create_engine(fresh_postgres_url)
    try:
        assert sqlalchemy.inspect(engine).get_table_names() == []
    finally:
        engine.dispose()
    open_storage(fresh_postgres_url)  # a writer creates it; then a reader opens it
    open_storage(fresh_postgres_url, create=False)


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    for key in ("GCRL_HPO_STORAGE", "GCRL_HPO_DATASET_DIR", "GCRL_HPO_DEVICE", "GCRL_HPO_MEMBERS_PER_WORKER"):
        env.pop(key, None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


def test_read_only_commands_name_a_missing_storage_and_create_nothing(tmp_path):
    for command in (["status"], ["list"], ["worker", "exec"], ["analyze", "exec"]):
        result = cli(*command, "--storage", "sqlite:///typo/gcrl_hpo.db", cwd=tmp_path)
        assert result.returncode == 2, (command, result.stdout, result.stderr)
        assert "typo" in result.stderr and "does not exist" in result.stderr
    result = cli("status", "--storage", "postgresql//host/db", cwd=tmp_path)
    assert result.returncode == 2 and "lacks '://'" in result.stderr
    assert not any(tmp_path.iterdir())
    open_storage(f"sqlite:///{tmp_path / 'x.db'}")
    result = cli("status", "--storage", f"sqlite:///{tmp_path / 'x.db'}", cwd=tmp_path)
    assert result.returncode == 0 and "no landscapes in this storage yet" in result.stdout


def test_run_and_worker_take_the_execution_options_from_the_command_line_and_environment(tmp_path, datasets):
    spec_text = (
        'name = "cliexec"\nagent = "gcivl"\ndataset = "pointmaze-medium-navigate-v0"\ndataset_dir = "/not/here"\n'
        "seeds = 2\n[design]\nsize = 2\n[phases]\nsteps = [3]\n[evaluation]\nepisodes_per_task = 1\n"
        "max_episode_steps = 10\n[agent_config]\nactor_hidden = [8]\nvalue_hidden = [8]\nbatch_size = 8\n"
        "[diagnostics]\nbatches = 1\nbatch_size = 8\nnegatives = 3\n[worker]\nmembers_per_worker = 4\n"
    )
    (tmp_path / "spec.toml").write_text(spec_text)
    storage = f"sqlite:///{tmp_path / 'db.sqlite'}"
    result = cli("run", "spec.toml", "--storage", storage, cwd=tmp_path)
    assert result.returncode == 2 and "/not/here" in result.stderr
    assert not (tmp_path / "db.sqlite").exists()
    result = cli("run", "spec.toml", "--storage", storage, "--dataset-dir", str(datasets / "a"), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "complete" in result.stdout
    assert landscape_complete(open_storage(storage, create=False), "cliexec")
