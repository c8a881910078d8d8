"""Phase calibration: the paper's 95 %-of-final, last-intersection rule on a reference learning curve.

The agent's default configuration (the spec's ``agent_config`` learning rate and AWR temperature) trains with the
landscape's seeds as batched members up to ``phases.max_steps``, and is evaluated at every step of the evaluation grid
(``phases.eval_steps``, default the paper's grid scaled to ``max_steps``). The seed-mean success curve is interpolated
linearly; 100 % progress is the last step at which it reaches ``threshold`` × its final value, split into ``count``
equal phases (:func:`~gcrl_hpo.landscape.phases.calibrated_phase_steps`).

The curve is stored as the intermediate values of one trial of the study ``<landscape>/calibration`` (so it shows in
optuna-dashboard), and the resulting end steps as that study's ``phase_steps`` user attribute, which the manager
reads. An interrupted (or failed) calibration starts again from step 0 when re-run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import optuna
from optuna.trial import TrialState

from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.phases import CalibrationError, calibrated_phase_steps, paper_eval_steps
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.phase_job import build_agent, member_data_seed
from gcrl_hpo.storage.schema import StudyAttr
from gcrl_hpo.training.train import Member, MemberTrainer

CALIBRATION_SUFFIX = "calibration"
CURVE_ATTR = "calibration_curve"


def calibration_study_name(landscape: str) -> str:
    return f"{landscape}/{CALIBRATION_SUFFIX}"


def stored_phase_steps(storage: Any, landscape: str) -> list[int] | None:
    """The calibrated end steps of ``landscape``, or ``None`` if it has not been calibrated."""
    try:
        study = optuna.load_study(study_name=calibration_study_name(landscape), storage=storage)
    except KeyError:
        return None
    steps = study.user_attrs.get(StudyAttr.PHASE_STEPS)
    return [int(s) for s in steps] if steps else None


def calibrate(
    spec: LandscapeSpec, storage: Any, on_progress: Callable[[int, int, float], None] | None = None
) -> list[int]:
    """Calibrate ``spec``'s phases (or return the stored result); ``on_progress(step, max_steps, success)``."""
    existing = stored_phase_steps(storage, spec.name)
    if existing is not None:
        return existing
    phases = spec.phases
    eval_steps = list(phases.eval_steps) if phases.eval_steps else paper_eval_steps(phases.max_steps)
    data = load_offline_data(spec.dataset, spec.dataset_dir)
    agent = build_agent(spec, data)
    config = agent.config
    members = [
        Member(seed, member_data_seed(seed, 0), config.learning_rate, config.awr_temperature)
        for seed in range(spec.seeds)
    ]
    trainer = MemberTrainer(
        agent, data.train, members, device=spec.device, compile=spec.worker.compile, precision=spec.precision
    )
    study = optuna.create_study(
        study_name=calibration_study_name(spec.name), storage=storage, direction="maximize", load_if_exists=True
    )
    trial = study.ask()
    trial.set_user_attr("learning_rate", config.learning_rate)
    trial.set_user_attr("awr_temperature", config.awr_temperature)
    success: list[float] = []
    done = 0
    with RolloutEvaluator(
        spec.dataset,
        max_episode_steps=spec.evaluation.max_episode_steps,
        policy_dtype=spec.evaluation.torch_policy_dtype,
    ) as evaluator:
        for step in eval_steps:
            trainer.train(step - done)
            done = step
            result = evaluator.evaluate(
                agent,
                trainer.state.params,
                episodes_per_task=spec.evaluation.episodes_per_task,
                seed=spec.evaluation.eval_seed,
                active=trainer.state.active,
            )
            value = float(result.success.mean())
            success.append(value)
            trial.report(value, step)
            if on_progress is not None:
                on_progress(step, phases.max_steps, value)
    return finish_calibration(study, trial, spec, eval_steps, success)


def finish_calibration(
    study: optuna.Study, trial: optuna.Trial, spec: LandscapeSpec, eval_steps: list[int], success: list[float]
) -> list[int]:
    """Store the curve, compute the phases from it and store them; a curve that cannot be calibrated (e.g. flat
    zero) fails the trial, keeps the curve for inspection and raises :class:`CalibrationError`."""
    study.set_user_attr(CURVE_ATTR, {"eval_steps": list(eval_steps), "success": list(success)})
    try:
        steps = calibrated_phase_steps(eval_steps, success, count=spec.phases.count, threshold=spec.phases.threshold)
    except CalibrationError:
        study.tell(trial, state=TrialState.FAIL)
        raise
    study.tell(trial, success[-1])
    study.set_user_attr(StudyAttr.PHASE_STEPS, steps)
    return steps
