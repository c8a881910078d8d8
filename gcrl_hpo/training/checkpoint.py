"""Member checkpoints: safetensors tensors plus JSON metadata, verified by a sha256 before anything is used.

A checkpoint holds one member's full training state, so training k steps, saving, loading and training k more gives
the same parameters as 2k steps straight:

========================  ==========================================================
tensor                    meaning
========================  ==========================================================
``params``                ``[P]`` online parameters (the member's row of the flat layout)
``target``                ``[P_target]`` target network (agents with one)
``adam/exp_avg``          ``[P]`` Adam first moment
``adam/exp_avg_sq``       ``[P]`` Adam second moment
``counters``              ``[3]`` int64: Adam count, gradient steps, diverged-at step (−1 if not)
========================  ==========================================================

The metadata (safetensors' string map) has one key, ``gcrl_hpo``, holding JSON: format version, agent name, observation
and action dimensions, agent config, dataset, the member (seeds, η, α, and its own hyperparameters ``hyper`` as
``[[name, value], …]``; absent in older files, read as none), the step, the sampler's generator state, any
caller extras, and ``sha256``: the digest of the tensors' bytes (in name order) and of the metadata JSON without that
field. Loading recomputes it and refuses a mismatch, a different agent or different dimensions. Nothing is pickled.

A **training snapshot** (:func:`snapshot_bytes`, :func:`read_snapshot`) is the member checkpoints of several
members at one step of a phase in one file: member ``k``'s tensors under ``member-<k>/`` plus
``member-<k>/last_actor_advantages`` (the AWR advantages of the last step's actor minibatch, which the phase's
training-time ESS reads), and metadata with ``kind = "snapshot"``, the phase ``step``, every member's checkpoint
metadata (its sampler state included) and the caller's identity fields (``extra``), under the same sha256 rule. A
worker writes one per trial during a phase, so a released or retried trial continues from there with the result of
an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors_bytes
from safetensors.torch import save as save_safetensors_bytes

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.agents.optim import AdamState
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.training.train import Member, MemberTrainer, TrainState

FORMAT_VERSION = 1
METADATA_KEY = "gcrl_hpo"
#: ``kind`` in the metadata of a training snapshot (a member checkpoint has no ``kind``).
SNAPSHOT_KIND = "snapshot"
MEMBER_KIND = "member"


class CheckpointError(GcrlHpoError):
    """A checkpoint is unreadable, corrupt (checksum mismatch) or belongs to another agent or dataset shape."""


@dataclass
class MemberCheckpoint:
    """One member's state as loaded from a checkpoint (tensors on the CPU)."""

    tensors: dict[str, torch.Tensor]
    metadata: dict[str, Any]

    @property
    def member(self) -> Member:
        """The member (a file without ``hyper`` in its member record reads as ``hyper = ()``)."""
        return Member(**self.metadata["member"])

    @property
    def step(self) -> int:
        return int(self.metadata["step"])


def _digest(tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> str:
    hasher = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].contiguous()
        hasher.update(name.encode())
        hasher.update(str(tensor.dtype).encode())
        hasher.update(str(tuple(tensor.shape)).encode())
        hasher.update(tensor.view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    body = {key: value for key, value in metadata.items() if key != "sha256"}
    hasher.update(json.dumps(body, sort_keys=True).encode())
    return hasher.hexdigest()


def _member_tensors(trainer: MemberTrainer, index: int) -> dict[str, torch.Tensor]:
    """Member ``index``'s rows of the training state, on the CPU (the tensors of the module docstring)."""
    state = trainer.state
    tensors = {
        "params": state.params[index].detach().cpu().clone(),
        "adam/exp_avg": state.adam.exp_avg[index].cpu().clone(),
        "adam/exp_avg_sq": state.adam.exp_avg_sq[index].cpu().clone(),
        "counters": torch.stack([state.adam.count[index], state.steps[index], state.diverged_at[index]])
        .cpu()
        .to(torch.int64),
    }
    if state.target is not None:
        tensors["target"] = state.target[index].cpu().clone()
    return tensors


def _member_metadata(
    trainer: MemberTrainer, index: int, extra: dict[str, Any] | None, sampler_states: list[dict[str, Any]]
) -> dict[str, Any]:
    state, agent = trainer.state, trainer.agent
    member = trainer.members[index]
    return {
        "format": FORMAT_VERSION,
        "agent": agent.name,
        "obs_dim": agent.obs_dim,
        "action_dim": agent.action_dim,
        "num_params": agent.layout.total,
        "agent_config": agent.config.to_dict(),
        "precision": trainer.precision,
        "member": {
            "init_seed": member.init_seed,
            "data_seed": member.data_seed,
            "learning_rate": member.learning_rate,
            "awr_temperature": member.awr_temperature,
            "hyper": [[name, value] for name, value in member.hyper],
        },
        "step": int(state.steps[index]),
        "diverged": bool(state.diverged_at[index] >= 0),
        "sampler_state": sampler_states[index],
        "extra": extra or {},
    }


def _normalised_config(stored: dict[str, Any]) -> dict[str, Any] | None:
    """A stored ``agent_config`` read back through :class:`AgentConfig` (defaults for the fields it lacks); ``None``
    if it is not a valid config."""
    from gcrl_hpo.agents.config import AgentConfig

    try:
        return AgentConfig.from_dict(stored).to_dict()
    except (TypeError, ValueError):
        return None


def _serialise(tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> bytes:
    metadata["sha256"] = _digest(tensors, metadata)
    return save_safetensors_bytes(tensors, metadata={METADATA_KEY: json.dumps(metadata, sort_keys=True)})


def member_checkpoint_bytes(trainer: MemberTrainer, index: int, extra: dict[str, Any] | None = None) -> bytes:
    """Serialise member ``index`` of ``trainer`` to safetensors bytes (see the module docstring)."""
    metadata = _member_metadata(trainer, index, extra, trainer.sampler.get_state())
    return _serialise(_member_tensors(trainer, index), metadata)


def save_member_checkpoint(
    trainer: MemberTrainer, index: int, path: str | os.PathLike, extra: dict[str, Any] | None = None
) -> str:
    """Write member ``index`` to ``path`` atomically; return the file's sha256 (for the artifact record)."""
    data = member_checkpoint_bytes(trainer, index, extra)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_bytes(data)
    os.replace(partial, path)
    return hashlib.sha256(data).hexdigest()


def _verified(data: bytes, source: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Tensors and metadata of gcrl-hpo safetensors bytes whose format and sha256 check out."""
    try:
        tensors = load_safetensors_bytes(data)
        metadata_json = _read_metadata(data)
    except (SafetensorError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{source} is not a readable gcrl-hpo safetensors checkpoint ({exc})") from exc
    try:
        metadata = json.loads(metadata_json)
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{source} has corrupt metadata ({exc})") from exc
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT_VERSION:
        found = metadata.get("format") if isinstance(metadata, dict) else None
        raise CheckpointError(f"{source} has format {found!r}; this gcrl-hpo reads {FORMAT_VERSION}")
    if metadata.get("sha256") != _digest(tensors, metadata):
        raise CheckpointError(f"{source} failed its sha256 check: the file is corrupt or was modified; re-train it")
    return tensors, metadata


def _check_member_metadata(metadata: dict[str, Any], source: str, expected: dict[str, Any]) -> None:
    for key, value in expected.items():
        if value is not None and metadata[key] != value:
            raise CheckpointError(
                f"{source} belongs to {key}={metadata[key]!r}, but {value!r} was expected "
                f"(checkpoint of agent {metadata['agent']} with obs {metadata['obs_dim']}, "
                f"action {metadata['action_dim']}); use a checkpoint of the same agent, dataset and network sizes"
            )


def read_member_checkpoint(
    data: bytes,
    source: str = "checkpoint",
    agent: str | None = None,
    obs_dim: int | None = None,
    action_dim: int | None = None,
    num_params: int | None = None,
) -> MemberCheckpoint:
    """Parse and verify checkpoint bytes; refuse another agent or other dimensions with a clear error."""
    tensors, metadata = _verified(data, source)
    if metadata.get("kind", MEMBER_KIND) != MEMBER_KIND:
        raise CheckpointError(f"{source} is a {metadata.get('kind')}, not a member checkpoint")
    expected = {"agent": agent, "obs_dim": obs_dim, "action_dim": action_dim, "num_params": num_params}
    _check_member_metadata(metadata, source, expected)
    return MemberCheckpoint(tensors=tensors, metadata=metadata)


def _read_metadata(data: bytes) -> str:
    header_size = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + header_size])
    return header["__metadata__"][METADATA_KEY]


def load_member_checkpoint(path: str | os.PathLike, **expected: Any) -> MemberCheckpoint:
    """Read and verify a checkpoint file (see :func:`read_member_checkpoint` for ``expected``)."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path}")
    return read_member_checkpoint(path.read_bytes(), source=str(path), **expected)


def stack_checkpoints(checkpoints: list[MemberCheckpoint], device: torch.device | str = "cpu") -> TrainState:
    """A :class:`TrainState` whose member m continues ``checkpoints[m]`` (parameters, target, moments, counters)."""
    if not checkpoints:
        raise CheckpointError("no checkpoints to stack")

    def stack(name: str) -> torch.Tensor:
        return torch.stack([c.tensors[name] for c in checkpoints]).to(device)

    counters = stack("counters")
    return TrainState(
        params=stack("params"),
        target=stack("target") if "target" in checkpoints[0].tensors else None,
        adam=AdamState(exp_avg=stack("adam/exp_avg"), exp_avg_sq=stack("adam/exp_avg_sq"), count=counters[:, 0]),
        steps=counters[:, 1].clone(),
        diverged_at=counters[:, 2].clone(),
    )


def restore_trainer(
    agent: Agent,
    dataset: GoalDataset,
    checkpoints: list[MemberCheckpoint],
    device: torch.device | str = "cpu",
    members: list[Member] | None = None,
    precision: str | None = None,
) -> MemberTrainer:
    """A trainer that continues ``checkpoints`` exactly (state, and the sampler's generators when ``members`` is None).

    With ``members`` given (e.g. a new phase: same seeds, new η and α), the training state comes from the checkpoints
    and the members' hyperparameters and data streams from ``members``. ``precision``: the trainer's (default: the
    one the checkpoints were trained in, float32 for checkpoints older than the field).
    """
    for checkpoint in checkpoints:
        if checkpoint.metadata["num_params"] != agent.layout.total or checkpoint.metadata["agent"] != agent.name:
            raise CheckpointError(
                f"checkpoint of agent {checkpoint.metadata['agent']} with {checkpoint.metadata['num_params']} "
                f"parameters cannot continue agent {agent.name} with {agent.layout.total}"
            )
    continue_exactly = members is None
    members = [c.member for c in checkpoints] if members is None else members
    if precision is None:
        precision = checkpoints[0].metadata.get("precision", "float32")
    state = stack_checkpoints(checkpoints, device)
    trainer = MemberTrainer(agent, dataset, members, device=device, state=state, precision=precision)
    if continue_exactly:
        trainer.sampler.set_state([c.metadata["sampler_state"] for c in checkpoints])
    return trainer


# ---------------------------------------------------------------------------------------------------------------------
# Training snapshots: the member checkpoints of several members at one step of a phase, in one file.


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
        for name, tensor in _member_tensors(trainer, row).items():
            tensors[f"member-{k}/{name}"] = tensor
        if advantages is not None:
            tensors[f"member-{k}/last_actor_advantages"] = advantages[row].detach().cpu().clone()
        members.append(_member_metadata(trainer, row, None, sampler_states))
        members[-1]["curve"] = trainer.curves.member(row)
    metadata: dict[str, Any] = {
        "format": FORMAT_VERSION,
        "kind": SNAPSHOT_KIND,
        "step": int(step),
        "members": members,
        "extra": extra or {},
    }
    return _serialise(tensors, metadata)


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
        tensors, metadata = _verified(data, source)
    except CheckpointError as err:
        raise SnapshotError(str(err).replace("checkpoint", "snapshot")) from None
    if metadata.get("kind") != SNAPSHOT_KIND:
        raise SnapshotError(f"{source} is not a training snapshot (a member checkpoint?)")
    extra = metadata.get("extra") or {}
    for key, value in (expected or {}).items():
        if extra.get(key) != value:
            raise SnapshotError(
                f"{source} is a snapshot of {key}={extra.get(key)!r}, but {value!r} was expected "
                f"(snapshot of landscape {extra.get('landscape')!r} phase {extra.get('phase')!r} config "
                f"{extra.get('config_index')!r}); it cannot continue this trial"
            )
    checkpoints = []
    advantages = []
    for k, member_metadata in enumerate(metadata["members"]):
        prefix = f"member-{k}/"
        member_tensors = {
            name[len(prefix) :]: tensor
            for name, tensor in tensors.items()
            if name.startswith(prefix) and name != f"{prefix}last_actor_advantages"
        }
        checkpoints.append(MemberCheckpoint(tensors=member_tensors, metadata=member_metadata))
        advantages.append(tensors.get(f"{prefix}last_actor_advantages"))
    if agent is not None:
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
