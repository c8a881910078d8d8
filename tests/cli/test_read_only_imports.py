"""The read-only commands load only what they need: no torch and no scipy for --help, status, list and export, and no
pandas but for export; --help not even numpy (each command runs in a fresh interpreter, as a user's would)."""

from __future__ import annotations

import subprocess
import sys

import pytest

PROBE = """
import sys
from typer.testing import CliRunner
from gcrl_hpo.cli.app import app
result = CliRunner().invoke(app, sys.argv[1:])
loaded = [m for m in ("torch", "scipy", "pandas", "sklearn", "matplotlib", "numpy") if m in sys.modules]
print(result.exit_code, ",".join(loaded))
"""


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> str:
    from gcrl_hpo.analysis.synthetic import build_synthetic_landscape

    url = f"sqlite:///{tmp_path_factory.mktemp('read-only') / 'gcrl_hpo.db'}"
    build_synthetic_landscape(
        url, "quickstart", dataset="pointmaze-medium-navigate-v0", n_configs=4, n_phases=2, n_seeds=2
    )
    return url


def loaded_by(*args: str) -> tuple[int, set[str]]:
    out = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    code, _, modules = out.stdout.strip().splitlines()[-1].partition(" ")
    return int(code), set(filter(None, modules.split(",")))


def test_help_status_and_list_load_neither_torch_scipy_nor_pandas(stored, tmp_path):
    assert loaded_by("--help") == (0, set())
    # Optuna itself imports numpy.
    assert loaded_by("status", "--storage", f"sqlite:///{tmp_path / 'missing.db'}") == (2, {"numpy"})
    assert loaded_by("status", "quickstart", "--storage", stored) == (0, {"numpy"})
    assert loaded_by("list", "--storage", stored) == (0, {"numpy"})


def test_export_loads_pandas_but_neither_torch_nor_scipy(stored, tmp_path):
    assert loaded_by("export", "quickstart", "--storage", stored, "--out", str(tmp_path / "r.csv")) == (
        0,
        {"pandas", "numpy"},
    )
