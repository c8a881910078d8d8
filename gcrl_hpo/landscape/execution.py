"""Identity vs execution: what determines a landscape's numbers, and what each machine chooses for itself.

A landscape's **identity** is everything in its spec that changes its numbers: agent, dataset name (and the dataset
fingerprint stored beside the spec), search space, design, seeds, phases, evaluation, agent config, diagnostics probe,
checkpoint retention and the name. Its **execution** is where and how one machine runs it (:data:`EXECUTION_FIELDS`):
the dataset folder, the torch device, how many members one worker trains at once, ``torch.compile`` and how often a
worker snapshots its training state. Execution fields are stored with the spec (the creating machine's choice, the
default for every other machine) but never compared: ``gcrl-hpo run`` and ``gcrl-hpo worker`` take
``--dataset-dir``, ``--device`` and ``--members-per-worker`` (or ``GCRL_HPO_DATASET_DIR``, ``GCRL_HPO_DEVICE``,
``GCRL_HPO_MEMBERS_PER_WORKER``) and fall back to the spec's values.

A member's result does not depend on what it is batched with (DESIGN.md "Batched members"), so members per worker is
execution; the device changes results only by float rounding.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.spec import LandscapeSpec, SpecError, execution_paths, spec_from_dict

__all__ = [
    "DEVICE_ENV",
    "EXECUTION_FIELDS",
    "MEMBERS_PER_WORKER_ENV",
    "DeviceUnavailableError",
    "Execution",
    "check_device_available",
    "identity_differences",
    "identity_dict",
]

#: Environment variable for ``--device``.
DEVICE_ENV = "GCRL_HPO_DEVICE"
#: Environment variable for ``--members-per-worker``.
MEMBERS_PER_WORKER_ENV = "GCRL_HPO_MEMBERS_PER_WORKER"

#: The spec fields (dotted paths of the spec file) that are per machine, never part of the identity: the fields the
#: spec declares as execution settings (:func:`~gcrl_hpo.landscape.spec.execution_paths`).
EXECUTION_FIELDS: tuple[str, ...] = execution_paths()


class DeviceUnavailableError(GcrlHpoError):
    """The requested torch device does not exist on this machine."""


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(_flatten(value, f"{path}."))
        else:
            out[path] = value
    return out


def identity_dict(spec: LandscapeSpec | Mapping[str, Any]) -> dict[str, Any]:
    """The identity of a spec (or of a stored spec dict, read through :func:`spec_from_dict` so that defaults
    written by any version compare equal) as ``{dotted field: value}``: :meth:`LandscapeSpec.identity` flattened."""
    if not isinstance(spec, LandscapeSpec):
        spec = spec_from_dict(spec)
    return _flatten(spec.identity())


def identity_differences(stored: LandscapeSpec | Mapping[str, Any], spec: LandscapeSpec) -> list[tuple[str, Any, Any]]:
    """``[(field, stored value, new value)]`` for every identity field that differs (a missing field is ``None``)."""
    old, new = identity_dict(stored), identity_dict(spec)

    def canonical(value: Any) -> str:
        return json.dumps(value, sort_keys=True)

    return [
        (key, old.get(key), new.get(key))
        for key in sorted(set(old) | set(new))
        if canonical(old.get(key)) != canonical(new.get(key))
    ]


def check_device_available(device: str) -> None:
    """Raise :class:`DeviceUnavailableError` unless ``device`` (``cpu``, ``cuda[:i]``, ``mps``, ``xpu[:i]``) exists."""
    import torch

    kind, _, index_text = device.partition(":")
    index = int(index_text) if index_text else 0
    fix = "pass --device cpu (or another device this machine has), or set GCRL_HPO_DEVICE"
    if kind == "cpu":
        return
    if kind == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only torch build" if torch.version.cuda is None else "no CUDA GPU visible"
            raise DeviceUnavailableError(
                f"device {device!r} is not available on this machine (torch.cuda.is_available() is False: {build}). "
                f"Fix: {fix}"
            )
        count = torch.cuda.device_count()
        if index >= count:
            raise DeviceUnavailableError(
                f"device {device!r} does not exist: this machine has {count} CUDA device(s), cuda:0 … cuda:{count - 1}."
                f" Fix: {fix}"
            )
        return
    if kind == "mps":
        if not torch.backends.mps.is_available():
            raise DeviceUnavailableError(f"device 'mps' is not available on this machine. Fix: {fix}")
        return
    if kind == "xpu":
        xpu = getattr(torch, "xpu", None)
        if xpu is None or not xpu.is_available():
            raise DeviceUnavailableError(f"device {device!r} is not available on this machine. Fix: {fix}")
        if index >= xpu.device_count():
            raise DeviceUnavailableError(f"device {device!r} does not exist on this machine. Fix: {fix}")
        return
    raise DeviceUnavailableError(f"device {device!r} is not a torch device gcrl-hpo knows. Fix: {fix}")


@dataclass(frozen=True)
class Execution:
    """This machine's execution settings; ``None`` keeps the spec's value (see the module docstring).

    Attributes:
        dataset_dir: the folder holding the dataset files here.
        device: the torch device members train on here.
        members_per_worker: the most members one worker trains at once here.
        compile: ``torch.compile`` the step (``True`` forces it on; ``None`` keeps the spec's ``[worker] compile``).
        snapshot_seconds: seconds between mid-phase snapshots (0: none).
    """

    dataset_dir: str | None = None
    device: str | None = None
    members_per_worker: int | None = None
    compile: bool | None = None
    snapshot_seconds: float | None = None

    @classmethod
    def of(cls, spec: LandscapeSpec) -> Execution:
        """The execution a spec file asks for (every field set)."""
        return cls(
            dataset_dir=spec.dataset_dir,
            device=spec.device,
            members_per_worker=spec.worker.members_per_worker,
            compile=spec.worker.compile,
            snapshot_seconds=spec.worker.snapshot_seconds,
        )

    def over(self, base: Execution) -> Execution:
        """These settings where set, ``base``'s elsewhere."""
        changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}
        return dataclasses.replace(base, **changes)

    def apply(self, spec: LandscapeSpec) -> LandscapeSpec:
        """``spec`` with these execution settings in place of its own (identity untouched); validated."""
        worker_changes = {
            key: value
            for key, value in (
                ("members_per_worker", self.members_per_worker),
                ("compile", self.compile),
                ("snapshot_seconds", self.snapshot_seconds),
            )
            if value is not None
        }
        option = {
            "dataset_dir": "--dataset-dir / GCRL_HPO_DATASET_DIR",
            "device": "--device / GCRL_HPO_DEVICE",
            "worker.members_per_worker": "--members-per-worker / GCRL_HPO_MEMBERS_PER_WORKER",
        }
        try:
            worker = dataclasses.replace(spec.worker, **worker_changes) if worker_changes else spec.worker
            changes: dict[str, Any] = {"worker": worker}
            if self.dataset_dir is not None:
                changes["dataset_dir"] = self.dataset_dir
            if self.device is not None:
                changes["device"] = self.device
            return dataclasses.replace(spec, **changes)
        except SpecError as err:
            hint = f" (set by {option[err.field]})" if err.field in option else ""
            raise SpecError(err.field, f"{err.problem}{hint}") from None
