"""The trials a ``gcrl-hpo diagnose`` run recomputes: each trial's own configuration and agent (as its worker trained
it), and its checkpoints from the artifact store, checked against both."""

from __future__ import annotations

import math
from typing import Any

import optuna

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.data.loading import OfflineData
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.axes import structure_key
from gcrl_hpo.landscape.design import DesignPoint, design_from_dicts
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.phase_job import build_agent, point_config
from gcrl_hpo.orchestration.worker import trial_point
from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes
from gcrl_hpo.storage.schema import StudyAttr, trial_record
from gcrl_hpo.training.checkpoint import CheckpointError, MemberCheckpoint, read_member_checkpoint

__all__ = ["TrialConfigurations", "load_trial_checkpoints"]


class TrialConfigurations:
    """Every trial's own configuration and one agent per network structure (what its worker trained with).

    A trial's configuration is the spec's agent config with its design point's values (a tuning study has no design:
    its params), exactly as the worker resolved it (:func:`~gcrl_hpo.orchestration.worker.trial_point`,
    :func:`~gcrl_hpo.orchestration.phase_job.point_config`); trials of one :func:`structure_key` share one agent, the
    batch agent their worker built (:func:`~gcrl_hpo.orchestration.phase_job.build_agent`)."""

    def __init__(self, spec: LandscapeSpec, data: OfflineData) -> None:
        self.spec, self.data = spec, data
        self.agents: dict[Any, Agent] = {}
        self.resolved: dict[tuple[str, int], tuple[AgentConfig, Any]] = {}
        self.designs: dict[str, dict[int, DesignPoint]] = {}

    def add_design(self, study: optuna.Study) -> None:
        records = study.user_attrs.get(StudyAttr.DESIGN) or []
        self.designs[study.study_name] = {point.index: point for point in design_from_dicts(records)}

    def of(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> tuple[AgentConfig, Any, Agent]:
        """``(the trial's configuration, its structure key, the agent of its structure)``; :class:`GcrlHpoError`
        when its configuration cannot be read."""
        key = (study.study_name, trial.number)
        if key not in self.resolved:
            try:
                point = trial_point(self.spec, trial, self.designs.get(study.study_name, {}))
                config = point_config(self.spec, point)
            except (KeyError, ValueError, TypeError) as err:
                raise GcrlHpoError(f"trial {trial.number}: its configuration cannot be read ({err})") from None
            structure = structure_key(config)
            if structure not in self.agents:
                self.agents[structure] = build_agent(self.spec, self.data, [point])
            self.resolved[key] = (config, structure)
        config, structure = self.resolved[key]
        return config, structure, self.agents[structure]


def _close(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=0.0)


def load_trial_checkpoints(
    store: Any, trial: optuna.trial.FrozenTrial, agent: Agent, config: AgentConfig | None = None
) -> tuple[list[MemberCheckpoint], str]:
    """The trial's checkpoints in seed order, or ``([], why)`` when they cannot be read.

    Each must be of ``agent`` (its name, dimensions and parameter count: a configuration of another width is refused)
    and, with ``config`` (the trial's configuration), have been trained with its w_max (the member's own ``hyper``
    value, else its batch's ``agent_config``)."""
    record = trial_record(trial)
    if not record.checkpoints:
        return [], "no checkpoints recorded"
    out = []
    for seed in record.seeds:
        source = f"checkpoint of trial {trial.number} seed {seed}"
        try:
            ref = record.checkpoint(seed)
            data = download_bytes(store, ref.artifact_id, ref.sha256)
            checkpoint = read_member_checkpoint(
                data,
                source=source,
                agent=agent.name,
                obs_dim=agent.obs_dim,
                action_dim=agent.action_dim,
                num_params=agent.layout.total,
            )
            if config is not None:
                trained = _trained_w_max(checkpoint)
                if trained is not None and not _close(trained, config.w_max):
                    return [], (
                        f"{source} was trained with w_max = {trained:g}, but the trial's configuration has "
                        f"w_max = {config.w_max:g}"
                    )
            out.append(checkpoint)
        except ArtifactError as err:
            return [], f"checkpoint of seed {seed} not in the artifact store (not retained?): {err}"
        except (CheckpointError, GcrlHpoError) as err:
            return [], str(err)
    return out, ""


def _trained_w_max(checkpoint: MemberCheckpoint) -> float | None:
    """The w_max a checkpoint's member trained with: its own (``Member.hyper``), else its batch's agent config."""
    own = dict(checkpoint.metadata.get("member", {}).get("hyper") or [])
    if "w_max" in own:
        return float(own["w_max"])
    stored = checkpoint.metadata.get("agent_config") or {}
    return float(stored["w_max"]) if "w_max" in stored else None
