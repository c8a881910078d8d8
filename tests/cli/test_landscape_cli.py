"""Landscape commands as a user runs them: run, status, list, worker, dashboard, and their errors."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import optuna
import pytest
from optuna.artifacts import get_all_artifact_meta

from gcrl_hpo.data.generation import generate_dataset

NAME = "pointmaze-medium-navigate-v0"
SPEC = """
name = "clitiny"
agent = "gcivl"
dataset = "pointmaze-medium-navigate-v0"
dataset_dir = "{data}"
seeds = 2
[design]
size = 4
[phases]
steps = [5, 10]
[evaluation]
episodes_per_task = 1
max_episode_steps = 20
[agent_config]
actor_hidden = [8, 8]
value_hidden = [8, 8]
batch_size = 16
[worker]
members_per_worker = 8
snapshot_seconds = 0.0001
"""


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200", "GCRL_HPO_PROGRESS_SECONDS": "0"}
    env.pop("GCRL_HPO_STORAGE", None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)


@pytest.fixture(scope="module")
def finished_landscape(tmp_path_factory):
    root = tmp_path_factory.mktemp("landscape")
    generate_dataset(NAME, episodes=2, dataset_dir=root / "data", max_episode_steps=100)
    (root / "spec.toml").write_text(SPEC.format(data=root / "data"))
    result = cli("run", "spec.toml", cwd=root)
    assert result.returncode == 0, result.stderr
    return root, result


def test_run_prints_the_landscape_table_and_uses_the_default_storage(finished_landscape):
    root, result = finished_landscape
    assert "phase 1" in result.stdout and "phase 2" in result.stdout and "★" in result.stdout
    # Its output goes to a pipe, as to a log: timestamped progress lines, no control codes.
    stamp = r"^\[\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\] "
    assert re.search(stamp + r"phase 1: claimed trials \[", result.stdout, re.M), result.stdout[:3000]
    assert re.search(stamp + r"phase 2: \d/4 configs done", result.stdout, re.M), result.stdout[:3000]
    assert "\x1b[" not in result.stdout
    assert (root / "gcrl-hpo-data" / "gcrl_hpo.db").exists() and not (root / "storage").exists()
    assert any((root / "gcrl-hpo-data" / "artifacts").rglob("*")), "checkpoints land in the default artifact store"
    from optuna_dashboard import get_note

    storage = f"sqlite:///{root / 'gcrl-hpo-data' / 'gcrl_hpo.db'}"
    for phase in (1, 2):  # `run` hands the manager optuna-dashboard's note: each completed phase has one
        study = optuna.load_study(study_name=f"clitiny/phase-{phase}", storage=storage)
        assert "★" in get_note(study) and study.metric_names == ["success"]
        # ... and its learning-curves figure, and every trial its curve's intermediate values (the training loss).
        figures = [m.filename for m in get_all_artifact_meta(study)]
        assert figures == [f"learning_curves_clitiny_phase-{phase}.png"]
        assert f"`learning_curves_clitiny_phase-{phase}.png`" in get_note(study)
        for trial in study.trials:
            assert sorted(trial.intermediate_values) == list(range(5 * phase - 4, 5 * phase + 1))  # 5 steps a phase
    split = r"batch time, summed over its phases: training \d+ s, evaluation \d+ s, diagnostics"
    assert re.search(split, result.stdout), result.stdout[-2000:]
    again = cli("run", "spec.toml", cwd=root)  # resuming a finished landscape trains nothing
    assert again.returncode == 0 and "complete" in again.stdout


def test_status_and_list(finished_landscape):
    root, _ = finished_landscape
    listed = cli("list", cwd=root)
    assert listed.returncode == 0 and "clitiny" in listed.stdout
    status = cli("status", "clitiny", cwd=root)
    assert status.returncode == 0 and "4/4" in status.stdout
    summaries = json.loads(cli("list", "--json", cwd=root).stdout)
    assert [(x["name"], x["agent"], x["phases_done"], x["phases"], x["design_size"]) for x in summaries] == [
        ("clitiny", "gcivl", 2, 2, 4)
    ]
    assert summaries[0]["first_start"].startswith("20")
    view = json.loads(cli("status", "clitiny", "--json", "--artifacts", "elsewhere", cwd=root).stdout)
    assert view["complete"] and [p["configs_done"] for p in view["phase_status"]] == [4, 4]
    best = view["phase_status"][1]["best"]["config_index"]
    assert re.search(rf"│\s+{best} │.*★", status.stdout), "the JSON best is the table's ★"
    missing = cli("status", "nope", cwd=root)
    assert missing.returncode == 2 and "no landscape named 'nope'" in missing.stderr


def test_read_only_commands_leave_the_sqlite_storage_as_it_was(finished_landscape):
    # They open the file read-write but write nothing: SQLite removes the -wal/-shm files when its last read-write
    # connection closes, which a mode=ro connection cannot do (it would leave them behind).
    root, _ = finished_landscape
    db = root / "gcrl-hpo-data" / "gcrl_hpo.db"
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    for args in (["status", "clitiny"], ["list"], ["analyze", "clitiny"], ["export", "clitiny", "--out", "rows.csv"]):
        result = cli(*args, cwd=root)
        assert result.returncode == 0, (args, result.stderr)
        leftovers = sorted(p.name for p in db.parent.glob("gcrl_hpo.db-*"))
        assert leftovers == [], (args, leftovers)
        assert hashlib.sha256(db.read_bytes()).hexdigest() == before, f"{args[0]} changed the storage file"
    # One batch of 4 configurations × 2 seeds per phase: each member's share is an eighth of the batch's wall time,
    # and the shares add up to it.
    import pandas as pd

    rows = pd.read_csv(root / "rows.csv")
    assert list(rows["member_train_seconds"]) == pytest.approx(list(rows["train_seconds"] / 8))
    for _, phase in rows.groupby("phase"):
        assert phase["member_train_seconds"].sum() == pytest.approx(phase["train_seconds"].iloc[0])


def test_worker_checks_its_device_even_on_a_complete_landscape(finished_landscape):
    root, _ = finished_landscape
    result = cli("worker", "clitiny", "--device", "cuda:7", cwd=root)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "cuda:7" in result.stderr and "--device cpu" in result.stderr
    assert cli("worker", "clitiny", "--device", "cpu", cwd=root).returncode == 0


def test_dashboard_serves_the_phase_studies_trials_metrics_and_figures(finished_landscape):
    root, _ = finished_landscape
    report = cli("report", "clitiny", "--out", "report", cwd=root)
    assert report.returncode == 0, report.stderr
    assert (root / "report" / "index.md").exists() and (root / "report" / "figures" / "landscape_clitiny.png").exists()
    (landscape,) = json.loads((root / "report" / "analysis.json").read_text())["landscapes"]
    assert landscape["provenance"]["libraries"]["torch"]
    assert "## Provenance" in (root / "report" / "index.md").read_text()
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    script = Path(sys.executable).with_name("gcrl-hpo")
    command = [str(script), "dashboard", "--port", str(port)]
    server = subprocess.Popen(command, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        studies = None
        for _ in range(60):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=2) as response:
                    studies = json.load(response)["study_summaries"]
                break
            except OSError:
                time.sleep(0.5)
        assert studies is not None, server.stderr.read1().decode() if server.poll() is not None else "no answer"
        names = {s["study_name"]: s["study_id"] for s in studies}
        assert {"clitiny/phase-1", "clitiny/phase-2"} <= set(names)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies/{names['clitiny/phase-1']}") as response:
            detail = json.load(response)
        assert len(detail["trials"]) == 4
        # The dashboard's best trial is the phase's recorded best (gcrl-hpo's tie-break), the trial starred ★.
        db = f"sqlite:///{root / 'gcrl-hpo-data' / 'gcrl_hpo.db'}"
        recorded = optuna.load_study(study_name="clitiny/phase-1", storage=db).user_attrs["best"]["trial_number"]
        assert [t["number"] for t in detail["best_trials"]] == [recorded]
        params = {p["name"] for p in detail["trials"][0]["params"]}
        assert params == {"learning_rate", "awr_temperature"}
        artifacts = [a for t in detail["trials"] for a in t.get("artifacts", [])]
        assert any(a["filename"].endswith(".safetensors") for a in artifacts), "checkpoints are browsable artifacts"
        # Every artifact a trial lists is served (snapshots, removed once their trial is done, are not Optuna
        # artifacts: they leave no dead entry behind).
        for trial in detail["trials"]:
            for artifact in trial.get("artifacts", []):
                url = f"http://127.0.0.1:{port}/artifacts/{names['clitiny/phase-1']}/{trial['trial_id']}/"
                with urllib.request.urlopen(url + artifact["artifact_id"]) as response:
                    assert response.status == 200, artifact["filename"]
        assert not any("snapshot" in a["filename"] for a in artifacts)
        attrs = {a["key"]: a["value"] for a in detail["user_attrs"]}
        assert "max_success" in attrs["landscape_metrics"] and "rho_0.9" in attrs["landscape_metrics"]
        assert any(a["filename"] == "landscape_clitiny.png" for a in detail["artifacts"]), "figures are study artifacts"
        shown = {a["filename"] for a in detail["artifacts"]}
        assert "learning_curves_clitiny_phase-1.png" in shown and "learning_curves_clitiny_phase-2.png" not in shown
        for artifact in detail["artifacts"]:  # every study artifact is served too
            url = f"http://127.0.0.1:{port}/artifacts/{names['clitiny/phase-1']}/{artifact['artifact_id']}"
            with urllib.request.urlopen(url) as response:
                assert response.status == 200, artifact["filename"]
        assert any(a["filename"].endswith("_curves.json") for a in artifacts)
        assert all(t["intermediate_values"] for t in detail["trials"])
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_unreachable_storage_and_bad_spec_give_clear_errors(tmp_path):
    (tmp_path / "spec.toml").write_text(SPEC.format(data=tmp_path).replace("size = 4", "size = 5"))
    bad = cli("run", "spec.toml", cwd=tmp_path)
    assert bad.returncode == 2 and "design.size" in bad.stderr and "power of two" in bad.stderr
    (tmp_path / "ok.toml").write_text(SPEC.format(data=tmp_path))
    generate_dataset(NAME, episodes=2, dataset_dir=tmp_path, max_episode_steps=20)  # the data is checked first
    start = time.perf_counter()
    unreachable = cli("run", "ok.toml", "--storage", "postgresql://user:secret@127.0.0.1:9/db", cwd=tmp_path)
    assert unreachable.returncode == 2 and time.perf_counter() - start < 30
    assert "127.0.0.1:9" in unreachable.stderr and "secret" not in unreachable.stderr
    assert "Traceback" not in unreachable.stderr


def test_an_unusable_artifact_store_is_refused_before_the_storage_is_created(tmp_path):
    generate_dataset(NAME, episodes=2, dataset_dir=tmp_path, max_episode_steps=20)
    (tmp_path / "spec.toml").write_text(SPEC.format(data=tmp_path))
    (tmp_path / "blocker").write_text("a file where the artifact folder's parent should be")
    database = tmp_path / "new" / "gcrl_hpo.db"
    result = cli(
        "run", "spec.toml", "--storage", f"sqlite:///{database}", "--artifacts", str(tmp_path / "blocker" / "a"),
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 2, result.stdout + result.stderr
    assert "blocker" in result.stderr and "is not a folder" in result.stderr and "--artifacts" in result.stderr
    assert not database.exists() and not database.parent.exists()


def test_delete_asks_and_then_removes_the_landscape(finished_landscape, tmp_path):
    root, _ = finished_landscape
    copy = tmp_path / "copy"
    shutil.copytree(root / "gcrl-hpo-data", copy / "gcrl-hpo-data")  # the other tests keep theirs
    asked = cli("delete", "clitiny", cwd=copy)  # no terminal to answer on
    assert asked.returncode == 2 and "--yes" in asked.stderr
    assert "clitiny: 2 studies (clitiny/phase-1, clitiny/phase-2), 8 trials" in asked.stdout
    assert json.loads(cli("list", "--json", cwd=copy).stdout)[0]["name"] == "clitiny"  # nothing removed
    removed = cli("delete", "clitiny", "--yes", cwd=copy)
    assert removed.returncode == 0, removed.stderr
    assert "removed landscape clitiny: 2 studies" in removed.stdout
    assert json.loads(cli("list", "--json", cwd=copy).stdout) == []
    assert not any((copy / "gcrl-hpo-data" / "artifacts").iterdir())
