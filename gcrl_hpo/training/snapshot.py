"""Training snapshots: the member checkpoints of several members at one step of a phase, in one file.

A **training snapshot** (:func:`snapshot_bytes`, :func:`read_snapshot`) is the member checkpoints
(:mod:`gcrl_hpo.training.checkpoint`) of several members at one step of a phase in one file: member ``k``'s tensors
under ``member-<k>/`` plus ``member-<k>/last_actor_advantages`` (the AWR advantages of the last step's actor
minibatch, which the phase's training-time ESS reads), and metadata with ``kind = "snapshot"``, the phase ``step``,
every member's checkpoint metadata (its sampler state included) and the caller's identity fields (``extra``), under
the same sha256 rule. A worker writes one per trial during a phase, so a released or retried trial continues from
there with the result of an uninterrupted run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.training.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    MemberCheckpoint,
    member_metadata,
    member_tensors,
    read_verified,
    serialise_with_digest,
    stack_checkpoints,
)
from gcrl_hpo.training.train import Member, MemberTrainer, TrainState

#: ``kind`` in the metadata of a training snapshot (a member checkpoint has no ``kind``).
SNAPSHOT_KIND = "snapshot"


class SnapshotError(CheckpointError):
    """A training snapshot is unreadable, fails its checksum, or belongs to another landscape, phase, trial or
    agent than the one it should continue."""


@dataclass
class TrainingSnapshot:
    """Members' training state at one step of a phase (tensors on the CPU), as read from a snapshot.

    Attributes:
        step: the phase step the state was taken at (every member took that many :meth:`MemberTrainer.step` calls;
            a diverged member's own counter stopped earlier).
        checkpoints: one :class:`MemberCheckpoint` per member, in order (its sampler state included).
        last_actor_advantages: ``[S, B]`` the members' actor advantages of the snapshot's step (``None`` if the
            trainer had taken no step).
        metadata: the snapshot's metadata (``extra`` holds the caller's identity fields).
    """

    step: int
    checkpoints: list[MemberCheckpoint]
    last_actor_advantages: torch.Tensor | None
    metadata: dict[str, Any]

    @property
    def extra(self) -> dict[str, Any]:
        return self.metadata.get("extra", {})

    @property
    def members(self) -> list[Member]:
        return [c.member for c in self.checkpoints]


def _normalised_config(stored: dict[str, Any]) -> dict[str, Any] | None:
    """A stored ``agent_config`` read back through :class:`AgentConfig` (defaults for the fields it lacks); ``None``
    if it is not a valid config."""
    from gcrl_hpo.agents.config import AgentConfig

    try:
        return AgentConfig.from_dict(stored).to_dict()
    except (TypeError, ValueError):
        return None


def snapshot_bytes(trainer: MemberTrainer, rows: list[int], step: int, extra: dict[str, Any] | None = None) -> bytes:
    """Serialise members ``rows`` of ``trainer`` at phase step ``step`` (safetensors + JSON metadata + sha256).

    Member ``k`` (the ``k``-th of ``rows``) is stored as the tensors of its member checkpoint under ``member-<k>/``
    (``params``, ``target``, ``adam/exp_avg``, ``adam/exp_avg_sq``, ``counters``) plus
    ``member-<k>/last_actor_advantages`` ``[B]``; the metadata holds ``kind = "snapshot"``, the ``step``, one member
    checkpoint metadata per member (``members``, with its sampler state and its learning curve so far, ``curve``) and
    ``extra``. Nothing is pickled.
    """
    if not rows:
        raise ValueError("a snapshot needs at least one member row")
    sampler_states = trainer.sampler.get_state()
    tensors: dict[str, torch.Tensor] = {}
    members = []
    advantages = trainer.last_actor_advantages
    for k, row in enumerate(rows):
        for name, tensor in member_tensors(trainer, row).items():
            tensors[f"member-{k}/{name}"] = tensor
        if advantages is not None:
            tensors[f"member-{k}/last_actor_advantages"] = advantages[row].detach().cpu().clone()
        members.append(member_metadata(trainer, row, None, sampler_states))
        members[-1]["curve"] = trainer.curves.member(row)
    metadata: dict[str, Any] = {
        "format": FORMAT_VERSION,
        "kind": SNAPSHOT_KIND,
        "step": int(step),
        "members": members,
        "extra": extra or {},
    }
    return serialise_with_digest(tensors, metadata)


def _check_extra(extra: dict[str, Any], expected: dict[str, Any], source: str) -> None:
    """Refuse a snapshot whose identity fields ``extra`` differ from ``expected`` in any of its keys."""
    for key, value in expected.items():
        if extra.get(key) != value:
            raise SnapshotError(
                f"{source} is a snapshot of {key}={extra.get(key)!r}, but {value!r} was expected "
                f"(snapshot of landscape {extra.get('landscape')!r} phase {extra.get('phase')!r} config "
                f"{extra.get('config_index')!r}); it cannot continue this trial"
            )


def _member_checkpoints(
    tensors: dict[str, torch.Tensor], members: list[dict[str, Any]]
) -> tuple[list[MemberCheckpoint], list[torch.Tensor | None]]:
    """Each member's checkpoint (its ``member-<k>/`` tensors and its metadata) and its last actor advantages
    (``None`` where the snapshot has none)."""
    checkpoints = []
    advantages = []
    for k, stored in enumerate(members):
        prefix = f"member-{k}/"
        own_tensors = {
            name[len(prefix) :]: tensor
            for name, tensor in tensors.items()
            if name.startswith(prefix) and name != f"{prefix}last_actor_advantages"
        }
        checkpoints.append(MemberCheckpoint(tensors=own_tensors, metadata=stored))
        advantages.append(tensors.get(f"{prefix}last_actor_advantages"))
    return checkpoints, advantages


def _check_agent(checkpoints: list[MemberCheckpoint], agent: Agent, source: str) -> None:
    """Refuse members of another agent name, dimensions, parameter count or agent config than ``agent``'s."""
    wanted = {
        "agent": agent.name,
        "obs_dim": agent.obs_dim,
        "action_dim": agent.action_dim,
        "num_params": agent.layout.total,
        "agent_config": agent.config.to_dict(),
    }
    for checkpoint in checkpoints:
        for key, value in wanted.items():
            stored = checkpoint.metadata.get(key)
            if key == "agent_config" and isinstance(stored, dict):
                stored = _normalised_config(stored)  # a field the file lacks takes its default
            if stored != value:
                raise SnapshotError(
                    f"{source} holds members of {key}={checkpoint.metadata.get(key)!r}, but {value!r} was "
                    f"expected (agent {checkpoint.metadata.get('agent')!r}); it cannot continue this trial"
                )


def read_snapshot(
    data: bytes,
    source: str = "snapshot",
    expected: dict[str, Any] | None = None,
    members: list[Member] | None = None,
    agent: Agent | None = None,
) -> TrainingSnapshot:
    """Parse and verify snapshot bytes (checksum; with ``expected``, ``agent`` and ``members``, its identity).

    ``expected`` is compared with the snapshot's ``extra`` key by key (e.g. landscape, phase, config index, seeds);
    ``members`` with its members (seeds, η, α, hyper); ``agent`` with its agent name, dimensions, parameter count and
    agent config. Any difference is a :class:`SnapshotError` naming the field, the snapshot's value and the expected
    one.
    """
    try:
        tensors, metadata = read_verified(data, source)
    except CheckpointError as err:
        raise SnapshotError(str(err).replace("checkpoint", "snapshot")) from None
    if metadata.get("kind") != SNAPSHOT_KIND:
        raise SnapshotError(f"{source} is not a training snapshot (a member checkpoint?)")
    _check_extra(metadata.get("extra") or {}, expected or {}, source)
    checkpoints, advantages = _member_checkpoints(tensors, metadata["members"])
    if agent is not None:
        _check_agent(checkpoints, agent, source)
    if members is not None:
        found = [c.member for c in checkpoints]
        if found != list(members):
            raise SnapshotError(f"{source} holds the members {found}, but {list(members)} were expected")
    last = torch.stack(advantages) if advantages and all(a is not None for a in advantages) else None
    return TrainingSnapshot(
        step=int(metadata["step"]), checkpoints=checkpoints, last_actor_advantages=last, metadata=metadata
    )


def snapshot_state(snapshots: list[TrainingSnapshot], device: torch.device | str = "cpu") -> TrainState:
    """The :class:`TrainState` of the snapshots' members, in order (all snapshots must be of one step)."""
    steps = {snapshot.step for snapshot in snapshots}
    if len(steps) != 1:
        raise SnapshotError(f"snapshots of different steps {sorted(steps)} cannot continue as one batch")
    return stack_checkpoints([c for snapshot in snapshots for c in snapshot.checkpoints], device)


def resume_from_snapshots(trainer: MemberTrainer, snapshots: list[TrainingSnapshot]) -> None:
    """Give ``trainer`` (built with ``state=snapshot_state(snapshots)`` and the snapshots' members) the rest of the
    snapshots' state: every member's sampler generator, the last step's actor advantages and the learning curves
    (a snapshot written before curves were recorded continues with an empty curve)."""
    members = [m for snapshot in snapshots for m in snapshot.members]
    if members != trainer.members:
        raise SnapshotError(f"the snapshots hold the members {members}, but the trainer trains {trainer.members}")
    trainer.sampler.set_state([c.metadata["sampler_state"] for s in snapshots for c in s.checkpoints])
    if all(s.last_actor_advantages is not None for s in snapshots):
        trainer.last_actor_advantages = torch.cat([s.last_actor_advantages for s in snapshots]).to(trainer.device)
    empty = {"steps": [], "scalars": {}}
    trainer.curves.resume([c.metadata.get("curve", empty) for s in snapshots for c in s.checkpoints])
