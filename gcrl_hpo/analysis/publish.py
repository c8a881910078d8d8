"""Put a landscape's headline metrics and the report's figures where optuna-dashboard shows them.

Each phase study gets the user attribute ``landscape_metrics`` (max and mean of the seed-mean success S̄_t, ρ_0.9,
ρ_0.8, configurations done), next to Optuna's own contour and importance plots; every PNG figure of the report is
uploaded as an artifact of each phase study; ``landscape_metrics["figures"]`` records each figure's sha256, so
re-publishing the same figure uploads nothing and a changed figure is attached anew.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import optuna
from optuna.artifacts import get_all_artifact_meta

from gcrl_hpo.analysis.breadth import landscape_breadth
from gcrl_hpo.storage.artifacts import sha256_hex, upload_bytes
from gcrl_hpo.storage.schema import StudyAttr, completed_configs, study_name


def phase_metrics(study: optuna.Study) -> dict[str, Any] | None:
    """The headline metrics of one phase study, or ``None`` if no configuration is complete yet."""
    values = [float(trial.value) for trial in completed_configs(study, strict=False).values()]
    if not values:
        return None
    breadth = landscape_breadth(values)
    return {
        "max_success": breadth.max_success,
        "mean_success": breadth.mean_success,
        "rho_0.9": breadth.rho[0.9],
        "rho_0.8": breadth.rho[0.8],
        "configs_done": breadth.n_configs,
    }


def publish_landscape(storage: Any, store: Any, landscape: str, figures: list[Path]) -> list[str]:
    """Write ``landscape_metrics`` into every phase study of ``landscape`` and attach ``figures`` (PNG paths).

    Returns the names of the studies updated.
    """
    updated = []
    phase = 1
    while True:
        try:
            study = optuna.load_study(study_name=study_name(landscape, phase), storage=storage)
        except KeyError:
            break
        metrics = phase_metrics(study) or {}
        published = dict((study.user_attrs.get(StudyAttr.LANDSCAPE_METRICS) or {}).get("figures", {}))
        attached = {meta.filename for meta in get_all_artifact_meta(study, storage=storage)}
        for figure in figures:
            data = figure.read_bytes()
            digest = sha256_hex(data)
            if figure.name in attached and published.get(figure.name) == digest:
                continue
            upload_bytes(study, store, data, figure.name, storage)
            published[figure.name] = digest
        study.set_user_attr(StudyAttr.LANDSCAPE_METRICS, {**metrics, "figures": published})
        updated.append(study.study_name)
        phase += 1
    return updated
