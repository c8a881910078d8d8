"""Manipspace data collection (cube, scene, puzzle) with the scripted oracles that ship in the ogbench package.

``play`` datasets follow OGBench's *plan* oracles (keyframe plans with temporally correlated noise); ``noisy`` datasets
follow the *Markov* oracles with per-episode Gaussian action noise and a larger share of uniformly random actions.
Whenever the oracle finishes its sub-task, the environment (in ``data_collection`` mode) draws a new target and the
oracle for that target's task takes over, so one episode chains many sub-tasks.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import ogbench  # noqa: F401  (importing ogbench registers its gymnasium environments)
from ogbench.manipspace.oracles.markov.button_markov import ButtonMarkovOracle
from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle
from ogbench.manipspace.oracles.markov.drawer_markov import DrawerMarkovOracle
from ogbench.manipspace.oracles.markov.window_markov import WindowMarkovOracle
from ogbench.manipspace.oracles.plan.button_plan import ButtonPlanOracle
from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle
from ogbench.manipspace.oracles.plan.drawer_plan import DrawerPlanOracle
from ogbench.manipspace.oracles.plan.window_plan import WindowPlanOracle

from gcrl_hpo.data.generation.steps import record_step
from gcrl_hpo.data.names import DatasetName

PLAN_NOISE = 0.1
PLAN_NOISE_SMOOTHING = 0.5
MARKOV_MIN_NORM = 0.4
MAX_NOISE_SCALE = 0.1
# Per-dimension multipliers of the per-episode noise scale xi for (dx, dy, dz, dyaw, dgripper).
NOISE_DIMENSION_SCALES = np.array([1.0, 1.0, 1.0, 3.0, 10.0])
# Probability of a uniformly random action instead of the oracle's, per (family, dataset type).
RANDOM_ACTION_PROBABILITY = {"play": {}, "noisy": {"cube": 0.1, "scene": 0.1, "puzzle": 0.2}}
# Range of the per-episode probability of stacking the target cube on another one (cube family).
STACK_PROBABILITY_RANGE = {"single": (0.0, 0.0), "double": (0.0, 0.25), "triple": (0.05, 0.35), "quadruple": (0.1, 0.5)}
DEFAULT_STACK_PROBABILITY = 0.5
# Scene: qpos[14:17] is the cube's xyz; a cube that ends up behind the table or wedged at the drawer is a sim glitch.
SCENE_CUBE_QPOS = slice(14, 17)


def scene_episode_healthy(qpos: np.ndarray) -> bool:
    """Whether a scene episode stayed physically sane (``qpos``: ``[T, nq]``).

    Unhealthy: the cube's y ever reaches 0.29, or it is ever at y <= -0.3 with z outside (0.06, 0.08).
    """
    xyz = np.asarray(qpos)[:, SCENE_CUBE_QPOS]
    y, z = xyz[:, 1], xyz[:, 2]
    return not (np.any(y >= 0.29) or np.any((y <= -0.3) & ((z < 0.06) | (z > 0.08))))


def _make_oracles(env: gymnasium.Env, family: str, dataset_type: str) -> dict[str, Any]:
    """The oracle for each ``privileged/target_task`` the environment can ask for."""
    if dataset_type == "play":
        plan = dict(env=env, noise=PLAN_NOISE, noise_smoothing=PLAN_NOISE_SMOOTHING)
        if family == "cube":
            return {"cube": CubePlanOracle(**plan)}
        if family == "scene":
            return {
                "cube": CubePlanOracle(**plan),
                "button": ButtonPlanOracle(**plan),
                "drawer": DrawerPlanOracle(**plan),
                "window": WindowPlanOracle(**plan),
            }
        return {"button": ButtonPlanOracle(gripper_always_closed=True, **plan)}
    markov = dict(env=env, min_norm=MARKOV_MIN_NORM)
    if family == "cube":
        return {"cube": CubeMarkovOracle(**markov)}
    if family == "scene":
        return {
            # max_step=100 as upstream asks; note that CubeMarkovOracle.reset (ogbench 1.2.2) resets it to 200.
            "cube": CubeMarkovOracle(max_step=100, **markov),
            "button": ButtonMarkovOracle(max_step=100, **markov),
            "drawer": DrawerMarkovOracle(**markov),
            "window": WindowMarkovOracle(**markov),
        }
    return {"button": ButtonMarkovOracle(max_step=100, gripper_always_closed=True, **markov)}


class ManipspaceCollector:
    """Collects cube/scene/puzzle episodes with OGBench's oracles; one instance per generation run.

    Randomness: the stacking probability, noise scale, random-action coin flips, random actions and action noise come
    from ``rng``; the oracles' plans come from the global ``np.random``, which the caller seeds; the initial scene and
    the new targets come from ``env.np_random``, seeded by the first ``reset``.
    """

    def __init__(self, dataset: DatasetName, episode_steps: int, seed: int, rng: np.random.Generator):
        if dataset.family not in ("cube", "scene", "puzzle") or dataset.dataset_type not in ("play", "noisy"):
            raise ValueError(f"ManipspaceCollector collects cube/scene/puzzle play/noisy data, not {dataset.name}")
        self.env = gymnasium.make(
            dataset.env_name, terminate_at_goal=False, mode="data_collection", max_episode_steps=episode_steps
        )
        self._family = dataset.family
        self._size = dataset.size
        self._noisy = dataset.dataset_type == "noisy"
        self._p_random_action = RANDOM_ACTION_PROBABILITY[dataset.dataset_type].get(dataset.family, 0.0)
        self._oracles = _make_oracles(self.env, dataset.family, dataset.dataset_type)
        self._has_buttons = hasattr(self.env.unwrapped, "_cur_button_states")
        self._action_dim = int(self.env.action_space.shape[0])
        self._rng = rng
        self._reset_seed: int | None = seed

    def _stack_probability(self) -> float:
        if self._family != "cube":
            return DEFAULT_STACK_PROBABILITY
        low, high = STACK_PROBABILITY_RANGE[self._size]
        return float(self._rng.uniform(low, high)) if high > low else low

    def collect(self) -> dict[str, list[np.ndarray]] | None:
        """One episode as per-step lists, or ``None`` if a scene episode failed the health check (discard it).

        Keys: ``observations``, ``actions``, ``terminals``, ``qpos``, ``qvel`` and, for scene and puzzle,
        ``button_states``. ``observations[t]`` is the state *before* ``actions[t]``.
        """
        ob, info = self.env.reset(seed=self._reset_seed)
        self._reset_seed = None
        p_stack = self._stack_probability()
        noise_std = self._rng.uniform(0.0, MAX_NOISE_SCALE) * NOISE_DIMENSION_SCALES if self._noisy else None
        agent = self._oracles[info["privileged/target_task"]]
        agent.reset(ob, info)

        keys = ["observations", "actions", "terminals", "qpos", "qvel"]
        if self._has_buttons:
            keys.append("button_states")
        steps: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        done = False
        while not done:
            if self._p_random_action > 0 and self._rng.random() < self._p_random_action:
                action = self._rng.uniform(-1.0, 1.0, size=self._action_dim)
            else:
                action = np.array(agent.select_action(ob, info), dtype=np.float64)
                if noise_std is not None:
                    action = action + self._rng.normal(0.0, noise_std)
            action = np.clip(action, -1.0, 1.0)
            next_ob, _, terminated, truncated, info = self.env.step(action)
            done = bool(terminated or truncated)
            record_step(steps, ob, action, done, info)
            if self._has_buttons:
                steps["button_states"].append(info["prev_button_states"])
            ob = next_ob
            if agent.done:
                agent_ob, info = self.env.unwrapped.set_new_target(p_stack=p_stack)
                agent = self._oracles[info["privileged/target_task"]]
                agent.reset(agent_ob, info)

        if self._family == "scene" and not scene_episode_healthy(np.stack(steps["qpos"])):
            return None
        return steps

    def close(self) -> None:
        self.env.close()
