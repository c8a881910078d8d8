"""The diagnostics' fixed probe (gcrl_hpo.training.diagnostic_probe): validation batches, matched goals, negatives,
the maze oracle."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.data.sampler import validation_batches
from gcrl_hpo.metrics.rank_stability import euclidean_progress_oracle
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches, maze_xy_dims

SAMPLING = GoalSamplingConfig()


def test_the_probe_is_validation_batches_with_future_matched_goals_and_valid_random_negatives(separated):
    probe = DiagnosticBatches.build(
        separated, SAMPLING, batch_size=32, num_batches=3, num_negatives=15, seed=4, negatives="random"
    )
    assert (probe.num_anchors, probe.num_negatives, probe.goal_index.shape) == (96, 15, (96, 16))
    future = dataclasses.replace(SAMPLING, actor_p_curgoal=0.0, actor_p_trajgoal=1.0, actor_p_randomgoal=0.0)
    reference = validation_batches(separated, future, batch_size=32, num_batches=3, seed=4)
    torch.testing.assert_close(probe.observations, reference["observations"].reshape(96, -1), rtol=0, atol=0)
    torch.testing.assert_close(probe.actions, reference["actions"].reshape(96, -1), rtol=0, atol=0)
    torch.testing.assert_close(probe.next_observations, reference["next_observations"].reshape(96, -1), rtol=0, atol=0)
    torch.testing.assert_close(probe.matched_goals, reference["actor_goals"].reshape(96, -1), rtol=0, atol=0)
    # g⁺ is a later state of the anchor's own trajectory; negatives are valid states of the split.
    i, matched = probe.anchor_index, probe.goal_index[:, 0]
    assert np.all(matched >= i) and np.all(matched <= separated.trajectory_end[i])
    assert np.isin(probe.goal_index[:, 1:], separated.valid_indices).all()
    # The same probe for every member and configuration (a fixed seed), another one for another seed.
    again = DiagnosticBatches.build(separated, SAMPLING, 32, 3, 15, seed=4, negatives="random")
    assert again.fingerprint == probe.fingerprint
    assert DiagnosticBatches.build(separated, SAMPLING, 32, 3, 15, seed=5, negatives="random").fingerprint != (
        probe.fingerprint
    )
    # Every (anchor, candidate) maps to its distinct pair.
    np.testing.assert_array_equal(probe.pair_anchor[probe.pair_inverse], np.broadcast_to(i[:, None], (96, 16)))
    np.testing.assert_array_equal(probe.pair_goal[probe.pair_inverse], probe.goal_index)


def test_cross_negatives_are_the_other_anchors_matched_goals_of_the_batch(separated):
    probe = DiagnosticBatches.build(separated, SAMPLING, batch_size=8, num_batches=2)  # the default: "cross"
    assert probe.negatives == "cross" and probe.num_negatives == 7
    matched = probe.goal_index[:, 0].reshape(2, 8)
    for n in range(16):
        m, i = divmod(n, 8)
        np.testing.assert_array_equal(probe.goal_index[n, 1:], np.delete(matched[m], i))


def test_oracle_is_the_euclidean_progress_on_the_xy_of_mazes_only(paper_probe):
    xy = [
        x[:, :2].numpy() for x in (paper_probe.observations, paper_probe.next_observations, paper_probe.matched_goals)
    ]
    np.testing.assert_allclose(paper_probe.oracle_advantage, euclidean_progress_oracle(*xy))
    assert maze_xy_dims("pointmaze-medium-navigate-v0") == 2 and maze_xy_dims("antmaze-large-navigate-v0") == 2
    assert maze_xy_dims("cube-single-play-v0") is None and maze_xy_dims("visual-antmaze-medium-navigate-v0") is None
    assert maze_xy_dims("antsoccer-arena-navigate-v0") is None
