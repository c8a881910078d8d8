"""Landscapes end to end on real storages: completion, lineage, reproducible retries, resume, many workers, kills."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import torch
from factories import tiny_spec as make_tiny_spec
from optuna.trial import TrialState

from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.design import design_from_dicts
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.orchestration.manager import advance, landscape_complete
from gcrl_hpo.orchestration.phase_job import run_phase_job
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.orchestration.worker import WorkerContext, work_once
from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes, open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr
from gcrl_hpo.training.checkpoint import read_member_checkpoint

NAME = "pointmaze-medium-navigate-v0"


def tiny_spec(dataset_dir: Path, name: str = "tiny", size: int = 4, steps=(10, 20), members: int = 4, seeds: int = 2):
    return make_tiny_spec(dataset_dir, name, size=size, steps=steps, members=members, seeds=seeds)


def phase_trials(storage, spec, phase):
    return optuna.load_study(study_name=spec.study_name(phase), storage=storage).get_trials(deepcopy=False)


def assert_each_config_once(storage, spec, allow_failed: bool = False):
    for phase in range(1, spec.num_phases + 1):
        trials = phase_trials(storage, spec, phase)
        complete = [int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in trials if t.state == TrialState.COMPLETE]
        assert sorted(complete) == list(range(spec.design.size)), f"phase {phase}: {sorted(complete)}"
        others = [t for t in trials if t.state != TrialState.COMPLETE]
        if not allow_failed:
            assert not others, f"phase {phase} holds unexpected trials {[(t.number, t.state) for t in others]}"
        assert all(t.state == TrialState.FAIL for t in others)


def sqlite_urls(tmp_path: Path) -> tuple[str, str]:
    return f"sqlite:///{tmp_path / 'storage' / 'gcrl_hpo.db'}", str(tmp_path / "storage" / "artifacts")


def test_tiny_landscape_completes_with_exactly_the_design_and_a_lineage(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir)
    storage_url, artifacts = sqlite_urls(tmp_path)
    run_landscape(spec, storage_url, artifacts, workers=1)
    storage = open_storage(storage_url)
    assert landscape_complete(storage, spec.name)
    assert_each_config_once(storage, spec)
    phase1 = optuna.load_study(study_name=spec.study_name(1), storage=storage)
    phase2 = optuna.load_study(study_name=spec.study_name(2), storage=storage)
    design = phase1.user_attrs[StudyAttr.DESIGN]
    assert len(design) == spec.design.size and phase2.user_attrs[StudyAttr.DESIGN] == design
    for trial in phase1.get_trials():
        point = design[trial.user_attrs[TrialAttr.CONFIG_INDEX]]
        assert trial.params == {"learning_rate": point["learning_rate"], "awr_temperature": point["awr_temperature"]}
        assert trial.distributions["learning_rate"].log and not trial.distributions["awr_temperature"].log
        assert len(trial.user_attrs[TrialAttr.SUCCESS]) == spec.seeds
        assert trial.user_attrs[TrialAttr.STEPS] == [10, 10]
    best = phase1.user_attrs[StudyAttr.BEST]
    best_trial = next(t for t in phase1.get_trials() if t.number == best["trial_number"])
    values = sorted(
        ((t.value, sum(t.user_attrs["r_dist"]) / 2, -t.user_attrs["config_index"]) for t in phase1.get_trials()),
        reverse=True,
    )
    assert (best_trial.value, -best_trial.user_attrs["config_index"]) == (values[0][0], values[0][2])
    lineage = phase2.user_attrs[StudyAttr.LINEAGE]
    assert lineage["trial_number"] == best["trial_number"] and lineage["from_phase"] == 1
    assert lineage["checkpoints"] == best_trial.user_attrs[TrialAttr.CHECKPOINTS]
    assert all(t.user_attrs[TrialAttr.STEPS] == [20, 20] for t in phase2.get_trials())
    assert phase2.user_attrs[StudyAttr.START_STEP] == 10 and phase2.user_attrs[StudyAttr.END_STEP] == 20


def test_next_phase_starts_from_the_best_checkpoints_and_a_retry_reproduces_the_result(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir)
    storage_url, artifacts = sqlite_urls(tmp_path)
    run_landscape(spec, storage_url, artifacts, workers=1)
    storage, store = open_storage(storage_url), open_artifact_store(artifacts)
    phase2 = optuna.load_study(study_name=spec.study_name(2), storage=storage)
    lineage = phase2.user_attrs[StudyAttr.LINEAGE]
    starts = {
        ref["seed"]: read_member_checkpoint(download_bytes(store, ref["artifact_id"], ref["sha256"]))
        for ref in lineage["checkpoints"]
    }
    # Every phase-1 member of the best trial was saved at step 10 and phase 2 continues it.
    assert all(c.step == 10 and c.metadata["extra"]["config_index"] == lineage["config_index"] for c in starts.values())
    trial = next(t for t in phase2.get_trials() if t.user_attrs[TrialAttr.CONFIG_INDEX] == 2)
    design = {p.index: p for p in design_from_dicts(phase2.user_attrs[StudyAttr.DESIGN])}
    data = load_offline_data(NAME, dataset_dir, download=False)
    with RolloutEvaluator(NAME, max_episode_steps=30) as evaluator:
        again = run_phase_job(spec, data, 2, [design[2]], 10, 20, starts, evaluator)
    assert again.configs[0].success == trial.user_attrs[TrialAttr.SUCCESS]
    assert again.configs[0].r_dist == pytest.approx(trial.user_attrs[TrialAttr.R_DIST], abs=1e-6)
    for seed, blob in enumerate(again.configs[0].checkpoints):
        ref = next(r for r in trial.user_attrs[TrialAttr.CHECKPOINTS] if r["seed"] == seed)
        stored = read_member_checkpoint(download_bytes(store, ref["artifact_id"], ref["sha256"]))
        rerun = read_member_checkpoint(blob)
        torch.testing.assert_close(rerun.tensors["params"], stored.tensors["params"], rtol=1e-5, atol=1e-6)
        # Its learning rate is its own configuration's, not the start checkpoint's.
        assert stored.member.learning_rate == trial.params["learning_rate"]


def test_manager_killed_between_phases_resumes_without_training_twice(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir)
    storage_url, artifacts = sqlite_urls(tmp_path)
    storage = open_storage(storage_url)
    advance(storage, spec)
    ctx = WorkerContext(storage, open_artifact_store(artifacts))
    try:
        while work_once(ctx, spec.name):
            pass
    finally:
        ctx.close()
    phase, finished = advance(storage, spec)  # completes phase 1, creates phase 2 … and the manager "dies" here
    assert (phase, finished) == (2, False)
    assert len(phase_trials(storage, spec, 2)) == spec.design.size
    run_landscape(spec, storage_url, artifacts, workers=1)
    assert_each_config_once(open_storage(storage_url), spec)


def test_resume_elsewhere_from_a_copied_sqlite_file_and_artifact_folder(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir)
    storage_url, artifacts = sqlite_urls(tmp_path / "a")
    storage = open_storage(storage_url)
    advance(storage, spec)
    ctx = WorkerContext(storage, open_artifact_store(artifacts))
    try:
        while work_once(ctx, spec.name):
            pass
        advance(storage, spec)  # phase 2 enqueued from phase 1's best
    finally:
        ctx.close()
    del storage
    shutil.copytree(tmp_path / "a" / "storage", tmp_path / "b" / "storage")
    shutil.rmtree(tmp_path / "a")
    moved_url, moved_artifacts = sqlite_urls(tmp_path / "b")
    run_landscape(spec, moved_url, moved_artifacts, workers=1)
    assert_each_config_once(open_storage(moved_url), spec)


@pytest.mark.slow
def test_three_workers_on_postgresql_complete_each_configuration_once(tmp_path, dataset_dir, fresh_postgres_url):
    spec = tiny_spec(dataset_dir, size=8, members=2)  # one trial per claim: the workers interleave
    artifacts = str(tmp_path / "artifacts")
    run_landscape(spec, fresh_postgres_url, artifacts, workers=3)
    storage = open_storage(fresh_postgres_url)
    assert_each_config_once(storage, spec)
    workers = {t.user_attrs[TrialAttr.WORKER] for p in (1, 2) for t in phase_trials(storage, spec, p)}
    assert len(workers) >= 2, f"expected several workers to share the work, got {workers}"


@pytest.mark.slow
def test_a_worker_killed_mid_trial_has_its_trials_retried(tmp_path, dataset_dir, fresh_postgres_url):
    spec = tiny_spec(dataset_dir, steps=(1200, 1210), members=4)  # the first claim trains long enough to be killed
    artifacts = str(tmp_path / "artifacts")
    storage = open_storage(fresh_postgres_url)
    advance(storage, spec)
    env = {**os.environ, "MUJOCO_GL": "egl"}
    script = Path(sys.executable).with_name("gcrl-hpo")
    worker = subprocess.Popen(
        [str(script), "worker", spec.name, "--storage", fresh_postgres_url, "--artifacts", artifacts], env=env
    )
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            running = [t for t in phase_trials(storage, spec, 1) if t.state == TrialState.RUNNING]
            if running:
                break
            time.sleep(0.5)
        assert running, "the worker never claimed a trial"
        time.sleep(0.5)
        worker.send_signal(signal.SIGKILL)
        worker.wait(timeout=30)
    finally:
        if worker.poll() is None:
            worker.kill()
    killed = {t.number for t in running}
    # The recovering run beats every second and declares trials stale after 3 s without a heartbeat.
    quick = tiny_spec(dataset_dir, steps=(1200, 1210), members=4)
    run_landscape(quick, fresh_postgres_url, artifacts, workers=1, heartbeat_interval=1, grace_period=3)
    storage = open_storage(fresh_postgres_url)
    assert_each_config_once(storage, spec, allow_failed=True)
    failed = {t.number for t in phase_trials(storage, spec, 1) if t.state == TrialState.FAIL}
    assert killed <= failed, (killed, failed)


@pytest.mark.slow
def test_ctrl_c_gives_the_claimed_trials_back_at_once(tmp_path, dataset_dir):
    spec = tiny_spec(dataset_dir, steps=(3000, 3010), members=4)
    storage_url, artifacts = sqlite_urls(tmp_path)
    storage = open_storage(storage_url)
    advance(storage, spec)
    env = {**os.environ, "MUJOCO_GL": "egl"}
    script = Path(sys.executable).with_name("gcrl-hpo")
    worker = subprocess.Popen(
        [str(script), "worker", spec.name, "--storage", storage_url, "--artifacts", artifacts],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 120
        running = []
        while time.time() < deadline and not running:
            running = [t for t in phase_trials(storage, spec, 1) if t.state == TrialState.RUNNING]
            time.sleep(0.3)
        assert running, "the worker never claimed a trial"
        worker.send_signal(signal.SIGINT)
        _, stderr = worker.communicate(timeout=180)
    finally:
        if worker.poll() is None:
            worker.kill()
    assert worker.returncode == 130, stderr.decode()[-2000:]
    trials = phase_trials(storage, spec, 1)
    claimed = {t.number for t in running}  # it may claim the rest of its batch after this poll saw the first trial
    released = {t.number for t in trials if t.state == TrialState.FAIL and "released" in t.user_attrs}
    assert claimed <= released and len(released) <= spec.trials_per_claim
    waiting = [t for t in trials if t.state == TrialState.WAITING]
    assert sorted(int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in waiting) == list(range(spec.design.size))
    assert not [t for t in trials if t.state in (TrialState.RUNNING, TrialState.COMPLETE)]


@pytest.mark.parametrize(("keep", "expected"), [("best", 4), ("none", 0)])
def test_checkpoint_retention(tmp_path, dataset_dir, keep, expected):
    base = tiny_spec(dataset_dir).to_dict()
    spec = spec_from_dict({**base, "checkpoints": {"keep": keep}})
    storage_url, artifacts = sqlite_urls(tmp_path)
    run_landscape(spec, storage_url, artifacts, workers=1)
    storage, store = open_storage(storage_url), open_artifact_store(artifacts)
    present = []
    for phase in (1, 2):
        study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
        best = study.user_attrs[StudyAttr.BEST]["trial_number"]
        for trial in study.get_trials():
            for ref in trial.user_attrs[TrialAttr.CHECKPOINTS]:
                try:
                    download_bytes(store, ref["artifact_id"], ref["sha256"])
                    present.append((phase, trial.number == best))
                except ArtifactError as err:  # a removed checkpoint: a clear error naming the artifact
                    assert ref["artifact_id"] in str(err)
    assert len(present) == expected  # best: 2 phases × 2 seeds of the best trial; none: nothing after the last phase
    assert all(is_best for _, is_best in present)


def test_a_bfloat16_landscape_trains_its_phases_in_bfloat16(tmp_path, dataset_dir):
    spec = spec_from_dict({**tiny_spec(dataset_dir, name="low", size=2, steps=(6, 12)).to_dict(), "precision": "bf16"})
    storage_url, artifacts = sqlite_urls(tmp_path)
    run_landscape(spec, storage_url, artifacts, workers=1)
    storage, store = open_storage(storage_url), open_artifact_store(artifacts)
    assert landscape_complete(storage, spec.name)
    for phase in (1, 2):
        for trial in phase_trials(storage, spec, phase):
            for ref in trial.user_attrs[TrialAttr.CHECKPOINTS]:
                checkpoint = read_member_checkpoint(download_bytes(store, ref["artifact_id"], ref["sha256"]))
                assert checkpoint.metadata["precision"] == "bfloat16" and checkpoint.step == 6 * phase
    # The same spec in float32 is another landscape: resuming the stored one with it is refused, naming the field.
    with pytest.raises(Exception, match='precision: stored "bfloat16", given "float32"'):
        run_landscape(spec_from_dict({**spec.to_dict(), "precision": "float32"}), storage_url, artifacts, workers=1)
