"""OGBench dataset names: which exist, which environment each belongs to, and which can be generated offline.

A dataset name has the form ``[visual-]<env>-<size>-<type>-v0`` (``antmaze-large-navigate-v0``,
``cube-single-play-v0``, ``scene-play-v0``, ``puzzle-3x3-noisy-v0``). Its evaluation environment is the name without
the dataset type (``antmaze-large-v0``), exactly as OGBench's ``make_env_and_datasets`` derives it.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from gcrl_hpo.data.errors import UnknownDatasetError

_MAZE_TYPES = {
    "pointmaze": {
        "medium": ("navigate", "stitch"),
        "large": ("navigate", "stitch"),
        "giant": ("navigate", "stitch"),
        "teleport": ("navigate", "stitch"),
    },
    "antmaze": {
        "medium": ("navigate", "stitch", "explore"),
        "large": ("navigate", "stitch", "explore"),
        "giant": ("navigate", "stitch"),
        "teleport": ("navigate", "stitch", "explore"),
    },
    "humanoidmaze": {
        "medium": ("navigate", "stitch"),
        "large": ("navigate", "stitch"),
        "giant": ("navigate", "stitch"),
    },
    "antsoccer": {"arena": ("navigate", "stitch"), "medium": ("navigate", "stitch")},
}
_MANIP_TYPES = {
    "cube": {size: ("play", "noisy") for size in ("single", "double", "triple", "quadruple")},
    "scene": {"": ("play", "noisy")},
    "puzzle": {size: ("play", "noisy") for size in ("3x3", "4x4", "4x5", "4x6")},
}
_VISUAL_FAMILIES = {"antmaze", "humanoidmaze", "cube", "scene", "puzzle"}

# Families whose data OGBench collects with scripted oracles shipped in the ogbench package.
ORACLE_FAMILIES = ("pointmaze", "cube", "scene", "puzzle")
# Families whose data OGBench collects with trained expert policies that the package does not ship.
EXPERT_POLICY_FAMILIES = ("antmaze", "humanoidmaze", "antsoccer")


@dataclass(frozen=True)
class DatasetName:
    """A parsed OGBench dataset name.

    Attributes:
        name: the full dataset name, e.g. ``pointmaze-medium-navigate-v0``.
        env_name: the evaluation environment's gymnasium id, e.g. ``pointmaze-medium-v0``.
        family: ``pointmaze``, ``antmaze``, ``humanoidmaze``, ``antsoccer``, ``cube``, ``scene`` or ``puzzle``.
        size: the maze size, cube count or puzzle size (``""`` for scene).
        dataset_type: ``navigate``, ``stitch``, ``explore``, ``play`` or ``noisy``.
        visual: whether observations are 64×64 images.
    """

    name: str
    env_name: str
    family: str
    size: str
    dataset_type: str
    visual: bool

    @property
    def is_maze(self) -> bool:
        return self.family in _MAZE_TYPES

    @property
    def generatable(self) -> bool:
        """Whether ``gcrl-hpo data generate`` can write this dataset from OGBench's own scripted oracles."""
        return self.family in ORACLE_FAMILIES and not self.visual


def _all_names() -> dict[str, DatasetName]:
    names: dict[str, DatasetName] = {}
    for table in (_MAZE_TYPES, _MANIP_TYPES):
        for family, sizes in table.items():
            for size, dataset_types in sizes.items():
                for dataset_type in dataset_types:
                    for visual in (False, True):
                        if visual and family not in _VISUAL_FAMILIES:
                            continue
                        stem = "-".join(part for part in (family, size) if part)
                        prefix = "visual-" if visual else ""
                        name = f"{prefix}{stem}-{dataset_type}-v0"
                        env_name = f"{prefix}{stem}-v0"
                        names[name] = DatasetName(name, env_name, family, size, dataset_type, visual)
    return names


KNOWN_DATASETS: dict[str, DatasetName] = _all_names()


def parse_dataset_name(name: str) -> DatasetName:
    """Parse an OGBench dataset name; raise :class:`UnknownDatasetError` naming close matches if it is not one."""
    parsed = KNOWN_DATASETS.get(name)
    if parsed is not None:
        return parsed
    close = difflib.get_close_matches(name, list(KNOWN_DATASETS), n=3, cutoff=0.6)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise UnknownDatasetError(
        f"unknown OGBench dataset {name!r}.{hint} Dataset names look like 'pointmaze-medium-navigate-v0', "
        f"'antmaze-large-navigate-v0', 'cube-single-play-v0' or 'scene-play-v0'; "
        f"`gcrl-hpo data list` prints all {len(KNOWN_DATASETS)}."
    )
