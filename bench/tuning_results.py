"""Where ``bench_tuning.py`` stores the grid and each tuner, and what it reads back: the storage URLs, the recorded
wall seconds (``wall.json``), and the summaries of the grid's and of a tuner's stored phases."""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def tuner_stem(args: argparse.Namespace, seed: int) -> str:
    """The tuner's storage file stem: its settings (sampler, trials, reduction, batch) and seed, so runs with other
    tuner settings never reuse each other's storage."""
    return f"tune-{args.sampler}-t{args.trials}-r{args.reduction}-b{args.batch_configs}-s{seed}"


def storage_urls(folder: Path, stem: str) -> tuple[str, str]:
    """The SQLite URL and the artifacts folder of the storage ``stem`` in ``folder``."""
    return f"sqlite:///{(folder / f'{stem}.db').resolve()}", str((folder / f"{stem}-artifacts").resolve())


def load_wall(folder: Path) -> dict:
    """The wall seconds recorded in ``folder``'s ``wall.json`` (``{}`` when there is none)."""
    path = folder / "wall.json"
    return json.loads(path.read_text()) if path.exists() else {}


def is_complete(storage: str, landscape: str) -> bool:
    """Whether ``landscape`` is stored complete in ``storage`` (False when the storage or the landscape is missing)."""
    from gcrl_hpo.orchestration.manager import landscape_complete
    from gcrl_hpo.storage.rdb import StorageMissingError, open_storage

    try:
        return landscape_complete(open_storage(storage, create=False), landscape)
    except (StorageMissingError, KeyError):
        return False


# --- the metric -------------------------------------------------------------------------------------------------


def _phases(storage: str, landscape: str) -> list:
    import optuna

    from gcrl_hpo.storage.rdb import open_storage

    rdb = open_storage(storage, create=False)
    studies = []
    phase = 1
    while True:
        try:
            studies.append(optuna.load_study(study_name=f"{landscape}/phase-{phase}", storage=rdb))
        except KeyError:
            return studies
        phase += 1


#: The two criteria: seed-mean success (the trial value) and seed-mean R_dist (the ranking's tie-breaker).
METRICS = ("success", "r_dist")


def _seeds_of(trial, metric: str) -> list[float]:
    return [float(v) for v in trial.user_attrs[metric]]


def score(trial, metric: str) -> float:
    return statistics.fmean(_seeds_of(trial, metric))


def _seed_sd(trial, metric: str) -> float:
    values = _seeds_of(trial, metric)
    return statistics.stdev(values) if len(values) > 1 else 0.0


def _best(trials: list, metric: str):
    """The landscape's own best (``pick_best``: success, ties by R_dist, config index) for success; for R_dist the
    highest mean R_dist (ties by success, then config index)."""
    from gcrl_hpo.orchestration.manager import pick_best
    from gcrl_hpo.storage.schema import TrialAttr

    if metric == "success":
        return pick_best(trials)
    return min(trials, key=lambda t: (-score(t, "r_dist"), -float(t.value), int(t.user_attrs[TrialAttr.CONFIG_INDEX])))


def _complete_trials(study) -> list:
    from optuna.trial import TrialState

    return [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]


def grid_summary(folder: Path) -> dict:
    from gcrl_hpo.storage.schema import StudyAttr, TrialAttr

    studies = _phases(storage_urls(folder, "grid")[0], "bench-grid")
    last = studies[-1]
    trials = _complete_trials(last)
    seeds = len(trials[0].user_attrs[TrialAttr.SEEDS])
    out = {
        "total_member_steps": 16 * seeds * int(last.user_attrs[StudyAttr.END_STEP]),
        "phases": [
            sorted((int(t.user_attrs[TrialAttr.CONFIG_INDEX]), t) for t in _complete_trials(s)) for s in studies
        ],
    }
    for metric in METRICS:
        best = _best(trials, metric)
        out[metric] = {
            "value": score(best, metric),
            "sd": _seed_sd(best, metric),
            "config": int(best.user_attrs[TrialAttr.CONFIG_INDEX]),
            "params": dict(best.params),
        }
    return out


def tuner_summary(
    args: argparse.Namespace, folder: Path, seed: int, metric: str, target: float, grid_total: int
) -> dict | None:
    """Walk the tuner's COMPLETE trials in completion order, adding their member-steps; the fraction of the grid's
    member-steps at the first last-phase trial whose ``metric`` reaches ``target``."""
    from gcrl_hpo.orchestration.manager import pick_best
    from gcrl_hpo.storage.schema import StudyAttr, TrialAttr

    stem = tuner_stem(args, seed)
    storage = storage_urls(folder, stem)[0]
    if not (folder / f"{stem}.db").exists() or not is_complete(storage, f"bench-tune-s{seed}"):
        return None
    studies = _phases(storage, f"bench-tune-s{seed}")
    rows = []  # (datetime_complete, phase, trial, member-steps)
    for phase, study in enumerate(studies, start=1):
        length = int(study.user_attrs[StudyAttr.END_STEP]) - int(study.user_attrs[StudyAttr.START_STEP])
        for trial in _complete_trials(study):
            rows.append((trial.datetime_complete, phase, trial, len(trial.user_attrs[TrialAttr.SEEDS]) * length))
    rows.sort(key=lambda row: (row[0], row[1], row[2].number))
    used = 0
    reach = None
    for _, phase, trial, cost in rows:
        used += cost
        if reach is None and phase == len(studies) and score(trial, metric) >= target - 1e-12:
            reach = used / grid_total
    incumbent = pick_best(_complete_trials(studies[-1]))  # the tuner's own answer, whatever the criterion
    return {
        "seed": seed,
        "reached": reach is not None,
        "fraction_at_reach": reach,
        "total_fraction": used / grid_total,
        "incumbent_value": score(incumbent, metric),
        "incumbent_sd": _seed_sd(incumbent, metric),
        "incumbent_params": dict(incumbent.params),
        "trials_per_phase": [len(_complete_trials(s)) for s in studies],
    }
