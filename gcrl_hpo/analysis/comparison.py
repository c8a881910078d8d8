"""Agents side by side on one dataset: one figure that compares their landscapes' breadth and success.

:func:`agents_comparison_figure` draws, for every landscape of one environment at its target phase, two curves:

* **breadth**: the ε-optimality mass ρ_ε (:func:`~gcrl_hpo.metrics.breadth.epsilon_mass`, the share of
  configurations within ε of the landscape's best) for ε from 0 to 1, the paper's ρ_0.9 and ρ_0.8 marked: a broad
  landscape stays high as ε nears 1, a needle drops at once;
* **success profile**: the configurations' seed-mean success S̄(λ) sorted from best to worst against the share of
  configurations, the absolute scale the relative ρ_ε leaves out.

``stats`` holds per landscape the area under its ρ_ε curve (the mean of ρ_ε over the ε grid) and its best success.
Table 1 (``final_landscape``) is the same comparison as numbers, one row per landscape.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.lines import Line2D

from gcrl_hpo.analysis.figure_common import FigureResult, new_figure
from gcrl_hpo.analysis.loading import LandscapeData
from gcrl_hpo.metrics.breadth import epsilon_mass

__all__ = ["EPSILON_GRID", "agents_comparison_figure"]

#: The ε values of the breadth curve.
EPSILON_GRID = np.linspace(0.0, 1.0, 101)
_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray")


def _label(land: LandscapeData, members: Sequence[tuple[LandscapeData, int]]) -> str:
    """The algorithm, with the landscape's name where two landscapes share one algorithm."""
    same = sum(1 for other, _ in members if other.algorithm == land.algorithm)
    return land.algorithm if same == 1 else f"{land.algorithm} ({land.name})"


def agents_comparison_figure(members: Sequence[tuple[LandscapeData, int]]) -> FigureResult:
    """The breadth and success-profile panels of ``members`` ``(landscape, phase)``, all of one environment."""
    missing: list[str] = []
    curves = []
    for land, phase in members:
        success = land.phase_results(phase)["value"].to_numpy(float)
        success = success[np.isfinite(success)]
        if success.size == 0:
            missing.append(f"{land.name} phase {phase}: no finite success")
            continue
        rho = np.array([epsilon_mass(success, eps) for eps in EPSILON_GRID])
        curves.append((_label(land, members), phase, np.sort(success)[::-1], rho))
    if not curves:
        return FigureResult(None, missing)
    figure = new_figure(8.0, 3.4)
    breadth, profile = figure.subplots(1, 2)
    stats: dict[str, float] = {}
    for index, (label, _, ordered, rho) in enumerate(curves):
        color = _PALETTE[index % len(_PALETTE)]
        breadth.plot(EPSILON_GRID, rho, color=color, linewidth=1.5)
        share = (np.arange(ordered.size) + 0.5) / ordered.size
        profile.plot(share, ordered, color=color, linewidth=1.5, marker="o", markersize=2.5)
        stats[f"rho_area {label}"] = float(rho.mean())
        stats[f"max_success {label}"] = float(ordered[0])
    for eps in (0.8, 0.9):
        breadth.axvline(eps, color="black", linewidth=0.6, linestyle=":")
    breadth.set_xlabel("ε (share of the best success)", fontsize=8)
    breadth.set_ylabel("ρ_ε: share of configurations ≥ ε · best", fontsize=8)
    breadth.set_ylim(-0.02, 1.02)
    breadth.set_title("breadth (ρ_0.8, ρ_0.9 dotted)", fontsize=9)
    profile.set_xlabel("share of configurations, best first", fontsize=8)
    profile.set_ylabel("seed-mean success S̄(λ)", fontsize=8)
    profile.set_ylim(-0.02, 1.02)
    profile.set_title("success profile", fontsize=9)
    for ax in (breadth, profile):
        ax.tick_params(labelsize=7)
    handles = [
        Line2D([], [], color=_PALETTE[i % len(_PALETTE)], label=f"{label} (phase {phase})")
        for i, (label, phase, _, _) in enumerate(curves)
    ]
    figure.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 3), fontsize=8, frameon=False)
    environments = sorted({land.environment for land, _ in members})
    figure.suptitle(f"{', '.join(environments)}: the agents' landscapes", fontsize=10)
    return FigureResult(figure, missing, stats)
