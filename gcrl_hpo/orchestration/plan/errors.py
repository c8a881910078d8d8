"""The error a plan raises when it cannot be made as asked."""

from __future__ import annotations

from gcrl_hpo.errors import GcrlHpoError

__all__ = ["PlanError"]


class PlanError(GcrlHpoError):
    """A plan cannot be made as asked (a device this machine lacks, a bad worker count)."""
