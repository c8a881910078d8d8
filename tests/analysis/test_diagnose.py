"""``gcrl-hpo diagnose``: diagnostics recomputed from a stored landscape's checkpoints, read back by the analysis."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest
import torch
from optuna.artifacts import get_all_artifact_meta

from gcrl_hpo.analysis.diagnose import diagnose_landscape
from gcrl_hpo.analysis.diagnose_settings import DiagnoseSettings
from gcrl_hpo.analysis.loading import load_landscape
from gcrl_hpo.analysis.score_geometry import read_score_geometry
from gcrl_hpo.analysis.stored_raw_arrays import StoredRawArrays
from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.data.sampler import validation_batches
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES, TRAINING_DIAGNOSTIC_NAMES
from gcrl_hpo.orchestration.phase_job import build_agent
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.storage.artifacts import download_bytes, open_artifact_store
from gcrl_hpo.storage.raw_arrays import read_diagnostics_npz
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr
from gcrl_hpo.training.checkpoint import read_member_checkpoint

NAME = "pointmaze-medium-navigate-v0"
PROBE = {"batches": 2, "batch_size": 32, "negatives": 15}


@pytest.fixture(scope="module")
def landscape(tmp_path_factory):
    """A finished 4-configuration × 2-seed × 2-phase GCIVL landscape that kept only each phase's best checkpoints."""
    root = tmp_path_factory.mktemp("diagnose")
    dataset_dir = root / "data"
    generate_dataset(NAME, episodes=3, dataset_dir=dataset_dir, max_episode_steps=200)
    spec = spec_from_dict(
        {
            "name": "diag",
            "agent": "gcivl",
            "dataset": NAME,
            "dataset_dir": str(dataset_dir),
            "seeds": 2,
            "design": {"size": 4},
            "phases": {"steps": [10, 20]},
            "evaluation": {"episodes_per_task": 1, "max_episode_steps": 20},
            "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
            "worker": {"members_per_worker": 8},
            "diagnostics": PROBE,
            "checkpoints": {"keep": "best"},
        }
    )
    storage_url = f"sqlite:///{root / 'storage' / 'gcrl_hpo.db'}"
    artifacts = str(root / "storage" / "artifacts")
    run_landscape(spec, storage_url, artifacts, workers=1)
    return spec, storage_url, artifacts, dataset_dir


def _download(store, ref):
    return download_bytes(store, ref["artifact_id"], ref["sha256"])


def _study(spec, storage, phase):
    return optuna.load_study(study_name=spec.study_name(phase), storage=storage)


def test_recomputing_with_the_trial_settings_gives_the_stored_diagnostics(landscape):
    spec, url, artifacts, _ = landscape
    storage, store = open_storage(url), open_artifact_store(artifacts)
    seen = []
    summary = diagnose_landscape(
        storage,
        store,
        spec.name,
        DiagnoseSettings.from_spec(spec, geometry_size=8),
        on_progress=lambda *a: seen.append(a),
    )
    assert [p.phase for p in summary.phases] == [1, 2]
    assert seen and seen[-1][0] == seen[-1][1] == 4 * 2 * 2  # every member of both phases accounted for
    for phase in summary.phases:
        study = _study(spec, storage, phase.phase)
        best = study.user_attrs[StudyAttr.BEST]
        # keep = "best": only the best configuration's checkpoints are left to recompute from
        assert phase.recomputed == 1 and sorted(phase.skipped) == sorted({0, 1, 2, 3} - {best["config_index"]})
        assert all("not in the artifact store" in why for why in phase.skipped.values())
        stored = study.user_attrs[StudyAttr.RECOMPUTED_DIAGNOSTICS]
        entry = stored["configs"][str(best["config_index"])]
        assert entry["trial_number"] == best["trial_number"]
        trial = next(t for t in study.get_trials() if t.number == best["trial_number"])
        for name in DIAGNOSTIC_NAMES:  # the same checkpoints, the same probe → the same numbers
            np.testing.assert_allclose(
                entry["diagnostics"][name], trial.user_attrs[TrialAttr.DIAGNOSTICS][name], rtol=1e-5
            )
        arrays = read_diagnostics_npz(_download(store, entry["artifact"]))
        assert arrays["adv_matched"].shape == (2, 64) and arrays["seeds"].tolist() == [0, 1]
        names = {meta.filename for meta in get_all_artifact_meta(study, storage=storage)}
        assert f"diag_phase-{phase.phase}_config-{best['config_index']}_diagnostics-recomputed.npz" in names
        # the score geometry: the 8 × 8 cross-product of the probe's first states and goals
        geometry = stored["score_geometry"]
        assert (
            geometry["config_index"] == best["config_index"] and geometry["size"] == 8 and geometry["distance"] == "xy"
        )
        decoded = read_score_geometry(_download(store, geometry["artifact"]))
        assert decoded.score.shape == (2, 64) and decoded.distance.shape == (64,)
    # the geometry alone: the diagnostics stay as they were
    before = _study(spec, storage, 1).user_attrs[StudyAttr.RECOMPUTED_DIAGNOSTICS]
    only = diagnose_landscape(storage, store, spec.name, DiagnoseSettings(batch_size=8), geometry_only=True)
    assert [(p.recomputed, p.geometry["size"]) for p in only.phases] == [(0, 8), (0, 8)]
    after = _study(spec, storage, 1).user_attrs[StudyAttr.RECOMPUTED_DIAGNOSTICS]
    assert after["configs"] == before["configs"] and after["settings"] == before["settings"]
    # again with the same settings: nothing is recomputed
    again = diagnose_landscape(storage, store, spec.name, DiagnoseSettings.from_spec(spec, geometry_size=8))
    assert [(p.recomputed, p.reused) for p in again.phases] == [(0, 1), (0, 1)]


def test_the_score_geometry_is_the_agent_score_against_the_xy_distance(landscape):
    spec, url, artifacts, dataset_dir = landscape
    storage, store = open_storage(url), open_artifact_store(artifacts)
    summary = diagnose_landscape(
        storage, store, spec.name, DiagnoseSettings.from_spec(spec, geometry_size=8), phases=[2]
    )
    geometry = summary.geometries[2]
    data = load_offline_data(NAME, dataset_dir, download=False)
    agent = build_agent(spec, data)
    trial = next(t for t in _study(spec, storage, 2).get_trials() if t.number == geometry.trial_number)
    ref = next(r for r in trial.user_attrs[TrialAttr.CHECKPOINTS] if r["seed"] == 1)
    params = read_member_checkpoint(download_bytes(store, ref["artifact_id"], ref["sha256"])).tensors["params"][None]
    future = dataclasses.replace(
        agent.config.sampling, actor_p_curgoal=0.0, actor_p_trajgoal=1.0, actor_p_randomgoal=0.0
    )
    batches = validation_batches(data.val, future, batch_size=32, num_batches=2, seed=0)
    s, g = batches["observations"][0, 3], batches["actor_goals"][0, 5]  # state 3 with goal 5: pair 3 · 8 + 5
    with torch.no_grad():
        expected = agent.goal_score(agent.layout.unpack(params), s[None, None], g[None, None])[0, 0]
    assert geometry.score[1, 3 * 8 + 5] == pytest.approx(float(expected), rel=1e-5)
    assert geometry.distance[3 * 8 + 5] == pytest.approx(float(torch.linalg.vector_norm(s[:2] - g[:2])), rel=1e-6)


def test_other_settings_replace_the_set_and_the_analysis_reads_them(landscape):
    spec, url, artifacts, _ = landscape
    storage, store = open_storage(url), open_artifact_store(artifacts)
    settings = DiagnoseSettings(num_batches=1, batch_size=16, negatives="cross", geometry_size=4)
    summary = diagnose_landscape(storage, store, spec.name, settings)
    assert all(p.recomputed == 1 for p in summary.phases)  # a new probe: recomputed, not reused
    study = _study(spec, storage, 2)
    stored = study.user_attrs[StudyAttr.RECOMPUTED_DIAGNOSTICS]
    assert stored["settings"]["negatives"] == "cross" and stored["settings"]["num_negatives"] == 15
    best = study.user_attrs[StudyAttr.BEST]
    recomputed_ess = np.mean(stored["configs"][str(best["config_index"])]["diagnostics"]["ess"])
    trial = next(t for t in study.get_trials() if t.number == best["trial_number"])
    trial_ess = np.mean(trial.user_attrs[TrialAttr.DIAGNOSTICS]["ess"])

    auto = analyze(storage, [spec.name], tables=["2"], artifact_store=store)
    (row,) = auto.tables["compact_diagnostics"].frame.to_dict("records")
    assert row["ess"] == pytest.approx(recomputed_ess)
    assert any("recomputed by gcrl-hpo diagnose" in note and "1/4" in note for note in auto.notes)
    trial_only = analyze(storage, [spec.name], AnalysisOptions(diagnostics="trial"), tables=["2"])
    (row,) = trial_only.tables["compact_diagnostics"].frame.to_dict("records")
    assert row["ess"] == pytest.approx(trial_ess)
    # recomputed only: the configurations without checkpoints have no diagnostics, and no raw arrays
    land = load_landscape(storage, spec.name, "recomputed")
    rows = land.phase_results(2)
    assert rows["diagnostics_source"].tolist().count("recomputed") == 1
    assert all(
        set(d) <= set(TRAINING_DIAGNOSTIC_NAMES)
        for d, s in zip(rows["diagnostics"], rows["diagnostics_source"], strict=True)
        if s == "none"
    )
    raw = StoredRawArrays(storage, store)
    for _, r in rows.iterrows():
        arrays = raw(land, 2, r)
        assert (arrays is None) == (r["diagnostics_source"] == "none")
        if arrays is not None:
            assert arrays.adv_matched.shape == (2, 16)  # the recomputed probe's 1 × 16 anchors
    with pytest.raises(GcrlHpoError, match="diagnostics source"):
        load_landscape(storage, spec.name, "latest")


def test_bad_requests_are_clear_errors_and_write_nothing(landscape):
    spec, url, artifacts, _ = landscape
    storage, store = open_storage(url), open_artifact_store(artifacts)
    before = {p: dict(_study(spec, storage, p).user_attrs) for p in (1, 2)}
    with pytest.raises(GcrlHpoError, match="no phase \\[7\\]"):
        diagnose_landscape(storage, store, spec.name, phases=[7])
    with pytest.raises(GcrlHpoError, match="negatives"):
        diagnose_landscape(storage, store, spec.name, DiagnoseSettings(negatives="other"))
    with pytest.raises(GcrlHpoError, match="batch_size"):
        DiagnoseSettings.from_spec(spec, batch_size=0)
    assert {p: dict(_study(spec, storage, p).user_attrs) for p in (1, 2)} == before


def test_the_command_draws_the_hexbin_and_attaches_it(landscape, tmp_path):
    spec, url, artifacts, dataset_dir = landscape
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "160"}
    out = tmp_path / "figs"
    command = [
        str(Path(sys.executable).with_name("gcrl-hpo")),
        "diagnose",
        spec.name,
        "--storage",
        url,
        "--artifacts",
        artifacts,
    ]
    done = subprocess.run(
        [*command, "--out", str(out), "--geometry-size", "16", "--batches", "1", "--batch-size", "16", "--force"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "recomputed" in done.stdout and "skipped" in done.stdout
    assert "K = 15 cross negatives" in done.stdout  # diagnose defaults to the paper's cross-goal negatives
    png = out / f"score_geometry_{spec.name}.png"
    assert png.stat().st_size > 10_000 and (out / f"score_geometry_{spec.name}.pdf").exists()
    study = _study(spec, open_storage(url), 1)
    assert png.name in {m.filename for m in get_all_artifact_meta(study, storage=open_storage(url))}
    # the report draws the stored score geometry too (and says how to get it where there is none)
    report = subprocess.run(
        [command[0], "report", spec.name, "--storage", url, "--artifacts", artifacts, "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert report.returncode == 0, report.stderr
    # the report says which negatives and which ESS batch its tables used
    printed = " ".join(report.stdout.split())
    assert "table 2 (compact_diagnostics) computed from: diag: cross-goal negatives (K = 15" in printed
    assert "table 3 (phase_ess) computed from: diag (phases 1, 2): ESS on B = 16, the whole last training" in printed
    assert (tmp_path / "r" / "figures" / f"score_geometry_{spec.name}.png").stat().st_size > 10_000
    assert "Score geometry across goal distance" in (tmp_path / "r" / "index.md").read_text()
    bad = subprocess.run([*command, "--phase", "9"], capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and "no phase [9]" in bad.stderr
    missing = subprocess.run([*command[:2], "nope", *command[3:]], capture_output=True, text=True, env=env, timeout=120)
    assert missing.returncode == 2 and "nope" in missing.stderr
