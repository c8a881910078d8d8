"""OGBench's goal relabelling probabilities (``GCDataset``, spec §5, §6) as a validated config: what the batch sampler
(:mod:`gcrl_hpo.data.sampler`) draws goals with. It imports no torch, so a spec can be read without it."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["GoalSamplingConfig"]

_PROB_TOL = 1e-6


@dataclass(frozen=True)
class GoalSamplingConfig:
    """Goal relabelling probabilities of OGBench's ``GCDataset`` (spec §5, §6).

    Defaults are GCIVL's and GCIQL's. ``GoalSamplingConfig(**dataclasses.asdict(c))`` round-trips, also through JSON.

    Attributes:
        value_p_curgoal: ``p_cur`` of the value goal ``g_v``: probability that ``j_v = i``.
        value_p_trajgoal: ``p_traj`` of ``g_v``: probability of a future state of ``i``'s trajectory.
        value_p_randomgoal: ``p_rand`` of ``g_v``: probability of a uniformly random valid state.
        value_geom_sample: trajectory goals of ``g_v`` at a geometric offset ``k ~ Geom(1 − γ)`` (else uniform).
        actor_p_curgoal: ``p_cur`` of the actor goal ``g_π``.
        actor_p_trajgoal: ``p_traj`` of ``g_π``.
        actor_p_randomgoal: ``p_rand`` of ``g_π``.
        actor_geom_sample: geometric trajectory goals for ``g_π``.
        discount: ``γ`` in (0, 1), the geometric offset's parameter.
        gc_negative: rewards ``r = 1[j_v = i] − 1`` ∈ {−1, 0} if true, else ``1[j_v = i]`` ∈ {0, 1}.
    """

    value_p_curgoal: float = 0.2
    value_p_trajgoal: float = 0.5
    value_p_randomgoal: float = 0.3
    value_geom_sample: bool = True
    actor_p_curgoal: float = 0.0
    actor_p_trajgoal: float = 1.0
    actor_p_randomgoal: float = 0.0
    actor_geom_sample: bool = False
    discount: float = 0.99
    gc_negative: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool", bool):
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"GoalSamplingConfig.{f.name} = {value!r}: must be a bool (true or false)")
                object.__setattr__(self, f.name, bool(value))
                continue
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"GoalSamplingConfig.{f.name} = {value!r}: must be a real number")
            object.__setattr__(self, f.name, float(value))
        for prefix in ("value", "actor"):
            names = (f"{prefix}_p_curgoal", f"{prefix}_p_trajgoal", f"{prefix}_p_randomgoal")
            probs = [getattr(self, n) for n in names]
            for name, p in zip(names, probs, strict=True):
                if not 0.0 <= p <= 1.0:
                    raise ValueError(f"GoalSamplingConfig.{name} = {p!r}: a probability must lie in [0, 1]")
            total = sum(probs)
            if abs(total - 1.0) > _PROB_TOL:
                raise ValueError(
                    f"GoalSamplingConfig.{names[0]} + {names[1]} + {names[2]} = {probs[0]!r} + {probs[1]!r} + "
                    f"{probs[2]!r} = {total!r}: the three goal probabilities must sum to 1 (within {_PROB_TOL:g})"
                )
        if not 0.0 < self.discount < 1.0:
            raise ValueError(f"GoalSamplingConfig.discount = {self.discount!r}: must lie in the open interval (0, 1)")

    @classmethod
    def for_agent(cls, agent: str, **overrides: Any) -> GoalSamplingConfig:
        """OGBench's default sampling configuration of ``agent`` (``gciql``, ``gcivl``, ``qrl``, ``crl``, ``gcbc``,
        ``hiql``; spec §5)."""
        defaults: dict[str, dict[str, Any]] = {
            "gciql": {},
            "gcivl": {},
            "qrl": dict(value_p_curgoal=0.0, value_p_trajgoal=0.0, value_p_randomgoal=1.0, gc_negative=False),
            "crl": dict(value_p_curgoal=0.0, value_p_trajgoal=1.0, value_p_randomgoal=0.0, gc_negative=False),
            "gcbc": {},  # only the actor goals are read: uniform from the rest of the trajectory
            "hiql": {},  # HGCDataset's: GCIVL's value goals, uniform high-level goals in the trajectory
        }
        key = agent.lower()
        if key not in defaults:
            raise ValueError(f"unknown agent {agent!r}: expected one of {', '.join(sorted(defaults))}")
        return cls(**{**defaults[key], **overrides})
