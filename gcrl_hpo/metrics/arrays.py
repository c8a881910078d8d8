"""Input validation shared by the extraction-diagnostic modules (:mod:`gcrl_hpo.metrics.goal_discrimination`,
:mod:`gcrl_hpo.metrics.awr_concentration`, :mod:`gcrl_hpo.metrics.sensitivity`, :mod:`gcrl_hpo.metrics.rank_stability`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_vector"]


def as_vector(values: object, name: str) -> np.ndarray:
    """``values`` as a 1-D float array that is non-empty and holds no NaN.

    Args:
        values: anything :func:`numpy.asarray` reads as a 1-D array. name: what the error messages call it.

    Returns:
        A float array of shape ``[n]``, n ≥ 1 (a new array unless ``values`` already is a float one).

    Raises:
        ValueError: if ``values`` is not 1-D, is empty or holds NaN.
    """
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if np.isnan(array).any():
        raise ValueError(f"{name} holds NaN")
    return array
