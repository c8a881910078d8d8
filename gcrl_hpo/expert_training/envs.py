"""The ant's directional locomotion task (OGBench's ``online-ant-xy``), one environment per member stream.

``online-ant-v0`` (OGBench's ant: restricted joint ranges, 10 Hz control, a 1000-step time limit, terminated when the
torso height leaves [0.2, 1.0]) wrapped in OGBench's ``GymXYWrapper``: the observation is the ant's state without xy
(27) followed by a unit direction z (2), the reward is the xy displacement along z, and z is redrawn every
``resample_interval`` steps.

``GymXYWrapper`` draws z from the *global* ``np.random`` (at ``reset`` and at every ``resample_interval``-th step);
every :class:`AntDirectionEnv` keeps a private copy of that state and swaps it in around exactly those calls (a swap
costs ~0.1 ms, as much as an ant step, so the other steps go straight through), so each member's directions come from
its own stream and no other code's draws move them (or are moved by them).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

ENV_ID = "online-ant-v0"
#: OGBench resamples the ant's direction every 100 steps (``make_online_env`` for ``online-ant-xy-v0``).
RESAMPLE_INTERVAL = 100
#: ``online-ant-v0``'s registered time limit.
MAX_EPISODE_STEPS = 1000


class PrivateGlobalNumpy:
    """A private state of the global ``np.random``, swapped in for the duration of :meth:`active`."""

    def __init__(self, seed: int):
        self._state = np.random.RandomState(seed).get_state()

    @contextmanager
    def active(self) -> Iterator[None]:
        saved = np.random.get_state()
        np.random.set_state(self._state)
        try:
            yield
        finally:
            self._state = np.random.get_state()
            np.random.set_state(saved)


class AntDirectionEnv:
    """One ``online-ant-v0`` + ``GymXYWrapper`` environment with its own random streams.

    Args:
        seed_sequence: derives the first ``reset`` seed (the ant's initial-state noise, ``env.np_random``) and the
            private global-numpy stream (the directions).
        resample_interval: steps between direction draws.
        max_episode_steps: time limit (truncation, not termination).
    """

    observation_dim = 29
    action_dim = 8

    def __init__(
        self,
        seed_sequence: np.random.SeedSequence,
        resample_interval: int = RESAMPLE_INTERVAL,
        max_episode_steps: int = MAX_EPISODE_STEPS,
    ):
        import gymnasium
        import ogbench.online_locomotion  # noqa: F401  (registers online-ant-v0)
        from ogbench.online_locomotion.wrappers import GymXYWrapper

        reset_seed, direction_seed = (int(s) for s in seed_sequence.generate_state(2))
        self._directions = PrivateGlobalNumpy(direction_seed)
        with self._directions.active():
            self.env = GymXYWrapper(
                gymnasium.make(ENV_ID, max_episode_steps=max_episode_steps, disable_env_checker=True),
                resample_interval=resample_interval,
            )
        self._reset_seed: int | None = reset_seed

    def reset(self) -> np.ndarray:
        """Start an episode; the observation ``[29]``."""
        with self._directions.active():
            ob, _ = self.env.reset(seed=self._reset_seed)
        self._reset_seed = None
        return ob

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """``(next observation, reward, terminated, truncated)``."""
        if (self.env.num_steps + 1) % self.env.resample_interval == 0:  # the wrapper draws a new direction
            with self._directions.active():
                ob, reward, terminated, truncated, _ = self.env.step(action)
        else:
            ob, reward, terminated, truncated, _ = self.env.step(action)
        return ob, float(reward), bool(terminated), bool(truncated)

    def close(self) -> None:
        self.env.close()
