"""Provenance: what the manager records on a phase study, and what ``--version --verbose`` prints."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import optuna
from factories import tiny_spec

import gcrl_hpo
from gcrl_hpo.landscape.provenance import provenance
from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import read_landscape

ROOT = Path(__file__).resolve().parents[2]


def _head() -> str | None:
    if not (ROOT / ".git").exists():
        return None
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()


def test_provenance_names_the_code_the_libraries_and_the_machine():
    found = provenance("cpu")
    assert found["gcrl_hpo"] == gcrl_hpo.__version__
    assert found["libraries"]["torch"] == metadata.version("torch")
    assert found["libraries"]["optuna"] == optuna.__version__
    assert found["libraries"]["ogbench"] == metadata.version("ogbench")
    head = _head()
    assert (found["git_revision"] or "").removesuffix("+dirty") == (head or "")
    assert found["cpu_count"] >= 1 and found["cpu"] and found["device"] == "cpu"


def test_a_new_phase_study_records_it_and_version_verbose_prints_it(tmp_path, dataset_dir):
    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    spec = tiny_spec(dataset_dir, name="prov")
    advance(open_storage(url), spec)
    (phase,) = read_landscape(open_storage(url, create=False), "prov").phases
    assert phase.provenance["libraries"] == provenance()["libraries"]
    assert phase.provenance["device"] == str(spec.device)
    script = Path(sys.executable).with_name("gcrl-hpo")
    printed = subprocess.run([str(script), "--version", "--verbose"], capture_output=True, text=True, timeout=60)
    assert printed.returncode == 0, printed.stderr
    assert json.loads(printed.stdout)["libraries"] == provenance()["libraries"]
    plain = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=60)
    assert plain.stdout.strip() == f"gcrl-hpo {gcrl_hpo.__version__}"
