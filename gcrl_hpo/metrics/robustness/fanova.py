"""fANOVA: per-phase hyperparameter importances, their decomposition over every axis, and their cosine distances.

* :func:`fanova_importances`: main-effect importances with Optuna's
  :class:`optuna.importance.FanovaImportanceEvaluator` (normalised, or raw variance fractions V_k/V).
* :func:`fanova_decomposition` (:class:`FanovaDecomposition`): main effects V_k/V and pairwise interactions V_kl/V of
  every axis of a d-dimensional landscape, on the same forest as Optuna's evaluator; its main effects are
  :func:`fanova_importances` ``(normalize=False)``.
* :func:`cosine_distance`, :func:`phase_importance_distances`: the cosine distance 1 − a·b/(‖a‖ ‖b‖) between
  phases' importance vectors, ``[N_phases, N_phases]``.

Both estimators fit the objective y ``[N]`` and the ``[N, d]`` parameter columns that
:func:`~gcrl_hpo.metrics.robustness.inputs.fanova_inputs` prepares (log10 where a column is in ``log_params``).
Optuna and scikit-learn are imported inside the functions that use them.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING

import numpy as np

from gcrl_hpo.metrics.robustness.inputs import fanova_inputs

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FanovaDecomposition",
    "cosine_distance",
    "fanova_decomposition",
    "fanova_importances",
    "phase_importance_distances",
]


def fanova_importances(
    params_df: pd.DataFrame,
    values: object,
    seed: int = 0,
    *,
    log_params: Sequence[str] = ("learning_rate",),
    normalize: bool = True,
    n_trees: int = 64,
    max_depth: int = 64,
) -> dict[str, float]:
    """fANOVA importances of the columns of ``params_df`` for ``values``, with Optuna's FanovaImportanceEvaluator.

    A throwaway in-memory study gets one COMPLETE trial per row of :func:`~.inputs.fanova_inputs` (a
    ``FloatDistribution`` spanning each column's observed range). Optuna's evaluator works on the raw parameter
    values and its marginals integrate uniformly over the distribution's range, so a column named in ``log_params``
    (default ``learning_rate``, which the design samples on a log scale) enters as log10 of its value: the variance
    decomposition is then uniform over the log-scaled range, as in the design and as ConfigSpace/DeepCAVE (the
    paper's tool) treat log hyperparameters.

    With ``normalize`` (default) the importances are Optuna's normalised ones and sum to 1; without it they are the
    raw fractions of variance explained by each single parameter's main effect, and 1 − Σ is the interaction mass
    (the share of variance in higher-order effects). A column that is constant gets 0.

    Args:
        params_df: ``[N, n_params]`` one row per configuration, columns = parameter names.
        values: ``[N]`` the objective (e.g. S̄_t(λ)).
        seed: the evaluator's forest seed (deterministic for a fixed seed).
        log_params: columns to log10-transform. normalize: see above. n_trees, max_depth: Optuna's defaults.

    Returns:
        ``{name: importance}`` in the column order of ``params_df``.
    """
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.importance import FanovaImportanceEvaluator, get_param_importances
    from optuna.trial import create_trial

    names, columns, y = fanova_inputs(params_df, values, log_params)
    distributions = {name: FloatDistribution(float(data.min()), float(data.max())) for name, data in columns.items()}
    previous = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study()
        study.add_trials(
            [
                create_trial(
                    params={name: float(columns[name][i]) for name in names},
                    distributions=distributions,
                    value=float(y[i]),
                )
                for i in range(y.size)
            ]
        )
        evaluator = FanovaImportanceEvaluator(n_trees=n_trees, max_depth=max_depth, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            raw = get_param_importances(study, evaluator=evaluator, normalize=normalize)
    finally:
        optuna.logging.set_verbosity(previous)
    return {name: float(raw.get(name, 0.0)) for name in names}


def _as_vectors(a: Mapping[str, float] | object, b: Mapping[str, float] | object) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        keys = list(dict.fromkeys([*a.keys(), *b.keys()]))
        return (np.array([float(a.get(k, 0.0)) for k in keys]), np.array([float(b.get(k, 0.0)) for k in keys]))
    if isinstance(a, Mapping) or isinstance(b, Mapping):
        raise TypeError("cosine_distance takes two mappings or two arrays")
    u, v = np.asarray(a, dtype=float).reshape(-1), np.asarray(b, dtype=float).reshape(-1)
    if u.shape != v.shape:
        raise ValueError(f"vectors differ in length: {u.size} vs {v.size}")
    return u, v


def cosine_distance(a: Mapping[str, float] | object, b: Mapping[str, float] | object) -> float:
    """``1 − a·b / (‖a‖ ‖b‖)`` between two importance vectors (0 for the same direction, 1 for orthogonal ones).

    Mappings ``{name: importance}`` are aligned by name (a name missing on one side counts as 0); arrays must have
    equal length. NaN if either vector is zero.
    """
    u, v = _as_vectors(a, b)
    norm = np.linalg.norm(u) * np.linalg.norm(v)
    if norm == 0:
        return float("nan")
    return float(max(0.0, 1.0 - float(u @ v) / norm))


def phase_importance_distances(importances: Sequence[Mapping[str, float]]) -> np.ndarray:
    """``[N_phases, N_phases]`` cosine distances between the phases' importance vectors.

    The adjacent-phase changes t → t + 1 are ``np.diag(matrix, 1)``.
    """
    n = len(importances)
    matrix = np.zeros((n, n))
    for i, j in combinations(range(n), 2):
        matrix[i, j] = matrix[j, i] = cosine_distance(importances[i], importances[j])
    return matrix


@dataclass(frozen=True)
class FanovaDecomposition:
    """fANOVA variance fractions of one objective over the axes: main effects and pairwise interactions.

    Attributes:
        main: ``{axis: V_k / V}``, the fraction of the variance explained by axis k alone (Optuna's unnormalised
            fANOVA importance).
        pairs: ``{(axis_k, axis_l): V_kl / V}`` for k < l in axis order, the fraction explained by the pure pairwise
            interaction (the variance of the two-axis marginal minus both main effects).
    """

    main: dict[str, float]
    pairs: dict[tuple[str, str], float]

    @property
    def interaction(self) -> float:
        """The whole interaction mass 1 − Σ_k V_k/V (pairwise and higher-order), as the (η, α) table reports it."""
        return max(0.0, 1.0 - sum(self.main.values()))

    @property
    def pairwise(self) -> float:
        """Σ_{k<l} V_kl/V."""
        return float(sum(self.pairs.values()))

    @property
    def higher_order(self) -> float:
        """What neither the main effects nor the pairwise interactions explain: max(0, 1 − Σ V_k/V − Σ V_kl/V)."""
        return max(0.0, 1.0 - sum(self.main.values()) - self.pairwise)

    def vector(self) -> dict[str, float]:
        """The whole importance vector: every main effect, every pair (``"a×b"``) and the higher-order rest."""
        return {
            **self.main,
            **{f"{a}×{b}": value for (a, b), value in self.pairs.items()},
            "higher_order": self.higher_order,
        }


def _tree_leaves(tree: object, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leaves of a fitted sklearn tree as boxes within ``bounds [p, 2]``: ``lo [L, p]``, ``hi [L, p]``,
    ``value [L]``."""
    feature, threshold = tree.feature, tree.threshold
    left, right, value = tree.children_left, tree.children_right, tree.value[:, 0, 0]
    los, his, values = [], [], []
    stack = [(0, bounds[:, 0].copy(), bounds[:, 1].copy())]
    while stack:
        node, lo, hi = stack.pop()
        f = feature[node]
        if f < 0:
            los.append(lo)
            his.append(hi)
            values.append(float(value[node]))
            continue
        t = threshold[node]
        left_hi, right_lo = hi.copy(), lo.copy()
        left_hi[f], right_lo[f] = min(hi[f], t), max(lo[f], t)
        stack.append((int(left[node]), lo, left_hi))
        stack.append((int(right[node]), right_lo, hi))
    return np.array(los), np.array(his), np.array(values)


def _marginal_variance(
    lo: np.ndarray, hi: np.ndarray, value: np.ndarray, bounds: np.ndarray, splits: list[np.ndarray], axes: Sequence[int]
) -> float:
    """Var over uniform x_S of the marginal f_S(x_S) = E_{x_rest}[f(x)] of a tree's piecewise-constant f (S = ``axes``,
    one or two features): f_S is constant on the cells between the tree's split points of S."""
    span = bounds[:, 1] - bounds[:, 0]
    rest = [d for d in range(lo.shape[1]) if d not in axes]
    share = value * np.prod((hi[:, rest] - lo[:, rest]) / span[rest], axis=1)  # v_l × its non-S volume fraction
    members, sizes = [], []
    for d in axes:
        points = np.concatenate([[bounds[d, 0]], splits[d], [bounds[d, 1]]])
        mids = 0.5 * (points[1:] + points[:-1])
        members.append(((lo[:, d, None] < mids) & (mids < hi[:, d, None])).astype(float))
        sizes.append(np.diff(points) / span[d])
    if len(axes) == 1:
        marginal, weight = share @ members[0], sizes[0]
    else:
        marginal = np.einsum("l,li,lj->ij", share, members[0], members[1])
        weight = np.outer(sizes[0], sizes[1])
    mean = float(np.sum(weight * marginal))
    return float(np.sum(weight * (marginal - mean) ** 2))


def fanova_decomposition(
    params_df: pd.DataFrame,
    values: object,
    seed: int = 0,
    *,
    log_params: Sequence[str] = ("learning_rate",),
    n_trees: int = 64,
    max_depth: int = 64,
    pairs: bool = True,
) -> FanovaDecomposition:
    """fANOVA over every column of ``params_df``: main effects and pairwise interactions (Hutter et al. 2014).

    The forest is Optuna's :class:`~optuna.importance.FanovaImportanceEvaluator`'s (scikit-learn's
    RandomForestRegressor with ``n_trees`` trees, ``max_depth``, min_samples_split 2, min_samples_leaf 1,
    ``random_state=seed``, the columns in Optuna's order, by name) on the same inputs as :func:`fanova_importances`
    (:func:`~.inputs.fanova_inputs`: ``log_params`` as log10; each column's range its observed [min, max]), so the
    main effects equal
    :func:`fanova_importances` ``(normalize=False)``. Per tree, with V its variance over the uniform box and V_S the
    variance of the marginal over the features S, the main effect is V_k/V and the pairwise interaction
    (V_kl − V_k − V_l)/V (clipped at 0); each is the mean over the trees with V > 0. A constant column gets 0.

    Args:
        params_df: ``[N, d]`` one row per configuration, columns = axis names (in axis order).
        values: ``[N]`` the objective. seed: the forest seed. log_params: columns to log10-transform.
        n_trees, max_depth: Optuna's defaults. pairs: also compute the pairwise interactions.

    Returns:
        :class:`FanovaDecomposition` (axes in the column order of ``params_df``).
    """
    from sklearn.ensemble import RandomForestRegressor

    names, columns, y = fanova_inputs(params_df, values, log_params)
    active = sorted(name for name in names if np.ptp(columns[name]) > 0)  # Optuna's order; constant columns: 0
    main = dict.fromkeys(names, 0.0)
    pair_names = list(combinations(names, 2)) if pairs else []
    pair_values = dict.fromkeys(pair_names, 0.0)
    if not active:
        return FanovaDecomposition(main, pair_values)
    x = np.column_stack([columns[name] for name in active])
    bounds = np.column_stack([x.min(axis=0), x.max(axis=0)])
    forest = RandomForestRegressor(
        n_estimators=n_trees, max_depth=max_depth, min_samples_split=2, min_samples_leaf=1, random_state=seed
    ).fit(x, y)
    position = {name: i for i, name in enumerate(active)}
    fractions_main: dict[str, list[float]] = {name: [] for name in active}
    fractions_pair: dict[tuple[str, str], list[float]] = {
        pair: [] for pair in pair_names if pair[0] in position and pair[1] in position
    }
    for estimator in forest.estimators_:
        tree = estimator.tree_
        lo, hi, leaf_values = _tree_leaves(tree, bounds)
        volume = np.prod((hi - lo) / (bounds[:, 1] - bounds[:, 0]), axis=1)
        total = float(np.sum(volume * (leaf_values - np.sum(volume * leaf_values)) ** 2))
        if not total > 0:
            continue
        split = tree.feature >= 0
        splits = [np.unique(tree.threshold[split & (tree.feature == d)]) for d in range(len(active))]
        own = {name: _marginal_variance(lo, hi, leaf_values, bounds, splits, [position[name]]) for name in active}
        for name in active:
            fractions_main[name].append(own[name] / total)
        for a, b in fractions_pair:
            joint = _marginal_variance(lo, hi, leaf_values, bounds, splits, [position[a], position[b]])
            fractions_pair[(a, b)].append(max(0.0, joint - own[a] - own[b]) / total)
    if not any(fractions_main.values()):
        raise RuntimeError("Encountered zero total variance in all trees.")
    for name, fractions in fractions_main.items():
        main[name] = float(np.mean(fractions))
    for pair, fractions in fractions_pair.items():
        pair_values[pair] = float(np.mean(fractions))
    return FanovaDecomposition(main, pair_values)
