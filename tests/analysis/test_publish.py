"""What optuna-dashboard shows of a landscape: the objective's name and each phase study's note (written by the manager
when the phase completes, refreshed by ``gcrl-hpo report``), read back through the dashboard's own HTTP API."""

from __future__ import annotations

import json
import threading
import urllib.request
import warnings
from wsgiref.simple_server import WSGIRequestHandler, make_server

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.analysis.publish import phase_note, publish_landscape, write_phase_note
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.orchestration.manager import try_complete_phase
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr, study_name, trial_value
from gcrl_hpo.storage.trial_ids import storage_trial_id

# success[phase, config, seed]: phase 1 seed means (0.7, 0.3, 0.6, 0.1) → best config 0; phase 2 (0.4, 0.8, 0.7, 0.4).
SUCCESS = np.array(
    [
        [[0.8, 0.6], [0.2, 0.4], [0.6, 0.6], [0.0, 0.2]],
        [[0.4, 0.4], [0.9, 0.7], [0.8, 0.6], [0.5, 0.3]],
    ]
)


class _Quiet(WSGIRequestHandler):
    def log_message(self, *args: object) -> None:  # no request log on stderr
        pass


@pytest.fixture()
def served(tmp_path):
    """A landscape whose phase 2 waits for its last configuration, and optuna-dashboard serving its storage."""
    from optuna_dashboard import wsgi

    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    storage = open_storage(url)
    build_synthetic_landscape(storage, "dash", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, completed=[4, 3])
    server = make_server("127.0.0.1", 0, wsgi(storage), handler_class=_Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()

    def api(path: str) -> dict:
        with urllib.request.urlopen(f"http://127.0.0.1:{server.server_port}{path}", timeout=10) as response:
            return json.load(response)

    def detail(name: str) -> dict:
        ids = {s["study_name"]: s["study_id"] for s in api("/api/studies")["study_summaries"]}
        return api(f"/api/studies/{ids[name]}")

    try:
        yield storage, tmp_path, detail
    finally:
        server.shutdown()
        server.server_close()


def _finish_last_config(storage) -> optuna.Study:
    """Complete phase 2's WAITING configuration 3 as a worker would, then let the manager complete the phase."""
    study = optuna.load_study(study_name=study_name("dash", 2), storage=storage)
    (waiting,) = study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
    values = [float(v) for v in SUCCESS[1, 3]]
    storage.set_trial_state_values(storage_trial_id(waiting), TrialState.RUNNING)
    attrs = {
        TrialAttr.SUCCESS: values,
        TrialAttr.R_DIST: [0.5, 0.4],
        TrialAttr.DIVERGED: [False, False],
        TrialAttr.DIVERGED_AT: [None, None],
        TrialAttr.STEPS: [500_000, 500_000],
        TrialAttr.TRAIN_SECONDS: [1.0, 1.0],
        TrialAttr.EVAL_SECONDS: [1.0, 1.0],
        TrialAttr.CHECKPOINTS: [],
    }
    for key, value in attrs.items():
        storage.set_trial_user_attr(storage_trial_id(waiting), key, value)
    storage.set_trial_state_values(storage_trial_id(waiting), TrialState.COMPLETE, [trial_value(values)])
    best = try_complete_phase(study, 4, on_complete=write_phase_note)  # the callback `run` hands the manager
    assert best is not None and best.user_attrs[TrialAttr.CONFIG_INDEX] == 1
    return study


def test_the_completed_phase_has_a_named_objective_and_its_note(served):
    storage, _, detail = served
    running = detail("dash/phase-2")
    assert running["objective_names"] == ["success"]  # named when the study was created
    assert running["note"]["body"] == ""  # no note while the phase runs
    _finish_last_config(storage)
    note = detail("dash/phase-2")["note"]
    assert note["version"] == 1
    body = note["body"]
    assert body.startswith("## dash: phase 2 of 2\n")
    assert "4/4 configurations complete (phase complete)" in body
    # phase 2 continues phase 1's best: configuration 0 (seed means 0.7, 0.3, 0.6, 0.1), trial 0
    assert "continues, seed by seed, trial 0 (configuration 0) of phase 1" in body
    # seed means 0.4, 0.8, 0.7, 0.4: ρ0.9 = 1/4 (≥ 0.72), ρ0.8 = 1/2 (≥ 0.64), max 0.8, mean 0.575
    assert "ρ0.9 = 0.250, ρ0.8 = 0.500, max success = 0.800, mean success = 0.575" in body
    rows = [line for line in body.splitlines() if line.startswith("| ") and not line.startswith("| config")]
    assert len(rows) == 4
    starred = [line for line in rows if "★" in line]
    assert len(starred) == 1 and starred[0].startswith("| 1 |") and "| 0.80 |" in starred[0]
    assert "No figures attached yet" in body


def test_report_refreshes_the_notes_with_the_attached_figures(served):
    storage, root, detail = served
    _finish_last_config(storage)
    store = open_artifact_store(str(root / "artifacts"))
    figure = root / "landscape_dash.png"
    figure.write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a note that cannot be written would warn
        assert publish_landscape(storage, store, "dash", [figure]) == ["dash/phase-1", "dash/phase-2"]
    for phase in (1, 2):
        shown = detail(f"dash/phase-{phase}")
        assert shown["objective_names"] == ["success"]
        assert "Figures attached to this study (Artifacts): `landscape_dash.png`." in shown["note"]["body"]
    first = detail("dash/phase-1")["note"]["body"]
    assert "Lineage: every configuration trains from scratch" in first
    assert "ρ0.9 = 0.250, ρ0.8 = 0.500, max success = 0.700, mean success = 0.425" in first  # 0.7 0.3 0.6 0.1
    study = optuna.load_study(study_name=study_name("dash", 1), storage=storage)
    assert phase_note(study) == first  # the note is the storage's view, nothing else
