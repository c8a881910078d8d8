"""One best trial: gcrl-hpo's rule (highest mean success at the stored rounding, ties by mean R_dist, then config
index) is what Optuna's ``study.best_trial`` answers through gcrl-hpo's storage."""

from __future__ import annotations

import optuna
from optuna.distributions import FloatDistribution

from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr, pick_best, trial_value

# (success per seed, R_dist per seed): configs 0, 1 and 2 all succeed 0.3 on average; 0.2 and 0.4 average to
# 0.30000000000000004 in floating point, which a raw comparison would rank first. Config 1 and 2 tie on R_dist too.
CONFIGS = [
    ([0.2, 0.4], [0.1, 0.1]),
    ([0.3, 0.3], [0.5, 0.5]),
    ([0.3, 0.3], [0.5, 0.5]),
    ([0.1, 0.1], [0.9, 0.9]),
]


def _study(url: str) -> optuna.Study:
    study = optuna.create_study(study_name="ties/phase-1", storage=open_storage(url), direction="maximize")
    for index, (success, r_dist) in enumerate(CONFIGS):
        study.add_trial(
            optuna.trial.create_trial(
                params={"learning_rate": 1e-3},
                distributions={"learning_rate": FloatDistribution(1e-5, 1e-2, log=True)},
                value=trial_value(success),
                user_attrs={TrialAttr.CONFIG_INDEX: index, TrialAttr.SUCCESS: success, TrialAttr.R_DIST: r_dist},
            )
        )
    return study


def test_values_are_stored_as_the_fractions_they_are():
    assert sum([0.2, 0.4]) / 2 != 0.3
    assert trial_value([0.2, 0.4]) == 0.3 == trial_value([0.3, 0.3])


def test_study_best_trial_through_gcrl_hpo_storage_is_the_rules_best(tmp_path):
    url = f"sqlite:///{tmp_path / 'ties.db'}"
    study = _study(url)
    trials = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    # 0.3 for configs 0-2; config 0 has the lower R_dist; configs 1 and 2 tie on it too: the lower index wins.
    assert pick_best(trials).user_attrs[TrialAttr.CONFIG_INDEX] == 1
    assert study.best_trial.user_attrs[TrialAttr.CONFIG_INDEX] == 1
    reloaded = optuna.load_study(study_name="ties/phase-1", storage=open_storage(url, create=False))
    assert reloaded.best_trial.number == 1 and reloaded.best_value == 0.3
    # Optuna's own storage knows nothing of R_dist: the first trial with the highest value.
    plain = optuna.load_study(study_name="ties/phase-1", storage=url)
    assert plain.best_trial.number == 0


def test_a_study_of_other_trials_keeps_optunas_best(tmp_path):
    study = optuna.create_study(storage=open_storage(f"sqlite:///{tmp_path / 'plain.db'}"), direction="maximize")
    study.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=5)
    assert study.best_value == max(t.value for t in study.trials)
