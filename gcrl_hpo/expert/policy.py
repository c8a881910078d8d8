"""Expert locomotion policies on disk: safetensors tensors plus JSON metadata, verified by a sha256; never pickled.

An expert file (``ant.safetensors``) holds the SAC actor of one trained member as named float32 tensors
(``actor/trunk/<i>/w|b``, ``actor/mean/w|b``, ``actor/log_std/w|b``; the same names as in
:mod:`gcrl_hpo.agents.sac`) and one metadata key, ``gcrl_hpo_expert``, holding JSON: format version, robot,
observation and action sizes, the SAC config, how it was trained (command, steps, seed, evaluation return, versions)
and ``sha256``, the digest of the tensors' bytes (in name order) and of the metadata JSON without that field. Loading
recomputes it and refuses a mismatch (the rules of :mod:`gcrl_hpo.training.checkpoint`, in a file of its own so that
data
generation needs neither torch nor the trainer). A JSON file beside it (``ant.json``) keeps the same metadata, the
file's own sha256 and every trained member's training curve.

The policy acts as OGBench's data collection does, at temperature 0: ``a = tanh(μ(s))``, computed in float64 NumPy
(GELU with the tanh approximation after every trunk layer, as in training).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load as load_safetensors_bytes
from safetensors.numpy import save as save_safetensors_bytes

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.files import write_atomic

FORMAT_VERSION = 1
METADATA_KEY = "gcrl_hpo_expert"
KIND = "sac-locomotion-expert"
#: Where ``gcrl-hpo data expert train`` writes, and ``gcrl-hpo data generate`` looks, by default.
ASSETS_DIR = Path(__file__).resolve().parent / "assets"
#: The command that trains (and ships) an expert, named by every message about a missing one.
TRAIN_COMMAND = "gcrl-hpo data expert train ant"

_GELU_C = math.sqrt(2.0 / math.pi)


class ExpertError(GcrlHpoError):
    """An expert file is missing, unreadable, corrupt (checksum mismatch) or of another robot or shape."""


def default_expert_path(robot: str = "ant") -> Path:
    """The shipped expert of ``robot``: ``gcrl_hpo/expert/assets/<robot>.safetensors``."""
    return ASSETS_DIR / f"{robot}.safetensors"


def sidecar_path(path: str | os.PathLike) -> Path:
    """``ant.safetensors`` → ``ant.json`` (metadata and training curves)."""
    return Path(path).with_suffix(".json")


def _digest(tensors: dict[str, np.ndarray], metadata: dict[str, Any]) -> str:
    hasher = hashlib.sha256()
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name])
        hasher.update(name.encode())
        hasher.update(str(array.dtype).encode())
        hasher.update(str(tuple(array.shape)).encode())
        hasher.update(array.tobytes())
    body = {key: value for key, value in metadata.items() if key != "sha256"}
    hasher.update(json.dumps(body, sort_keys=True).encode())
    return hasher.hexdigest()


def _write_atomic(path: Path, data: bytes) -> None:
    write_atomic(path, lambda handle: handle.write(data))


def expert_bytes(tensors: dict[str, np.ndarray], metadata: dict[str, Any]) -> bytes:
    """Serialise actor tensors and metadata (the format, kind and sha256 fields are filled in here)."""
    tensors = {name: np.ascontiguousarray(value, dtype=np.float32) for name, value in tensors.items()}
    metadata = {**metadata, "format": FORMAT_VERSION, "kind": KIND}
    metadata["sha256"] = _digest(tensors, metadata)
    return save_safetensors_bytes(tensors, metadata={METADATA_KEY: json.dumps(metadata, sort_keys=True)})


def save_expert(
    path: str | os.PathLike,
    tensors: dict[str, np.ndarray],
    metadata: dict[str, Any],
    sidecar: dict[str, Any] | None = None,
) -> str:
    """Write ``path`` (safetensors) and its JSON sidecar atomically; return the file's sha256.

    ``metadata`` needs ``robot``, ``obs_dim``, ``action_dim`` and ``sac_config`` (``actor_hidden``, ``log_std_min``,
    ``log_std_max``); ``sidecar`` adds fields to the JSON file (e.g. ``members`` with their curves).
    """
    path = Path(path)
    data = expert_bytes(tensors, metadata)
    file_sha256 = hashlib.sha256(data).hexdigest()
    stored = json.loads(_read_metadata(data))
    document = {"expert": path.name, "file_sha256": file_sha256, "metadata": stored, **(sidecar or {})}
    # The sidecar first: a present .safetensors always has its JSON.
    _write_atomic(sidecar_path(path), (json.dumps(document, indent=1, sort_keys=True) + "\n").encode())
    _write_atomic(path, data)
    return file_sha256


def _read_metadata(data: bytes) -> str:
    header_size = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + header_size])
    return header["__metadata__"][METADATA_KEY]


def _gelu_tanh(x: np.ndarray) -> np.ndarray:
    return 0.5 * x * (1.0 + np.tanh(_GELU_C * (x + 0.044715 * x * x * x)))


@dataclass
class ExpertPolicy:
    """A loaded expert actor (float64 NumPy weights) and its metadata.

    Attributes:
        weights: ``actor/…`` weight ``[in, out]`` and bias ``[out]`` arrays.
        metadata: the verified metadata (robot, sizes, SAC config, training record, ``sha256``).
    """

    weights: dict[str, np.ndarray]
    metadata: dict[str, Any]

    @property
    def obs_dim(self) -> int:
        return int(self.metadata["obs_dim"])

    @property
    def action_dim(self) -> int:
        return int(self.metadata["action_dim"])

    @property
    def num_hidden(self) -> int:
        return len(self.metadata["sac_config"]["actor_hidden"])

    def mean_and_log_std(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """μ(s) and the clipped log σ(s) of ``observations`` ``[N, obs]`` (float64), as in training."""
        x = np.asarray(observations, dtype=np.float64)
        for layer in range(self.num_hidden):
            x = _gelu_tanh(x @ self.weights[f"actor/trunk/{layer}/w"] + self.weights[f"actor/trunk/{layer}/b"])
        mean = x @ self.weights["actor/mean/w"] + self.weights["actor/mean/b"]
        log_std = x @ self.weights["actor/log_std/w"] + self.weights["actor/log_std/b"]
        config = self.metadata["sac_config"]
        return mean, np.clip(log_std, config["log_std_min"], config["log_std_max"])

    def actions(self, observations: np.ndarray) -> np.ndarray:
        """The expert's action at temperature 0, ``tanh(μ(s))``: ``[N, obs]`` → ``[N, A]`` (or ``[obs]`` → ``[A]``)."""
        return np.tanh(self.mean_and_log_std(observations)[0])


def _expected_shapes(metadata: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    hidden = [int(width) for width in metadata["sac_config"]["actor_hidden"]]
    obs_dim, action_dim = int(metadata["obs_dim"]), int(metadata["action_dim"])
    shapes: dict[str, tuple[int, ...]] = {}
    width = obs_dim
    for layer, out in enumerate(hidden):
        shapes[f"actor/trunk/{layer}/w"] = (width, out)
        shapes[f"actor/trunk/{layer}/b"] = (out,)
        width = out
    for head in ("mean", "log_std"):
        shapes[f"actor/{head}/w"] = (width, action_dim)
        shapes[f"actor/{head}/b"] = (action_dim,)
    return shapes


def read_expert(
    data: bytes,
    source: str = "expert",
    robot: str | None = None,
    obs_dim: int | None = None,
    action_dim: int | None = None,
) -> ExpertPolicy:
    """Parse and verify expert bytes; refuse corruption, another robot or other sizes with a clear error."""
    retrain = f"train it again with `{TRAIN_COMMAND}`"
    try:
        tensors = load_safetensors_bytes(data)
        metadata = json.loads(_read_metadata(data))
    except (SafetensorError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise ExpertError(f"{source} is not a readable gcrl-hpo expert file ({exc}); {retrain}") from exc
    if not isinstance(metadata, dict) or metadata.get("kind") != KIND:
        raise ExpertError(f"{source} is not a gcrl-hpo expert policy; {retrain}")
    if metadata.get("format") != FORMAT_VERSION:
        raise ExpertError(f"{source} has format {metadata.get('format')!r}; this gcrl-hpo reads {FORMAT_VERSION}")
    if metadata.get("sha256") != _digest(tensors, metadata):
        raise ExpertError(f"{source} failed its sha256 check: the file is corrupt or was modified; {retrain}")
    expected = {"robot": robot, "obs_dim": obs_dim, "action_dim": action_dim}
    for key, value in expected.items():
        if value is not None and metadata.get(key) != value:
            raise ExpertError(
                f"{source} is an expert with {key}={metadata.get(key)!r}, but {value!r} is needed here "
                f"(robot {metadata.get('robot')}, observation {metadata.get('obs_dim')}, "
                f"action {metadata.get('action_dim')})"
            )
    shapes = _expected_shapes(metadata)
    got = {name: tuple(array.shape) for name, array in tensors.items()}
    if got != shapes:
        raise ExpertError(f"{source} has actor tensors {got}, but its metadata describes {shapes}")
    weights = {name: array.astype(np.float64) for name, array in tensors.items()}
    return ExpertPolicy(weights=weights, metadata=metadata)


def load_expert(path: str | os.PathLike, **expected: Any) -> ExpertPolicy:
    """Read and verify an expert file (see :func:`read_expert` for ``expected``)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise ExpertError(f"expert not found: {path}; train one with `{TRAIN_COMMAND}`")
    return read_expert(path.read_bytes(), source=str(path), **expected)
