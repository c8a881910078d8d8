"""``bench/jax_fidelity.py`` measures each JAX episode's final distance to that episode's own goal."""

from __future__ import annotations

import numpy as np
import ogbench


def test_every_step_info_carries_the_goal_of_its_own_episode(load_bench):
    bench = load_bench("jax_fidelity")
    env = bench.with_goal_in_info(ogbench.make_env_and_datasets("pointmaze-medium-navigate-v0", env_only=True))
    goals = []
    for episode in range(2):
        np.random.seed(episode)
        env.reset(options={"task_id": 1})
        goal = np.array(env.unwrapped.cur_goal_xy)
        infos = [env.step(np.zeros(2))[-1] for _ in range(3)]
        assert all(np.array_equal(info["goal_xy"], goal) for info in infos)
        goals.append(goal)
    # The goal is drawn with noise at every reset: the last episode's goal is not the first one's.
    assert not np.allclose(goals[0], goals[1])
    env.close()
