"""``gcrl-hpo tune``: proposals, promotion rules, lineage, resume after a kill, two tuners on one PostgreSQL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import optuna
import pytest
import torch
from optuna.trial import TrialState

from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.spec import SpecError, spec_from_dict
from gcrl_hpo.orchestration.events import TrialsProposed
from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.orchestration.phase_job import run_phase_job
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.orchestration.tuning import DUPLICATE_OF, SURPLUS, tune
from gcrl_hpo.orchestration.worker import trial_point
from gcrl_hpo.storage.artifacts import download_bytes, open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr
from gcrl_hpo.training.checkpoint import read_member_checkpoint

NAME = "pointmaze-medium-navigate-v0"


def tuning_dict(dataset_dir: Path, tuning: dict, name="tune", steps=(10, 20), members=4, space=None) -> dict:
    return {
        "name": name,
        "agent": "gcivl",
        "dataset": NAME,
        "dataset_dir": str(dataset_dir),
        "seeds": 2,
        "phases": {"steps": list(steps)},
        "evaluation": {"episodes_per_task": 1, "max_episode_steps": 20},
        "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
        "worker": {"members_per_worker": members},
        "search_space": space if space is not None else {"expectile": {"low": 0.6, "high": 0.95}},
        "tuning": tuning,
    }


def phase_trials(url: str, spec, phase: int) -> list:
    return optuna.load_study(study_name=spec.study_name(phase), storage=url).get_trials(deepcopy=False)


def complete(trials) -> dict[int, optuna.trial.FrozenTrial]:
    return {int(t.user_attrs[TrialAttr.CONFIG_INDEX]): t for t in trials if t.state == TrialState.COMPLETE}


def ranking_key(trial) -> tuple:
    """The promotion order, transcribed: mean success, then mean R_dist (both descending), then config index."""
    r_dist = trial.user_attrs[TrialAttr.R_DIST]
    return (-trial.value, -sum(r_dist) / len(r_dist), int(trial.user_attrs[TrialAttr.CONFIG_INDEX]))


def test_tuning_spec_fields_and_errors(dataset_dir):
    spec = spec_from_dict(tuning_dict(dataset_dir, {"sampler": "tpe", "trials": 10, "reduction": 3}, steps=(5, 6, 7)))
    assert [spec.tuning.phase_size(p) for p in (1, 2, 3)] == [10, 4, 2]  # ⌈10/3⌉ = 4, ⌈4/3⌉ = 2
    best = spec_from_dict(tuning_dict(dataset_dir, {"trials": 10, "promotion": "best"}, steps=(5, 6, 7)))
    assert [best.tuning.phase_size(p) for p in (1, 2, 3)] == [10, 10, 10]
    assert spec_from_dict(spec.to_dict()) == spec and spec.to_dict()["tuning"]["sampler"] == "tpe"
    with pytest.raises(SpecError, match=r"tuning\.sampler.*tpe, gp, cmaes, random, sobol"):
        spec_from_dict(tuning_dict(dataset_dir, {"sampler": "bayes"}))
    with pytest.raises(SpecError, match=r"tuning\.promotion"):
        spec_from_dict(tuning_dict(dataset_dir, {"promotion": "top"}))
    with pytest.raises(SpecError, match=r"tuning\.reduction"):
        spec_from_dict(tuning_dict(dataset_dir, {"reduction": 1}))
    with pytest.raises(SpecError, match=r"tuning.*trails"):
        spec_from_dict(tuning_dict(dataset_dir, {"trails": 4}))
    # A width axis over several phases needs each configuration to continue its own checkpoints: halving only.
    width = {"value_width": {"low": 8, "high": 16, "type": "int", "step": 8}}
    assert spec_from_dict(tuning_dict(dataset_dir, {"promotion": "halving"}, space=width)).tuning is not None
    with pytest.raises(SpecError, match="halving"):
        spec_from_dict(tuning_dict(dataset_dir, {"promotion": "best"}, space=width))


def test_run_and_advance_refuse_a_tuning_spec(tmp_path, dataset_dir):
    spec = spec_from_dict(tuning_dict(dataset_dir, {"trials": 2}))
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    with pytest.raises(GcrlHpoError, match="gcrl-hpo tune"):
        run_landscape(spec, url, str(tmp_path / "artifacts"))
    with pytest.raises(GcrlHpoError, match="tuning study"):
        advance(open_storage(url), spec)


def test_halving_keeps_the_top_configurations_each_continuing_its_own_checkpoints(tmp_path, dataset_dir):
    spec = spec_from_dict(tuning_dict(dataset_dir, {"sampler": "tpe", "trials": 4, "reduction": 3}))
    url, artifacts = f"sqlite:///{tmp_path / 'db.sqlite'}", str(tmp_path / "artifacts")
    events: list[dict] = []
    tune(spec, url, artifacts, on_event=events.append)
    proposed = [e.trials for e in events if isinstance(e, TrialsProposed)]
    assert proposed == [[0, 1], [2, 3]]  # batches of members_per_worker / seeds = 2 configurations
    first = complete(phase_trials(url, spec, 1))
    assert sorted(first) == [0, 1, 2, 3]
    assert len({tuple(sorted(t.params.items())) for t in first.values()}) == 4
    assert all(set(t.params) == {"learning_rate", "awr_temperature", "expectile"} for t in first.values())
    chosen = [int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in sorted(first.values(), key=ranking_key)[:2]]
    second = complete(phase_trials(url, spec, 2))
    assert sorted(second) == sorted(chosen)  # ⌈4 / 3⌉ = 2 promoted, keeping their config index
    store = open_artifact_store(artifacts)
    data = load_offline_data(NAME, str(dataset_dir))
    for index, trial in second.items():
        lineage = trial.user_attrs[TrialAttr.START_FROM]
        assert (lineage["from_phase"], lineage["trial_number"]) == (1, first[index].number)
        assert lineage["checkpoints"] == first[index].user_attrs[TrialAttr.CHECKPOINTS]
        assert trial.params == first[index].params and trial.user_attrs[TrialAttr.STEPS] == [20, 20]
    # Each continued its own checkpoints: retraining phase 2 from them reproduces it, from the other's does not.
    study = optuna.load_study(study_name=spec.study_name(2), storage=url)
    assert StudyAttr.LINEAGE not in study.user_attrs or not study.user_attrs[StudyAttr.LINEAGE]
    index, other = chosen

    def own_start(config: int) -> dict:
        refs = first[config].user_attrs[TrialAttr.CHECKPOINTS]
        return {
            int(r["seed"]): read_member_checkpoint(download_bytes(store, r["artifact_id"], r["sha256"])) for r in refs
        }

    point = trial_point(spec, second[index], {})
    with RolloutEvaluator(NAME, max_episode_steps=20) as evaluator:
        runs = {
            start: run_phase_job(spec, data, 2, [point], 10, 20, [own_start(start)], evaluator).configs[0]
            for start in (index, other)
        }
    stored = second[index].user_attrs[TrialAttr.CHECKPOINTS][0]
    stored_params = read_member_checkpoint(download_bytes(store, stored["artifact_id"], stored["sha256"])).tensors
    own = read_member_checkpoint(runs[index].checkpoints[0]).tensors
    foreign = read_member_checkpoint(runs[other].checkpoints[0]).tensors
    assert torch.equal(own["params"], stored_params["params"])
    assert not torch.equal(foreign["params"], stored_params["params"])


def test_the_best_rule_proposes_new_configurations_from_the_best_trial(tmp_path, dataset_dir):
    spec = spec_from_dict(tuning_dict(dataset_dir, {"sampler": "random", "trials": 4, "promotion": "best"}))
    url, artifacts = f"sqlite:///{tmp_path / 'db.sqlite'}", str(tmp_path / "artifacts")
    tune(spec, url, artifacts)
    first, second = complete(phase_trials(url, spec, 1)), complete(phase_trials(url, spec, 2))
    assert len(first) == len(second) == 4
    best = min(first.values(), key=ranking_key)
    lineage = optuna.load_study(study_name=spec.study_name(2), storage=url).user_attrs[StudyAttr.LINEAGE]
    assert (lineage["from_phase"], lineage["trial_number"]) == (1, best.number)
    first_params = {tuple(sorted(t.params.items())) for t in first.values()}
    assert not first_params & {tuple(sorted(t.params.items())) for t in second.values()}  # new proposals
    assert sorted(second) == sorted(t.number for t in second.values())  # config index = trial number
    # A lone tuner is reproducible: the same spec in a fresh storage proposes the same configurations.
    again = f"sqlite:///{tmp_path / 'again.sqlite'}"
    tune(spec, again, str(tmp_path / "again"))
    assert [t.params for t in phase_trials(again, spec, 1)] == [t.params for t in phase_trials(url, spec, 1)]


TUNER = textwrap.dedent(
    """
    import json, sys
    from gcrl_hpo.landscape.spec import spec_from_dict
    from gcrl_hpo.orchestration.stopping import stop_on_signals
    from gcrl_hpo.orchestration.tuning import tune
    spec = spec_from_dict(json.loads(sys.argv[1]))
    def on_event(event):
        if type(event).__name__ in ("TrialsProposed", "TrialsClaimed"):
            print(type(event).__name__, flush=True)
    with stop_on_signals():
        tune(spec, sys.argv[2], sys.argv[3], on_event=on_event, heartbeat_interval=1, grace_period=3)
    """
)


def start_tuner(spec_dict: dict, url: str, artifacts: str) -> subprocess.Popen:
    import json

    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, "-c", TUNER, json.dumps(spec_dict), url, artifacts],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def test_a_killed_tuner_resumes_from_the_storage_training_each_configuration_once(tmp_path, dataset_dir):
    spec_dict = tuning_dict(dataset_dir, {"sampler": "tpe", "trials": 4}, steps=(1200, 1220))
    spec = spec_from_dict(spec_dict)
    url, artifacts = f"sqlite:///{tmp_path / 'db.sqlite'}", str(tmp_path / "artifacts")
    process = start_tuner(spec_dict, url, artifacts)
    try:
        assert process.stdout.readline().strip() == "TrialsProposed"
        time.sleep(0.5)
        process.send_signal(signal.SIGKILL)  # no release: its trials must come back through their heartbeats
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    held = [t for t in phase_trials(url, spec, 1) if t.state == TrialState.RUNNING]
    assert len(held) == 2
    time.sleep(4)  # past the grace period
    tune(spec, url, artifacts, heartbeat_interval=1, grace_period=3)
    trials = phase_trials(url, spec, 1)
    first = complete(trials)
    # The killed trials (configurations 0, 1) failed and were retried as trials 2, 3; the next proposals are 4, 5.
    assert sorted(first) == [0, 1, 4, 5] and len(trials) == 6
    for trial in held:
        retry = first[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])]
        assert retry.params == trial.params and retry.number != trial.number
        assert optuna.load_study(study_name=spec.study_name(1), storage=url).trials[trial.number].state.name == "FAIL"
    assert len(complete(phase_trials(url, spec, 2))) == 2


def test_two_tuners_on_postgresql_never_train_the_same_configuration_twice(tmp_path, dataset_dir, fresh_postgres_url):
    # The same random sampler seed in both: concurrent batches may draw the same stream, and must not train it twice.
    spec_dict = tuning_dict(dataset_dir, {"sampler": "random", "trials": 6}, steps=(10,), members=2)
    spec = spec_from_dict(spec_dict)
    artifacts = str(tmp_path / "artifacts")
    open_storage(fresh_postgres_url)  # the schema, before two processes race to create it
    tuners = [start_tuner(spec_dict, fresh_postgres_url, artifacts) for _ in range(2)]
    for tuner in tuners:
        _, stderr = tuner.communicate(timeout=300)
        assert tuner.returncode == 0, stderr[-2000:]
    trials = phase_trials(fresh_postgres_url, spec, 1)
    done = complete(trials)
    assert len(done) == 6
    live_params = [tuple(sorted(t.params.items())) for t in trials if t.state == TrialState.COMPLETE]
    assert len(set(live_params)) == len(live_params)  # never the same configuration twice
    for trial in trials:
        if trial.state == TrialState.PRUNED:
            assert DUPLICATE_OF in trial.user_attrs or SURPLUS in trial.user_attrs
        else:
            assert trial.state == TrialState.COMPLETE


@pytest.mark.parametrize("sampler", ["tpe", "gp"])
@pytest.mark.parametrize(("trials", "startup"), [(4, 2), (8, 4), (20, 10), (40, 10)])
def test_model_based_samplers_start_from_half_the_budget_at_most_ten_random_configurations(sampler, trials, startup):
    """TPE and GP propose from their model once max(2, min(10, trials // 2)) trials are COMPLETE, not Optuna's 10:
    with one fewer, their relative (joint) proposal is empty, i.e. the configuration is drawn at random."""
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    from gcrl_hpo.landscape.spec import TuningSpec
    from gcrl_hpo.orchestration.tuning import make_sampler

    space = {"learning_rate": FloatDistribution(1e-5, 1e-2, log=True), "awr_temperature": FloatDistribution(0, 20)}
    for done, model_based in ((startup - 1, False), (startup, True)):
        chosen = make_sampler(TuningSpec(sampler=sampler, trials=trials), seed=0)
        study = optuna.create_study(sampler=chosen, direction="maximize")
        for i in range(done):
            params = {"learning_rate": 1e-4 * (i + 1), "awr_temperature": 2.0 * i}
            study.add_trial(create_trial(params=params, distributions=space, value=0.1 * i))
        study.ask()
        assert bool(chosen.sample_relative(study, study.trials[-1], space)) is model_based, (done, startup)
