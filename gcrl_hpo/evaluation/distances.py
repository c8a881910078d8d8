"""R_dist and the goal distance d of each OGBench environment family (definitions in :mod:`gcrl_hpo.evaluation`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["BUTTON_DISTANCE", "MAZE_FAMILIES", "goal_distance_fn", "normalized_distance_return"]

BUTTON_DISTANCE = 0.1
"""Metres of scene goal distance counted for each button not in its target state."""

MAZE_FAMILIES = ("pointmaze", "antmaze", "humanoidmaze")


def normalized_distance_return(distances: Sequence[float] | np.ndarray) -> float:
    """R_dist of one episode from its goal distances ``[d_0, d_1, …, d_T]`` (``d_0`` at reset, then one per step).

    Returns ``mean_{t=1..T} clip(1 − d_t / d_0, 0, 1)``, or 1.0 when ``d_0 == 0``.

    Raises:
        ValueError: fewer than two distances (an episode has at least one step).
    """
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 1 or d.shape[0] < 2:
        raise ValueError(f"need [d_0, d_1, ..., d_T] with T >= 1, got shape {d.shape}")
    d0 = d[0]
    if d0 <= 0.0:
        return 1.0
    return float(np.clip(1.0 - d[1:] / d0, 0.0, 1.0).mean())


def goal_distance_fn(family: str, env: Any) -> Callable[[], float]:
    """A function returning the current goal distance d of ``env`` (the *unwrapped* OGBench env) for ``family``.

    See the module docstring for the definitions. Reads OGBench 1.2.2 internals (``_data``, ``_model``, target mocap
    ids, target button states); the simulator model must exist (it does once the env has been reset).
    """
    if family == "antsoccer":
        return lambda: float(np.linalg.norm(np.asarray(env.get_agent_ball_xy()[1]) - np.asarray(env.cur_goal_xy)))
    if family in MAZE_FAMILIES:
        return lambda: float(np.linalg.norm(np.asarray(env.get_xy())[:2] - np.asarray(env.cur_goal_xy)))
    if family in ("cube", "scene"):

        def cube_distances() -> np.ndarray:
            data, model = env._data, env._model
            out = np.empty(env._num_cubes)
            for i in range(env._num_cubes):
                adr = model.joint(f"object_joint_{i}").qposadr[0]
                out[i] = np.linalg.norm(data.qpos[adr : adr + 3] - data.mocap_pos[env._cube_target_mocap_ids[i]])
            return out

        if family == "cube":
            return lambda: float(cube_distances().mean())

        def scene_distance() -> float:
            data, model = env._data, env._model
            drawer = data.qpos[model.joint("drawer_slide").qposadr[0]]
            window = data.qpos[model.joint("window_slide").qposadr[0]]
            wrong_buttons = int(np.sum(np.asarray(env._cur_button_states) != np.asarray(env._target_button_states)))
            return float(
                cube_distances().sum()
                + abs(drawer - env._target_drawer_pos)
                + abs(window - env._target_window_pos)
                + BUTTON_DISTANCE * wrong_buttons
            )

        return scene_distance
    if family == "puzzle":
        return lambda: float(np.sum(np.asarray(env._cur_button_states) != np.asarray(env._target_button_states)))
    raise ValueError(f"no goal distance defined for environment family {family!r}")
