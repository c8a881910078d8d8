"""A storage written by gcrl-hpo before the layered redesign (commit 0ff40fb; ``tests/fixtures/pre_redesign_storage``)
still reads, analyses to the same tables and resumes with the code of today."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "pre_redesign_storage"
COMPLETE, PARTIAL = "stored-complete", "stored-partial"


@pytest.fixture
def stored(tmp_path) -> Path:
    """A private copy of the fixture (its storage, artifacts and data): the committed files are never written."""
    root = tmp_path / "stored"
    shutil.copytree(FIXTURE, root, ignore=shutil.ignore_patterns("make_fixture.py", "tables"))
    return root


def urls(root: Path) -> tuple[str, str]:
    return f"sqlite:///{root / 'gcrl_hpo.db'}", str(root / "artifacts")


def complete_trials(storage: str, name: str, phase: int) -> dict[int, optuna.trial.FrozenTrial]:
    study = optuna.load_study(study_name=f"{name}/phase-{phase}", storage=storage)
    return {int(t.user_attrs["config_index"]): t for t in study.get_trials() if t.state == TrialState.COMPLETE}


def test_the_stored_landscapes_read_with_their_specs_and_results(stored):
    from gcrl_hpo import load_results
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import list_landscapes, read_landscape

    url, _ = urls(stored)
    storage = open_storage(url, create=False)
    assert {COMPLETE, PARTIAL} <= set(list_landscapes(storage))
    landscape = read_landscape(storage, COMPLETE)
    assert landscape.spec["agent"] == "gcivl" and landscape.spec["seeds"] == 2
    frame = load_results(url, COMPLETE)
    assert len(frame) == 4 * 2 * 2  # configurations × seeds × phases
    assert sorted(frame["phase"].unique()) == [1, 2] and set(frame["seed"]) == {0, 1}
    assert frame["r_dist"].notna().all() and frame["fr_auc"].notna().all()


def test_the_report_of_the_stored_landscape_has_the_tables_that_code_wrote(stored, tmp_path):
    url, artifacts = urls(stored)
    out = tmp_path / "report"
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    script = Path(sys.executable).with_name("gcrl-hpo")
    command = [str(script), "report", COMPLETE, "--storage", url, "--artifacts", artifacts, "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    golden = sorted(p.name for p in (FIXTURE / "tables").glob("*.csv"))
    assert sorted(p.name for p in (out / "tables").glob("*.csv")) == golden
    for name in golden:
        if not (FIXTURE / "tables" / name).read_text().strip():  # a table with no rows (e.g. fANOVA: no success spread)
            assert not (out / "tables" / name).read_text().strip(), name
            continue
        expected = pd.read_csv(FIXTURE / "tables" / name)
        found = pd.read_csv(out / "tables" / name)
        pd.testing.assert_frame_equal(found, expected, check_exact=False, rtol=1e-9, obj=name)


def test_the_partly_trained_landscape_resumes_to_completion_keeping_what_was_stored(stored):
    from gcrl_hpo.landscape.execution import Execution
    from gcrl_hpo.orchestration.manager import load_landscape_spec
    from gcrl_hpo.orchestration.runner import run_landscape
    from gcrl_hpo.storage.rdb import open_storage

    url, artifacts = urls(stored)
    before = complete_trials(url, PARTIAL, 1)
    assert len(before) == 2  # the fixture's state: 2 of 4 configurations trained, 2 waiting

    spec = load_landscape_spec(open_storage(url, create=False), PARTIAL)
    run_landscape(spec, url, artifacts, workers=1, execution=Execution(dataset_dir=str(stored / "data")))
    for phase in (1, 2):
        done = complete_trials(url, PARTIAL, phase)
        assert sorted(done) == [0, 1, 2, 3], f"phase {phase}"
    after = complete_trials(url, PARTIAL, 1)
    for index, trial in before.items():
        assert after[index].number == trial.number and after[index].user_attrs == trial.user_attrs
