"""The 3-axis quickstart (η, α, expectile) and the tuning quickstart as a user runs them, at CI size."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest

from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.landscape.design import landscape_design
from gcrl_hpo.landscape.spec import load_spec
from gcrl_hpo.storage.schema import TrialAttr

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

NAME = "pointmaze-medium-navigate-v0"
STUDIES = Path(__file__).resolve().parents[2] / "studies"


def cli(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    env.pop("GCRL_HPO_STORAGE", None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)


def small_copy(source: str, root: Path, **changes) -> Path:
    """The study file at CI size: its axes, agent and tables as shipped; fewer steps, configurations and episodes."""
    text = (STUDIES / source).read_text()
    data = tomllib.loads(text)
    data["dataset_dir"] = str(root / "data")
    data["phases"] = {"steps": changes.pop("steps", [5, 10])}
    data["evaluation"] = {"episodes_per_task": 1, "eval_seed": 0, "max_episode_steps": 20}
    data["agent_config"] = {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16}
    data["diagnostics"] = {"batches": 1, "batch_size": 16, "negative_goals": "cross"}
    for key, value in changes.items():
        data[key] = value
    path = root / source
    path.write_text(_toml(data))
    return path


def _toml(data: dict, prefix: str = "") -> str:
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines = [f"{k} = {_value(v)}" for k, v in scalars.items()]
    out = ("\n".join(lines) + "\n") if lines else ""
    for key, table in tables.items():
        name = f"{prefix}{key}"
        body = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if body or not table:
            out += f"\n[{name}]\n" + "".join(f"{k} = {_value(v)}\n" for k, v in body.items())
        out += _toml({k: v for k, v in table.items() if isinstance(v, dict)}, f"{name}.")
    return out


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return repr(value)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    directory = tmp_path_factory.mktemp("axes-cli")
    generate_dataset(NAME, episodes=2, dataset_dir=directory / "data", max_episode_steps=100)
    return directory


def test_the_three_axis_quickstart_runs_reports_and_draws_a_chosen_slice(root):
    path = small_copy("quickstart-3axis.toml", root, design={"size": 8, "sobol_seed": 0})
    spec = load_spec(path)
    assert spec.search_space.names == ("learning_rate", "awr_temperature", "expectile")
    result = cli("run", str(path), cwd=root)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "expectile" in result.stdout  # the landscape table shows the third axis
    url = f"sqlite:///{root / 'gcrl-hpo-data' / 'gcrl_hpo.db'}"
    design = landscape_design(spec)
    for phase in (1, 2):  # the same 3-D design in every phase, each configuration once
        study = optuna.load_study(study_name=spec.study_name(phase), storage=url)
        done = {int(t.user_attrs[TrialAttr.CONFIG_INDEX]): t.params for t in study.trials if t.state.name == "COMPLETE"}
        assert done == {p.index: pytest.approx(p.params) for p in design}
    out = root / "report"
    result = cli("report", spec.name, "--out", str(out), "--axes", "learning_rate,expectile", cwd=root)
    assert result.returncode == 0, result.stderr[-3000:]
    index = (out / "index.md").read_text()
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert any("landscape" in name for name in figures), figures
    assert "2-D slice through" in index and "of the 3-axis landscape" in index
    assert "held at each phase's best configuration" in index  # α is held, and the report says so
    assert "(the two most important by fANOVA)" not in index  # the slice was chosen, not defaulted
    result = cli("report", spec.name, "--out", str(root / "bad"), "--axes", "learning_rate,discount", cwd=root)
    assert result.returncode != 0 and "discount" in result.stderr


def test_the_tuning_quickstart_tunes_with_halving_from_the_command_line(root):
    path = small_copy(
        "quickstart-tune.toml",
        root,
        steps=[5, 10],
        tuning={"sampler": "tpe", "trials": 4, "promotion": "halving", "reduction": 2, "sampler_seed": 0},
        worker={"members_per_worker": 4},
    )
    spec = load_spec(path)
    result = cli("tune", str(path), "--storage", f"sqlite:///{root / 'tune.db'}", cwd=root)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "proposed trials [0, 1]" in result.stdout and "tuning study quickstart-tune complete" in result.stdout
    url = f"sqlite:///{root / 'tune.db'}"
    phase2 = optuna.load_study(study_name=spec.study_name(2), storage=url)
    assert len([t for t in phase2.trials if t.state.name == "COMPLETE"]) == 2  # ⌈4 / 2⌉
    status = cli("status", spec.name, "--storage", url, cwd=root)
    assert status.returncode == 0, status.stderr[-3000:]
    assert "4/4" in status.stdout and "2/2" in status.stdout  # each phase against its own budget, not design.size
    refused = cli("run", str(path), "--storage", url, cwd=root)
    assert refused.returncode != 0 and "gcrl-hpo tune" in refused.stderr
    landscape = cli("tune", str(STUDIES / "quickstart.toml"), cwd=root)
    assert landscape.returncode != 0 and "[tuning]" in landscape.stderr
