"""The storage suite runs on both backends: a fresh SQLite file and a fresh PostgreSQL database per test."""

from __future__ import annotations

import pytest


@pytest.fixture(params=["sqlite", "postgresql"])
def storage_url(request, tmp_path) -> str:
    """An empty storage URL of each backend (PostgreSQL via the session cluster, a new database per test)."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    return request.getfixturevalue("fresh_postgres_url")
