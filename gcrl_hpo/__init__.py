"""gcrl-hpo: trainability landscapes for offline goal-conditioned RL as Optuna studies."""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["__version__", "load_results"]


def load_results(storage: Any, landscape: str | list[str], diagnostics: str = "auto") -> Any:
    """The tidy results of ``landscape`` as a :class:`pandas.DataFrame`, one row per (landscape, phase, configuration,
    seed), the same as ``gcrl-hpo export``: see :func:`gcrl_hpo.analysis.export.load_results`.

    ``storage`` is an Optuna storage or its URL (``sqlite:///gcrl-hpo-data/gcrl_hpo.db``, ``postgresql://…``), or
    ``None`` for the default storage of the working directory.
    """
    from gcrl_hpo.analysis.export import load_results as _load_results  # pandas and Optuna only when called

    return _load_results(storage, landscape, diagnostics)
