"""Learning curves: every member's training scalars (its losses and the values its agent logs) at regular steps.

:class:`TrainingCurves` keeps the scalars a :meth:`~gcrl_hpo.training.train.MemberTrainer.step` returns (``[M]``
tensors: ``loss``, ``value/loss``, ``actor/loss``, ``actor/adv``, …; the keys are the agent's) at the phase steps the
training loop records, as device tensors, so recording never waits for the device; they are read back once, when a
trial's curves are stored (:meth:`TrainingCurves.member`) or snapshotted. A member's curve is the JSON-able
``{"steps": [t, …], "scalars": {name: [value per step]}}``, non-finite values as ``None``; a trial stores its
seeds' curves as one small JSON artifact (:func:`curves_json_bytes`, read with :func:`read_curves_json`).

:func:`curve_every` spaces the points evenly: at most :data:`MAX_CURVE_POINTS` per phase (a phase of fewer steps
records every step).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch

__all__ = [
    "CURVES_FORMAT",
    "MAX_CURVE_POINTS",
    "INTERMEDIATE_POINTS",
    "INTERMEDIATE_SCALAR",
    "CurvesError",
    "TrainingCurves",
    "curve_every",
    "curves_json_bytes",
    "intermediate_values",
    "read_curves_json",
]

#: Points of a member's curve in one phase, at most.
MAX_CURVE_POINTS = 200
#: The ``format`` field of a trial's curves artifact.
CURVES_FORMAT = "gcrl-hpo training curves v1"


class CurvesError(ValueError):
    """A curves artifact that is not one, or one of other members than expected."""


def curve_every(phase_steps: int) -> int:
    """Steps between two curve points of a phase of ``phase_steps`` steps (at most :data:`MAX_CURVE_POINTS`)."""
    return max(1, math.ceil(int(phase_steps) / MAX_CURVE_POINTS))


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


class TrainingCurves:
    """The recorded training scalars of ``members`` members (see the module docstring)."""

    def __init__(self, members: int) -> None:
        self.members = int(members)
        self.steps: list[int] = []
        self._points: list[dict[str, torch.Tensor]] = []
        self._earlier: list[dict[str, Any]] | None = None  # per member: the curve it resumed with
        self._cache: tuple[list[str], torch.Tensor | None] | None = None

    def record(self, step: int, info: Mapping[str, torch.Tensor]) -> None:
        """Keep the ``[M]`` scalars of ``info`` at phase step ``step`` (tensors of another shape are skipped)."""
        point = {
            name: value.detach().float().clone()
            for name, value in info.items()
            if isinstance(value, torch.Tensor) and value.shape == (self.members,)
        }
        self.steps.append(int(step))
        self._points.append(point)
        self._cache = None

    def _read(self) -> tuple[list[str], torch.Tensor | None]:
        """The scalar names and their values ``[names, points, M]`` on the CPU (``None`` before any point)."""
        if self._cache is None:
            names = sorted(set().union(*self._points)) if self._points else []
            nan = torch.full((self.members,), float("nan"))
            stacked = (
                torch.stack([torch.stack([p[n].cpu() if n in p else nan for p in self._points]) for n in names])
                if names
                else None
            )
            self._cache = (names, stacked)
        return self._cache

    def member(self, row: int) -> dict[str, Any]:
        """Member ``row``'s curve: the one it resumed with, then the points recorded here."""
        names, values = self._read()
        earlier = self._earlier[row] if self._earlier is not None else {"steps": [], "scalars": {}}
        scalars = {name: list(points) for name, points in earlier["scalars"].items()}
        for name in set(scalars) - set(names):  # a scalar the resumed curve had and no point here
            scalars[name].extend([None] * len(self.steps))
        for k, name in enumerate(names):
            scalars.setdefault(name, [None] * len(earlier["steps"]))
            scalars[name].extend(_finite_or_none(float(v)) for v in values[k, :, row].tolist())
        return {"steps": [*earlier["steps"], *self.steps], "scalars": dict(sorted(scalars.items()))}

    def resume(self, curves: Sequence[Mapping[str, Any]]) -> None:
        """Continue the members' curves from ``curves`` (one per member, as :meth:`member` gives them), e.g. from a
        snapshot; points recorded here follow theirs."""
        if len(curves) != self.members:
            raise CurvesError(f"{len(curves)} curves to resume for {self.members} members")
        if self._points:
            raise CurvesError("curves resume before their first recorded point")
        self._earlier = [_checked_curve(curve, f"resumed curve of member {k}") for k, curve in enumerate(curves)]


def _checked_curve(curve: Any, where: str) -> dict[str, Any]:
    """``curve`` as ``{"steps": [int], "scalars": {name: [float | None]}}`` with equal lengths, or CurvesError."""
    if not isinstance(curve, Mapping) or not isinstance(curve.get("steps"), list):
        raise CurvesError(f"{where}: must be {{'steps': [...], 'scalars': {{name: [...]}}}}")
    steps = [int(t) for t in curve["steps"]]
    scalars = curve.get("scalars") or {}
    if not isinstance(scalars, Mapping):
        raise CurvesError(f"{where}: 'scalars' must map names to lists")
    checked: dict[str, list[float | None]] = {}
    for name, values in scalars.items():
        if not isinstance(values, list) or len(values) != len(steps):
            raise CurvesError(f"{where}: scalar {name!r} has no value list of {len(steps)} points")
        checked[str(name)] = [None if v is None else float(v) for v in values]
    return {"steps": steps, "scalars": checked}


def curves_json_bytes(seeds: Sequence[int], curves: Sequence[Mapping[str, Any]], **identity: Any) -> bytes:
    """A trial's curves artifact: ``{"format", **identity, "seeds", "curves": [curve per seed]}`` as JSON."""
    if len(seeds) != len(curves):
        raise CurvesError(f"{len(curves)} curves for seeds {list(seeds)}")
    document = {"format": CURVES_FORMAT, **identity, "seeds": [int(s) for s in seeds], "curves": list(curves)}
    return json.dumps(document, separators=(",", ":"), allow_nan=False).encode()


def read_curves_json(data: bytes, source: str = "curves artifact") -> dict[str, Any]:
    """Parse a trial's curves artifact (:func:`curves_json_bytes`); each curve checked."""
    try:
        document = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CurvesError(f"{source} is not JSON ({err})") from None
    if not isinstance(document, dict) or document.get("format") != CURVES_FORMAT:
        raise CurvesError(f"{source} is not a gcrl-hpo training-curves file (format {CURVES_FORMAT!r})")
    seeds, curves = document.get("seeds"), document.get("curves")
    if not isinstance(seeds, list) or not isinstance(curves, list) or len(seeds) != len(curves):
        raise CurvesError(f"{source}: needs one curve per seed")
    document["curves"] = [_checked_curve(c, f"{source}, seed {s}") for s, c in zip(seeds, curves, strict=True)]
    return document


#: The scalar a trial reports as its Optuna intermediate values, and at how many of its curve's steps.
INTERMEDIATE_SCALAR = "loss"
INTERMEDIATE_POINTS = 10


def intermediate_values(curves: Sequence[Mapping[str, Any]]) -> list[tuple[int, float]]:
    """``(step, seed-mean training loss)`` at up to :data:`INTERMEDIATE_POINTS` evenly spaced steps of the seeds'
    curves (the last step included; steps where every seed's value is missing are left out): what a trial reports to
    Optuna as intermediate values, so optuna-dashboard draws its learning curve."""
    if not curves or not curves[0]["steps"]:
        return []
    steps = curves[0]["steps"]
    count = len(steps)
    picks = sorted({round(k * (count - 1) / max(1, INTERMEDIATE_POINTS - 1)) for k in range(INTERMEDIATE_POINTS)})
    out = []
    for index in picks[-count:]:
        values = [c["scalars"].get(INTERMEDIATE_SCALAR, [None] * count)[index] for c in curves]
        finite = [v for v in values if v is not None]
        if finite:
            out.append((int(steps[index]), sum(finite) / len(finite)))
    return out
