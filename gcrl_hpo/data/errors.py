"""Errors of the data layer. Each message names the problem and what to do about it."""

from __future__ import annotations

from gcrl_hpo.errors import GcrlHpoError


class DatasetError(GcrlHpoError):
    """Base class of every data-layer error; the CLI prints its message and exits with code 2."""


class UnknownDatasetError(DatasetError, ValueError):
    """The name is not an OGBench dataset."""


class DatasetMissingError(DatasetError, FileNotFoundError):
    """A dataset file is not in the dataset directory and could not be downloaded."""


class DatasetValidationError(DatasetError, ValueError):
    """A dataset file is unreadable or its arrays break OGBench's format (names the file and the key)."""

    def __init__(self, path: str, key: str | None, problem: str):
        where = f"{path}" if key is None else f"{path} [{key}]"
        super().__init__(f"invalid dataset {where}: {problem}")
        self.path = path
        self.key = key
        self.problem = problem


class DatasetExistsError(DatasetError, FileExistsError):
    """Generation would overwrite an existing dataset file."""


class GenerationUnsupportedError(DatasetError, NotImplementedError):
    """The dataset cannot be generated offline (it needs an expert policy that OGBench does not ship)."""
