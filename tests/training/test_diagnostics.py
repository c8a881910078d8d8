"""Extraction diagnostics of trained members (gcrl_hpo.training.diagnostics): the metrics on the probe, wiring into a
landscape."""

from __future__ import annotations

import hashlib
import io
import math
from pathlib import Path

import numpy as np
import optuna
import pytest
import torch
from optuna.trial import TrialState

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.agents.params import ParamSpec
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.metrics.awr_concentration import awr_concentration
from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES
from gcrl_hpo.metrics.goal_discrimination import future_random_separation, mean_reciprocal_rank, random_mrr
from gcrl_hpo.storage.raw_arrays import diagnostics_npz_bytes, json_diagnostics, read_diagnostics_npz
from gcrl_hpo.training.checkpoint import read_member_checkpoint
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches, maze_xy_dims
from gcrl_hpo.training.diagnostics import compute_diagnostics

SAMPLING = GoalSamplingConfig()


class DistanceAgent(Agent):
    """A = −c_m ‖g − s'‖ + b_m, member m's parameters being (c_m, b_m): the agent interface with an explicit A."""

    name = "distance"

    def specs(self) -> list[ParamSpec]:
        return [ParamSpec("value/scale", (1,), init="ones"), ParamSpec("value/bias", (1,), init="zeros")]

    @torch.no_grad()
    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        distance = torch.linalg.vector_norm(goals - next_observations, dim=-1)
        return -params["value/scale"] * distance + params["value/bias"]

    @torch.no_grad()
    def goal_score(self, params, observations, goals) -> torch.Tensor:
        return -params["value/scale"] * torch.linalg.vector_norm(goals - observations, dim=-1)


def distance_agent(obs_dim: int) -> DistanceAgent:
    return DistanceAgent(AgentConfig(), obs_dim, 2)


def member_params(*rows: tuple[float, float]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float32)


# ---------------------------------------------------------------------------------------------------------------------
# The metrics


def test_matched_future_goals_outscore_random_ones_for_a_distance_advantage(paper_probe):
    agent = distance_agent(3)
    result = compute_diagnostics(agent, member_params((1.0, 0.0), (-1.0, 0.0)), paper_probe, [1.0, 1.0])
    assert paper_probe.num_anchors == 2560 and paper_probe.num_negatives == 255
    fr_auc, mrr = (float(result.scalars[name][0]) for name in ("fr_auc", "mrr"))
    # On its own (far-shifted) trajectory g⁺ is nearer to s' than almost every random state.
    assert fr_auc > 0.85 and mrr > 5 * random_mrr(255) and result.scalars["gap"][0] > 10
    # The reversed advantage ranks them the other way.
    assert result.scalars["fr_auc"][1] < 0.15 and result.scalars["gap"][1] == pytest.approx(
        -result.scalars["gap"][0], rel=1e-5
    )
    assert result.evaluated.all() and result.oracle_advantage is not None


def test_diagnostics_are_the_extraction_functions_on_the_brute_force_advantages(separated):
    probe = DiagnosticBatches.build(
        separated, SAMPLING, batch_size=64, num_batches=3, num_negatives=31, negatives="random"
    )
    agent, params, alpha = distance_agent(3), member_params((0.3, 0.5), (2.0, -1.0)), np.array([2.0, 0.5])
    result = compute_diagnostics(agent, params, probe, alpha, w_max=20.0, chunk=777)
    states = separated.observations.astype(np.float64)
    s_next = states[probe.anchor_index + 1]
    goals = states[probe.goal_index]  # [N, K + 1, d]
    for m, (scale, bias) in enumerate(params.tolist()):
        adv = -scale * np.linalg.norm(goals - s_next[:, None], axis=-1) + bias  # [N, K + 1]
        for batch in range(3):
            block = adv[batch * 64 : (batch + 1) * 64]
            fr = future_random_separation(block[:, 0], block[:, 1:])
            conc = awr_concentration(block[:, 0], alpha[m], 20.0)
            expected = {
                "fr_auc": fr.fr_auc,
                "gap": fr.gap,
                "mrr": mean_reciprocal_rank(block[:, 0], block[:, 1:]),
                "ess": conc.ess,
                "top5": conc.top5,
                "saturation": conc.saturation,
            }
            for name, value in expected.items():
                assert result.per_batch[name][m, batch] == pytest.approx(value, rel=1e-4, abs=1e-5), name
        np.testing.assert_allclose(result.adv_matched[m], adv[:, 0], rtol=1e-5, atol=1e-4)
        for name in DIAGNOSTIC_NAMES:
            assert result.scalars[name][m] == pytest.approx(result.per_batch[name][m].mean())


def test_a_goal_blind_constant_advantage_gives_the_hand_computed_values(separated):
    probe = DiagnosticBatches.build(separated, SAMPLING, batch_size=256, num_batches=2)
    # Member 0: A = 0 (equal weights, all 256 candidates tied); member 1: A = 10, exp(10) > w_max (all saturated).
    result = compute_diagnostics(distance_agent(3), member_params((0.0, 0.0), (0.0, 10.0)), probe, [1.0, 1.0])
    for m in (0, 1):
        assert result.scalars["fr_auc"][m] == 0.0  # ties are not wins (strict ΔA > 0)
        assert result.scalars["gap"][m] == 0.0
        assert result.scalars["mrr"][m] == pytest.approx(1 / (1 + 255 / 2))  # the average rank of 256 tied goals
        assert result.scalars["ess"][m] == pytest.approx(1.0)
        assert result.scalars["top5"][m] == pytest.approx(13 / 256)  # ⌈0.05 · 256⌉ = 13 equal weights
    assert result.scalars["saturation"][0] == 0.0 and result.scalars["saturation"][1] == 1.0


@pytest.fixture(scope="module")
def gcivl_setup(separated):
    config = AgentConfig(actor_hidden=(16, 16), value_hidden=(16, 16))
    agent = make_agent("gcivl", config, separated.obs_dim, separated.action_dim)
    params = agent.layout.init([0, 1, 2])
    probe = DiagnosticBatches.build(
        separated, agent.config.sampling, batch_size=64, num_batches=2, num_negatives=63, negatives="random"
    )
    return agent, params, probe


def test_a_real_agent_gives_shapes_and_values_in_range(gcivl_setup):
    agent, params, probe = gcivl_setup
    result = compute_diagnostics(agent, params, probe, [0.5, 3.0, 10.0])
    for name in DIAGNOSTIC_NAMES:
        assert result.scalars[name].shape == (3,) and result.per_batch[name].shape == (3, 2)
        assert np.isfinite(result.scalars[name]).all()
    assert ((0 <= result.scalars["fr_auc"]) & (result.scalars["fr_auc"] <= 1)).all()
    assert ((0 < result.scalars["mrr"]) & (result.scalars["mrr"] <= 1)).all()
    assert ((0 < result.scalars["ess"]) & (result.scalars["ess"] <= 1 + 1e-12)).all()
    assert ((math.ceil(0.05 * 64) / 64 - 1e-12 <= result.scalars["top5"]) & (result.scalars["top5"] <= 1)).all()
    assert ((0 <= result.scalars["saturation"]) & (result.scalars["saturation"] <= 1)).all()
    for array in (result.adv_matched, result.matched_rank, result.fr_win_rate, result.fr_mean_delta):
        assert array.shape == (3, 128) and array.dtype == np.float32 and np.isfinite(array).all()
    assert ((1 <= result.matched_rank) & (result.matched_rank <= 64)).all()
    assert result.oracle_advantage is None  # no xy given


def test_a_member_gets_the_same_diagnostics_alone_as_in_a_batch(gcivl_setup):
    agent, params, probe = gcivl_setup
    together = compute_diagnostics(agent, params, probe, [0.5, 3.0, 10.0])
    alone = compute_diagnostics(agent, params[1:2], probe, [3.0], chunk=1000)
    for name in DIAGNOSTIC_NAMES:
        assert alone.scalars[name][0] == pytest.approx(together.scalars[name][1], rel=1e-5, abs=1e-6)
    np.testing.assert_allclose(alone.adv_matched[0], together.adv_matched[1], rtol=1e-5, atol=1e-6)
    picked = together.select([1])
    assert picked.num_members == 1 and picked.temperatures.tolist() == [3.0]


def test_diverged_members_get_nan_and_do_not_disturb_the_others(gcivl_setup):
    agent, params, probe = gcivl_setup
    broken = params.clone()
    broken[1] = float("nan")
    result = compute_diagnostics(agent, broken, probe, [0.5, 3.0, 10.0], active=torch.tensor([True, False, True]))
    healthy = compute_diagnostics(agent, params, probe, [0.5, 3.0, 10.0])
    assert result.evaluated.tolist() == [True, False, True]
    for name in DIAGNOSTIC_NAMES:
        assert math.isnan(result.scalars[name][1]) and np.isnan(result.per_batch[name][1]).all()
        np.testing.assert_allclose(result.scalars[name][[0, 2]], healthy.scalars[name][[0, 2]], rtol=1e-6)
    assert np.isnan(result.adv_matched[1]).all()
    # A member that is active but whose advantages are not finite is reported as not evaluated either.
    unflagged = compute_diagnostics(agent, broken, probe, [0.5, 3.0, 10.0])
    assert unflagged.evaluated.tolist() == [True, False, True] and math.isnan(unflagged.scalars["ess"][1])
    assert json_diagnostics(result.per_member())["ess"][1] is None


def test_the_raw_arrays_round_trip_through_an_npz_without_pickle(paper_probe):
    result = compute_diagnostics(distance_agent(3), member_params((1.0, 0.0), (0.5, 0.2)), paper_probe, [1.0, 2.0])
    arrays = result.arrays(seeds=[0, 1])
    blob = diagnostics_npz_bytes(arrays)
    assert len(blob) < 200_000
    back = read_diagnostics_npz(blob)
    assert set(back) == set(arrays)
    for name, array in arrays.items():
        np.testing.assert_array_equal(back[name], array)
    assert back["adv_matched"].shape == (2, 2560) and back["oracle_advantage"].shape == (2560,)
    assert str(back["fingerprint"]) == paper_probe.fingerprint and back["seeds"].tolist() == [0, 1]
    buffer = io.BytesIO()
    np.savez(buffer, x=np.zeros(2))
    with pytest.raises(ValueError, match="format"):
        read_diagnostics_npz(buffer.getvalue())


# ---------------------------------------------------------------------------------------------------------------------
# A landscape stores them


def test_a_tiny_landscape_stores_per_seed_diagnostics_and_a_verified_raw_array_artifact(tmp_path):
    from gcrl_hpo.data.generation import generate_dataset
    from gcrl_hpo.landscape.spec import spec_from_dict
    from gcrl_hpo.orchestration.runner import run_landscape
    from gcrl_hpo.storage.artifacts import download_bytes, open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import TrialAttr, diagnostics_filename, trial_record

    name = "pointmaze-medium-navigate-v0"
    dataset_dir = tmp_path / "data"
    generate_dataset(name, episodes=3, dataset_dir=dataset_dir, max_episode_steps=200)
    spec = spec_from_dict(
        {
            "name": "diag",
            "agent": "gcivl",
            "dataset": name,
            "dataset_dir": str(dataset_dir),
            "seeds": 2,
            "design": {"size": 2},
            "phases": {"steps": [10]},
            "evaluation": {"episodes_per_task": 1, "max_episode_steps": 30},
            "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
            "worker": {"members_per_worker": 4},
        }
    )
    storage_url = f"sqlite:///{tmp_path / 'storage' / 'gcrl_hpo.db'}"
    artifacts = str(tmp_path / "storage" / "artifacts")
    run_landscape(spec, storage_url, artifacts, workers=1)
    storage, store = open_storage(storage_url), open_artifact_store(artifacts)
    trials = optuna.load_study(study_name=spec.study_name(1), storage=storage).get_trials()
    assert len(trials) == 2 and all(t.state == TrialState.COMPLETE for t in trials)
    for trial in trials:
        diagnostics = trial.user_attrs[TrialAttr.DIAGNOSTICS]
        assert set(diagnostics) == {*DIAGNOSTIC_NAMES, "train_ess", "train_ess_256"}
        assert all(len(values) == spec.seeds and all(v is not None for v in values) for values in diagnostics.values())
        ref = trial.user_attrs[TrialAttr.DIAGNOSTICS_ARTIFACT]
        blob = download_bytes(store, ref["artifact_id"], ref["sha256"])  # refuses a wrong sha256
        assert hashlib.sha256(blob).hexdigest() == ref["sha256"]
        arrays = read_diagnostics_npz(blob)
        assert arrays["seeds"].tolist() == trial.user_attrs[TrialAttr.SEEDS]
        assert arrays["adv_matched"].shape == (spec.seeds, 2560) and arrays["oracle_advantage"].shape == (2560,)
        # a new spec's probe: the paper's cross-goal negatives, K = B − 1
        assert (str(arrays["negatives"]), int(arrays["num_negatives"])) == ("cross", 255)
        np.testing.assert_allclose(arrays["ess"], diagnostics["ess"])
        np.testing.assert_allclose(arrays["awr_temperature"], [trial.params["awr_temperature"]] * spec.seeds)
        # training-time ESS: of the last training minibatch's advantages (B = 16), with the member's α
        assert arrays["train_advantage"].shape == (spec.seeds, 16)
        alpha = trial.params["awr_temperature"]
        expected = [awr_concentration(row, alpha).ess for row in arrays["train_advantage"].astype(np.float64)]
        np.testing.assert_allclose(diagnostics["train_ess"], expected, rtol=1e-6)
        np.testing.assert_allclose(diagnostics["train_ess_256"], expected, rtol=1e-6)  # B = 16 ≤ 256: all of it
        assert 1 / 16 <= min(expected) and max(expected) <= 1
        record = trial_record(trial)
        assert record.diagnostics_artifact == ref and record.diagnostics["mrr"] == tuple(diagnostics["mrr"])
        names = [meta.filename for meta in optuna.artifacts.get_all_artifact_meta(trial, storage=storage)]
        assert diagnostics_filename(spec.name, 1, trial.user_attrs[TrialAttr.CONFIG_INDEX]) in names
    # The stored numbers are those of the stored checkpoint: recompute seed 1 of the first trial from it.
    trial = trials[0]
    ref = next(r for r in trial.user_attrs[TrialAttr.CHECKPOINTS] if r["seed"] == 1)
    checkpoint = read_member_checkpoint(download_bytes(store, ref["artifact_id"], ref["sha256"]))
    from gcrl_hpo.data.loading import load_offline_data
    from gcrl_hpo.orchestration.phase_job import build_agent

    data = load_offline_data(name, dataset_dir, download=False)
    agent = build_agent(spec, data)
    probe = DiagnosticBatches.build(data.val, agent.config.sampling, xy_dims=maze_xy_dims(data.name))
    again = compute_diagnostics(agent, checkpoint.tensors["params"][None], probe, [checkpoint.member.awr_temperature])
    for name_ in DIAGNOSTIC_NAMES:
        assert again.scalars[name_][0] == pytest.approx(trial.user_attrs[TrialAttr.DIAGNOSTICS][name_][1], rel=1e-5)


def test_the_artifact_name_follows_the_checkpoint_names():
    from gcrl_hpo.storage.schema import checkpoint_filename, diagnostics_filename

    assert diagnostics_filename("tiny", 2, 7) == "tiny_phase-2_config-7_diagnostics.npz"
    assert Path(checkpoint_filename("tiny", 2, 7, 0)).stem.startswith("tiny_phase-2_config-7")


def test_training_time_ess_at_full_size_and_on_the_first_256_samples():
    from types import SimpleNamespace

    from gcrl_hpo.orchestration.phase_job import _training_time_ess

    rng = np.random.default_rng(3)
    adv = rng.normal(size=(3, 1024))
    adv[0, 256:] += 2.0  # the first 256 samples differ from the rest: the subset's ESS is not the full one
    trainer = SimpleNamespace(
        last_actor_advantages=torch.from_numpy(adv),
        state=SimpleNamespace(active=torch.tensor([True, True, False])),
        temperatures=torch.tensor([3.0, 0.5, 1.0]),
    )
    stored, full, subset = _training_time_ess(trainer, 100.0)
    for m, alpha in ((0, 3.0), (1, 0.5)):
        weights = np.minimum(np.exp(alpha * adv[m]), 100.0)
        assert full[m] == pytest.approx(weights.sum() ** 2 / (1024 * np.sum(weights**2)))
        first = weights[:256]
        assert subset[m] == pytest.approx(first.sum() ** 2 / (256 * np.sum(first**2)))
    assert abs(full[0] - subset[0]) > 0.05
    assert np.isnan(full[2]) and np.isnan(subset[2]) and np.isnan(stored[2]).all()  # a diverged member


class TwoLevelAgent(DistanceAgent):
    """A hierarchical :class:`DistanceAgent`: the high level's A_h(s, t, g) = c_m (‖g − s‖ − ‖g − t‖)."""

    name = "two-level"
    hierarchical = True

    @torch.no_grad()
    def high_advantage(self, params, observations, targets, goals) -> torch.Tensor:
        far = torch.linalg.vector_norm(goals - observations, dim=-1) - torch.linalg.vector_norm(goals - targets, dim=-1)
        return params["value/scale"] * far


def test_hiql_level_diagnostics_weigh_the_subgoal_and_target_advantages_with_each_level_s_alpha(separated):
    probe = DiagnosticBatches.build(separated, SAMPLING, batch_size=64, num_batches=3)
    agent = TwoLevelAgent(AgentConfig(subgoal_steps=7), 3, 2)
    params = member_params((0.3, 0.5), (2.0, -1.0), (1.0, 0.0))
    alpha, low, high = np.array([2.0, 0.5, 1.0]), np.array([1.0, 4.0, 0.0]), np.array([3.0, 0.25, 8.0])
    result = compute_diagnostics(agent, params, probe, alpha, w_max=20.0, chunk=50, active=[True, True, False],
                                 level_temperatures={"low": low, "high": high})  # fmt: skip
    states = separated.observations.astype(np.float64)
    i, matched = probe.anchor_index, probe.goal_index[:, 0]
    last_valid = (i // 100) * 100 + 98  # episodes of 100 states, the last one invalid
    assert np.array_equal(probe.trajectory_end, last_valid)
    subgoal, target = np.minimum(i + 7, last_valid), np.minimum(i + 7, matched)
    s, g = states[i], states[matched]
    for m, (scale, bias) in enumerate(params.tolist()[:2]):
        adv_low = -scale * np.linalg.norm(states[subgoal] - states[i + 1], axis=-1) + bias
        adv_high = scale * (np.linalg.norm(g - s, axis=-1) - np.linalg.norm(g - states[target], axis=-1))
        for batch in range(3):
            span = slice(batch * 64, (batch + 1) * 64)
            for level, adv, temperature in (("low", adv_low, low[m]), ("high", adv_high, high[m])):
                conc = awr_concentration(adv[span], temperature, 20.0)
                for key, value in (("ess", conc.ess), ("top5", conc.top5), ("saturation", conc.saturation)):
                    got = result.per_batch[f"{level}_{key}"][m, batch]
                    assert got == pytest.approx(value, rel=1e-4, abs=1e-6), (level, key, m)
    assert all(np.isnan(result.scalars[name][2]) for name in result.scalars)  # the inactive member
    assert set(result.per_member()) == {*DIAGNOSTIC_NAMES, "low_ess", "low_top5", "low_saturation", "high_ess",
                                        "high_top5", "high_saturation"}  # fmt: skip
    # a flat agent's result has none of them
    flat = compute_diagnostics(distance_agent(3), params, probe, alpha, w_max=20.0)
    assert set(flat.per_member()) == set(DIAGNOSTIC_NAMES)
