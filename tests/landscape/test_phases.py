"""Phase boundaries: the paper's table, the evaluation grid, and the calibration rule on hand-made curves."""

from __future__ import annotations

import math

import pytest

from gcrl_hpo.data.names import KNOWN_DATASETS
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.phases import (
    PAPER_DATASETS,
    PAPER_PHASE_STEPS,
    CalibrationError,
    PhaseError,
    calibrated_phase_steps,
    paper_eval_steps,
    paper_phase_steps,
    progress_step,
    split_phases,
)
from gcrl_hpo.landscape.spec import PhaseSpec

PAPER_AGENTS = ("gciql", "gcivl", "qrl", "crl")  # the paper's four (its phase table has no HIQL or GCBC row)

STEPS = [1000, 2000, 3000, 4000, 5000]


def test_paper_table_covers_four_agents_by_four_datasets_with_real_names():
    assert set(PAPER_DATASETS.values()) == {
        "antmaze-medium-navigate-v0",
        "antmaze-large-navigate-v0",
        "cube-single-play-v0",
        "scene-play-v0",
    }
    assert set(PAPER_PHASE_STEPS) == {(a, d) for a in PAPER_AGENTS for d in PAPER_DATASETS.values()}
    assert all(dataset in KNOWN_DATASETS for _, dataset in PAPER_PHASE_STEPS)
    assert PAPER_PHASE_STEPS[("crl", "cube-single-play-v0")] == (78879, 157758, 236637, 315517)
    assert PAPER_PHASE_STEPS[("gcivl", "antmaze-large-navigate-v0")] == (10741, 21482, 32223, 42964)
    assert paper_phase_steps("QRL", "scene-play-v0") == (20937, 41875, 62812, 83750)


@pytest.mark.parametrize(("key", "row"), sorted(PAPER_PHASE_STEPS.items()))
def test_every_paper_row_is_the_floor_split_of_some_progress_step(key, row):
    # floor(i T / 4) = p_i  ⇔  T ∈ [4 p_i / i, 4 (p_i + 1) / i); the row is reproducible iff these intervals intersect.
    low = max(4 * p / i for i, p in enumerate(row, 1))
    high = min(4 * (p + 1) / i for i, p in enumerate(row, 1))
    assert low < high and row[-1] <= low < row[-1] + 1
    assert split_phases(low, 4) == list(row)
    assert split_phases((low + high) / 2, 4) == list(row)


def test_paper_phase_steps_names_what_the_table_covers():
    with pytest.raises(PhaseError, match="no entry for agent 'crl' on dataset 'pointmaze-medium-navigate-v0'") as info:
        paper_phase_steps("crl", "pointmaze-medium-navigate-v0")
    assert "crl × cube-single-play-v0" in str(info.value) and "calibrate = true" in str(info.value)
    assert isinstance(info.value, GcrlHpoError)


def test_paper_eval_grid_and_its_scaling():
    assert paper_eval_steps() == [
        1000, 2500, 5000, 7500, 10000, 20000, 30000, 40000, 50000, 75000, 100000,
        150000, 200000, 300000, 400000, 500000, 600000, 700000, 800000, 900000, 1000000,
    ]  # fmt: skip
    assert paper_eval_steps(100_000)[:4] == [100, 250, 500, 750] and paper_eval_steps(100_000)[-1] == 100_000
    # A tiny budget: 2.5 → round(0.25) and friends collapse onto 1; each step is kept once, last is max_steps.
    tiny = paper_eval_steps(400)
    assert tiny[0] == 1 and tiny[-1] == 400 and tiny == sorted(set(tiny))
    with pytest.raises(PhaseError, match="max_steps"):
        paper_eval_steps(0)


def test_monotone_curve_crosses_by_linear_interpolation():
    success = [0.0, 0.5, 0.9, 1.0, 1.0]  # τ = 0.95: last value below is 0.9 at 3000, 1.0 at 4000
    assert progress_step(STEPS, success) == pytest.approx(3500.0)
    assert calibrated_phase_steps(STEPS, success, count=4) == [875, 1750, 2625, 3500]


def test_dip_below_target_after_reaching_it_moves_progress_to_the_last_crossing():
    success = [0.2, 0.96, 0.5, 0.97, 1.0]  # reaches τ = 0.95 near 2000, dips at 3000, crosses again before 4000
    first_crossing = 1000 + (0.95 - 0.2) / (0.96 - 0.2) * 1000
    last_crossing = 3000 + (0.95 - 0.5) / (0.97 - 0.5) * 1000
    assert progress_step(STEPS, success) == pytest.approx(last_crossing)
    assert progress_step(STEPS, success) > first_crossing + 1000
    assert calibrated_phase_steps(STEPS, success, count=2) == [math.floor(last_crossing / 2), math.floor(last_crossing)]


def test_value_exactly_at_target_counts_as_reached():
    # τ = 0.95 · 1.0; the 0.95 at 3000 is not below it, so the last value below is 0.2 at 2000.
    success = [0.0, 0.2, 0.95, 0.96, 1.0]
    assert progress_step(STEPS, success) == pytest.approx(2000 + 0.75 / 0.75 * 1000)


def test_decline_after_a_peak_that_stays_above_target_does_not_move_progress():
    success = [0.0, 1.0, 0.6, 0.6, 0.6]  # τ = 0.57; the curve stays ≥ τ from the crossing in [1000, 2000]
    assert progress_step(STEPS, success) == pytest.approx(1000 + 0.57 * 1000)


def test_curve_above_target_from_the_first_evaluation_gives_the_first_step():
    assert progress_step(STEPS, [0.99, 0.97, 1.0, 0.98, 1.0]) == 1000.0
    assert progress_step([7], [0.5]) == 7.0


def test_threshold_is_relative_to_the_final_value():
    success = [0.0, 0.1, 0.2, 0.3, 0.4]  # τ = 0.5 · 0.4 = 0.2 is reached exactly at 3000
    assert progress_step(STEPS, success, threshold=0.5) == pytest.approx(3000.0)
    assert progress_step(STEPS, success, threshold=1.0) == pytest.approx(5000.0)


def test_flat_zero_curve_has_no_progress_point():
    with pytest.raises(CalibrationError, match="final success is 0") as info:
        calibrated_phase_steps(STEPS, [0.0] * 5)
    assert "[phases] steps" in str(info.value)
    with pytest.raises(CalibrationError):
        progress_step(STEPS, [0.0, 0.4, 0.0, 0.0, 0.0])  # learnt, then collapsed to 0


@pytest.mark.parametrize(
    ("steps", "success", "message"),
    [
        ([], [], "empty"),
        ([1000, 2000], [0.5], "2 evaluation steps but 1 success"),
        ([1000, 1000], [0.5, 0.6], "strictly increasing"),
        ([2000, 1000], [0.5, 0.6], "strictly increasing"),
        ([-1, 1000], [0.5, 0.6], "non-negative integers"),
        ([1000, 2000.5], [0.5, 0.6], "non-negative integers"),
        ([1000, 2000], [float("nan"), 0.6], "finite"),
    ],
)
def test_malformed_curves_are_rejected(steps, success, message):
    with pytest.raises(PhaseError, match=message):
        progress_step(steps, success)


def test_threshold_outside_unit_interval_is_rejected():
    with pytest.raises(PhaseError, match=r"threshold = 1.5: must lie in \(0, 1\]"):
        progress_step(STEPS, [0.1] * 5, threshold=1.5)


def test_split_phases_rounding_and_limits():
    assert split_phases(159090.7, 4) == [39772, 79545, 119318, 159090]  # the paper's CRL antmaze-medium row
    assert split_phases(10.0, 1) == [10]
    assert split_phases(4.0, 4) == [1, 2, 3, 4]
    with pytest.raises(PhaseError, match="too short to split into 4 phases"):
        split_phases(3.9, 4)
    with pytest.raises(PhaseError, match="phase count"):
        split_phases(1000.0, 0)


def test_paper_grid_curve_reproduces_a_paper_row():
    # A curve on the paper's grid whose last crossing of 95 % of the final value is T = 159090.7 (inside [150k, 200k]).
    grid = paper_eval_steps()
    target_t = 159090.7
    a = (0.95 - (target_t - 150_000) / 50_000) / (1 - (target_t - 150_000) / 50_000)  # S(150k) so that T = target_t
    success = [0.0 if t < 150_000 else (a if t == 150_000 else 1.0) for t in grid]
    assert progress_step(grid, success) == pytest.approx(target_t)
    assert calibrated_phase_steps(grid, success) == list(PAPER_PHASE_STEPS[("crl", "antmaze-medium-navigate-v0")])


def test_phase_end_steps_from_a_spec():
    assert PhaseSpec(steps=(10, 20)).end_steps() == [10, 20]
    with pytest.raises(PhaseError, match="not used"):
        PhaseSpec(steps=(10, 20)).end_steps(STEPS, [1.0] * 5)
    calibrated = PhaseSpec(calibrate=True, count=2, max_steps=5000, eval_steps=tuple(STEPS))
    assert calibrated.end_steps(STEPS, [0.0, 0.5, 0.9, 1.0, 1.0]) == [1750, 3500]
    with pytest.raises(PhaseError, match="pass the reference run's curve"):
        calibrated.end_steps()
