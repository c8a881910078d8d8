"""Where a landscape's numbers come from: the code, the libraries and the machine, as one JSON-able dict.

The manager records it on every phase study it creates (study attribute ``provenance``: the machine that opened the
phase; a worker's own host is its trials' ``worker`` attribute), ``report`` prints it in ``analysis.json`` and
``index.md``, and ``gcrl-hpo --version --verbose`` prints this machine's. Versions are read from the installed
distributions' metadata (nothing is imported for them); the git revision only when gcrl-hpo runs from a checkout.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["LIBRARIES", "provenance"]

#: The distributions whose versions decide a landscape's numbers, by the names they are installed under.
LIBRARIES = ("torch", "optuna", "ogbench", "mujoco", "numpy", "gymnasium")


def _version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def _git_revision() -> str | None:
    """The checkout's commit (``+dirty`` with uncommitted changes) when gcrl-hpo runs from one; else ``None``."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "") if commit else None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _device_name(device: str | None) -> str | None:
    if not device or not device.startswith("cuda"):
        return None
    torch = sys.modules.get("torch")  # only when torch is loaded already (a worker, a manager that trains)
    if torch is None or not torch.cuda.is_available():
        return None
    return torch.cuda.get_device_name(torch.device(device))


def provenance(device: str | None = None) -> dict[str, Any]:
    """This process's provenance: gcrl-hpo's version and git revision, Python's, the libraries' (:data:`LIBRARIES`),
    the platform, the CPU model and core count, and ``device`` (with the GPU's name when it is CUDA)."""
    return {
        "gcrl_hpo": _version("gcrl-hpo") or "unknown",
        "git_revision": _git_revision(),
        "python": platform.python_version(),
        "libraries": {name: _version(name) for name in LIBRARIES},
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "device": device,
        "device_name": _device_name(device),
    }
