"""The errors of the storage schema: a value or a stored attribute that breaks it, a landscape the storage does not
hold, and a configuration with more than one result in a phase."""

from __future__ import annotations

from gcrl_hpo.storage.urls import StorageError

__all__ = ["DuplicateResultError", "LandscapeNotFoundError", "SchemaError"]


class SchemaError(StorageError, ValueError):
    """A value does not follow the storage schema (writing), or the storage holds something that does not (reading)."""


class LandscapeNotFoundError(StorageError):
    """The storage holds no phase study of the named landscape; the message lists the landscapes it does hold."""


class DuplicateResultError(SchemaError):
    """A phase holds more than one COMPLETE trial for one configuration (a configuration counts exactly once)."""
