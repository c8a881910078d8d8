"""The four agents (GCIQL, GCIVL, QRL, CRL), each with an AWR or (not GCIVL) a DDPG+BC extractor, as batched members.

``make_agent(name, config, obs_dim, action_dim)`` builds one; ``AGENTS`` maps names to classes.
"""

from __future__ import annotations

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.agents.crl import CRL
from gcrl_hpo.agents.gciql import GCIQL
from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.qrl import QRL
from gcrl_hpo.errors import GcrlHpoError

AGENTS: dict[str, type[Agent]] = {cls.name: cls for cls in (GCIQL, GCIVL, QRL, CRL)}


class UnknownAgentError(GcrlHpoError, ValueError):
    """The agent name is not one of the registered agents."""


def agent_class(name: str) -> type[Agent]:
    try:
        return AGENTS[name.lower()]
    except KeyError:
        raise UnknownAgentError(f"unknown agent {name!r}; choose one of {', '.join(sorted(AGENTS))}") from None


def make_agent(name: str, config: AgentConfig | None, obs_dim: int, action_dim: int) -> Agent:
    cls = agent_class(name)
    return cls(config if config is not None else cls.default_config(), obs_dim, action_dim)


__all__ = ["AGENTS", "Agent", "AgentConfig", "UnknownAgentError", "agent_class", "make_agent"]
