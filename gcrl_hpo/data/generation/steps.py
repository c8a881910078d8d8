"""One environment step into an episode's arrays, as every collector records it (OGBench's dataset layout: the
observation before the step, the action, whether the episode ended, and the simulator state before the step)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["record_step"]


def record_step(steps: dict[str, list[Any]], ob: Any, action: Any, done: bool, info: dict[str, Any]) -> None:
    """Append one step to ``steps`` (``observations``, ``actions``, ``terminals``, ``qpos``, ``qvel``)."""
    steps["observations"].append(ob)
    steps["actions"].append(action)
    steps["terminals"].append(np.bool_(done))
    steps["qpos"].append(info["prev_qpos"])
    steps["qvel"].append(info["prev_qvel"])
