"""The agent classes by name: ``make_agent(name, config, obs_dim, action_dim)`` builds one; ``AGENTS`` maps names to
classes (the names alone, without torch: :data:`gcrl_hpo.agents.config.AGENT_NAMES`)."""

from __future__ import annotations

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.agents.config import AgentConfig, check_agent_name
from gcrl_hpo.agents.crl import CRL
from gcrl_hpo.agents.gcbc import GCBC
from gcrl_hpo.agents.gciql import GCIQL
from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.hiql import HIQL
from gcrl_hpo.agents.qrl import QRL

AGENTS: dict[str, type[Agent]] = {cls.name: cls for cls in (GCIQL, GCIVL, QRL, CRL, GCBC, HIQL)}


def agent_class(name: str) -> type[Agent]:
    return AGENTS[check_agent_name(name)]


def make_agent(name: str, config: AgentConfig | None, obs_dim: int, action_dim: int) -> Agent:
    cls = agent_class(name)
    return cls(config if config is not None else cls.default_config(), obs_dim, action_dim)


__all__ = ["AGENTS", "agent_class", "make_agent"]
