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

The training snapshots, several members' checkpoints in one file, are :mod:`gcrl_hpo.training.snapshot`.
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


def member_tensors(trainer: MemberTrainer, index: int) -> dict[str, torch.Tensor]:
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


def member_metadata(
    trainer: MemberTrainer, index: int, extra: dict[str, Any] | None, sampler_states: list[dict[str, Any]]
) -> dict[str, Any]:
    """Member ``index``'s checkpoint metadata (module docstring), with the sampler state ``sampler_states[index]``."""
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


def serialise_with_digest(tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> bytes:
    """Safetensors bytes of ``tensors`` with ``metadata`` (its ``sha256`` set here) as JSON under the metadata key."""
    metadata["sha256"] = _digest(tensors, metadata)
    return save_safetensors_bytes(tensors, metadata={METADATA_KEY: json.dumps(metadata, sort_keys=True)})


def member_checkpoint_bytes(trainer: MemberTrainer, index: int, extra: dict[str, Any] | None = None) -> bytes:
    """Serialise member ``index`` of ``trainer`` to safetensors bytes (see the module docstring)."""
    metadata = member_metadata(trainer, index, extra, trainer.sampler.get_state())
    return serialise_with_digest(member_tensors(trainer, index), metadata)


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


def read_verified(data: bytes, source: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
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
    tensors, metadata = read_verified(data, source)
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
