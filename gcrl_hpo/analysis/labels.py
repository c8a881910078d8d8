"""Display names: the agents, the policy extractors and the axes as tables and figures show them."""

from __future__ import annotations

__all__ = ["AGENT_LABELS", "AXIS_LABELS", "EXTRACTOR_LABELS", "axis_label"]

#: Display names of the agents.
AGENT_LABELS: dict[str, str] = {
    "gciql": "GCIQL",
    "gcivl": "GCIVL",
    "qrl": "QRL",
    "crl": "CRL",
    "gcbc": "GCBC",
    "hiql": "HIQL",
}
#: Display names of the policy extractors (``AgentConfig.extractor``).
EXTRACTOR_LABELS: dict[str, str] = {"awr": "AWR", "ddpgbc": "DDPG+BC"}
#: Short display names of the axes (any other axis is shown by its name).
AXIS_LABELS: dict[str, str] = {"learning_rate": "η", "awr_temperature": "α", "high_alpha": "α_h", "low_alpha": "α_l"}


def axis_label(name: str) -> str:
    """An axis as the tables show it: η, α, HIQL's α_h and α_l, or its own name (``expectile``,
    ``sampling.value_p_randomgoal``)."""
    return AXIS_LABELS.get(name, name)
