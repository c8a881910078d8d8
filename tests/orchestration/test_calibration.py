"""Calibration: the reference curve is stored as intermediate values, the phases follow from it, failures are clear."""

from __future__ import annotations

import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.phases import CalibrationError, calibrated_phase_steps
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.orchestration.calibration import CURVE_ATTR, calibrate, calibration_study_name, finish_calibration
from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.storage.rdb import open_storage

NAME = "pointmaze-medium-navigate-v0"


def calibrating_spec(dataset_dir, eval_episode_steps: int):
    return spec_from_dict(
        {
            "name": "cal",
            "agent": "gcivl",
            "dataset": NAME,
            "dataset_dir": str(dataset_dir),
            "seeds": 2,
            "design": {"size": 2},
            "phases": {"calibrate": True, "count": 2, "max_steps": 40, "eval_steps": [10, 20, 30, 40]},
            "evaluation": {"episodes_per_task": 1, "max_episode_steps": eval_episode_steps},
            "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
        }
    )


def test_a_real_calibration_with_a_flat_zero_curve_fails_clearly_and_keeps_the_curve(tmp_path):
    generate_dataset(NAME, episodes=3, dataset_dir=tmp_path / "data", max_episode_steps=200)
    spec = calibrating_spec(tmp_path / "data", eval_episode_steps=1)  # one step never reaches a maze goal
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    seen = []
    with pytest.raises(CalibrationError):
        calibrate(spec, storage, lambda step, total, success: seen.append((step, total, success)))
    assert seen == [(10, 40, 0.0), (20, 40, 0.0), (30, 40, 0.0), (40, 40, 0.0)]
    study = optuna.load_study(study_name=calibration_study_name("cal"), storage=storage)
    assert study.user_attrs[CURVE_ATTR] == {"eval_steps": [10, 20, 30, 40], "success": [0.0] * 4}
    assert study.trials[0].state == TrialState.FAIL
    assert study.trials[0].intermediate_values == {10: 0.0, 20: 0.0, 30: 0.0, 40: 0.0}
    with pytest.raises(GcrlHpoError, match="not been calibrated"):
        advance(storage, spec)


def test_a_calibrated_curve_gives_the_phases_the_manager_uses(tmp_path):
    spec = calibrating_spec(tmp_path, eval_episode_steps=10)
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    study = optuna.create_study(study_name=calibration_study_name("cal"), storage=storage, direction="maximize")
    trial = study.ask()
    eval_steps, success = [10, 20, 30, 40], [0.1, 0.5, 0.4, 0.5]
    for step, value in zip(eval_steps, success, strict=True):
        trial.report(value, step)
    steps = finish_calibration(study, trial, spec, eval_steps, success)
    assert steps == calibrated_phase_steps(eval_steps, success, count=2)
    assert calibrate(spec, storage) == steps, "a stored calibration is reused, nothing is trained"
    advance(storage, spec)
    phase1 = optuna.load_study(study_name="cal/phase-1", storage=storage)
    assert phase1.user_attrs["phase_steps"] == steps and phase1.user_attrs["end_step"] == steps[0]
