"""The agents' configuration, without torch: what a spec, the CLI and the analysis read about an agent.

* :data:`AGENT_NAMES`, :func:`check_agent_name` — the registered agents (their classes:
  :mod:`gcrl_hpo.agents.registry`);
* :class:`AgentConfig` — the hyperparameters a landscape does not sweep, and :func:`default_agent_config`, OGBench's
  defaults per agent;
* :data:`PRECISIONS`, :func:`check_precision` — the training precisions (what each does:
  :mod:`gcrl_hpo.agents.precision`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.errors import GcrlHpoError

#: The agents, by name (each is one module of :mod:`gcrl_hpo.agents`).
AGENT_NAMES: tuple[str, ...] = ("gciql", "gcivl", "qrl", "crl", "gcbc", "hiql")
#: OGBench's default AWR temperature α per agent (GCBC has none: its α is pinned at 0, AWR with every weight 1).
DEFAULT_AWR_TEMPERATURE: dict[str, float] = {
    "gciql": 3.0,
    "gcivl": 10.0,
    "qrl": 3.0,
    "crl": 3.0,
    "gcbc": 0.0,
    "hiql": 3.0,  # both levels' (OGBench's low_alpha = high_alpha = 3.0)
}
#: OGBench's defaults that differ from :class:`AgentConfig`'s, per agent.
DEFAULT_OVERRIDES: dict[str, dict[str, Any]] = {"hiql": {"expectile": 0.7}}
#: The agents that learn no value (no advantage, no goal score) and take no α: a landscape of one pins α, its
#: diagnostics are not computed and the analysis prints them n/a (the classes say it too:
#: :attr:`~gcrl_hpo.agents.base.Agent.has_value`, :attr:`~gcrl_hpo.agents.base.Agent.uses_temperature`).
VALUE_FREE_AGENTS: frozenset[str] = frozenset({"gcbc"})
#: The agents with two AWR levels (HIQL): their trials carry each level's ESS, Top-5 and Sat as well
#: (:attr:`~gcrl_hpo.agents.base.Agent.hierarchical`).
HIERARCHICAL_AGENTS: frozenset[str] = frozenset({"hiql"})


class UnknownAgentError(GcrlHpoError, ValueError):
    """The agent name is not one of the registered agents."""


def check_agent_name(name: str) -> str:
    """``name`` in lower case if it is a registered agent; :class:`UnknownAgentError` naming the choices otherwise."""
    key = str(name).lower()
    if key not in AGENT_NAMES:
        raise UnknownAgentError(f"unknown agent {name!r}; choose one of {', '.join(sorted(AGENT_NAMES))}")
    return key


#: Policy-extraction rules (:mod:`gcrl_hpo.agents.awr`, :mod:`gcrl_hpo.agents.ddpgbc`).
EXTRACTORS = ("awr", "ddpgbc")


@dataclass(frozen=True)
class AgentConfig:
    """Hyperparameters not swept by a landscape (OGBench's defaults, AWR actor everywhere; paper Table "defaults").

    ``learning_rate`` and ``awr_temperature`` are the defaults of the swept pair (η, α); a landscape overrides them per
    member. ``extractor`` is the policy-extraction rule: ``"awr"`` (the paper's, the default) or ``"ddpgbc"``
    (OGBench's default for GCIQL, QRL and CRL; GCIVL has no Q function and supports only AWR). α is the extractor's:
    the AWR temperature for ``"awr"``, the behaviour-cloning coefficient for ``"ddpgbc"`` (the field keeps its name,
    so stored configurations load unchanged; OGBench's DDPG+BC defaults are α = 0.3 GCIQL, 0.003 QRL, 0.1 CRL).
    Fields an agent does not use are ignored by it. HIQL's: ``rep_dim`` (φ's size), ``subgoal_steps`` (k of the
    low-level goals) and ``high_alpha`` / ``low_alpha``, the temperature of one level where it is not the member's α
    (``None``, the default: both levels take α).
    """

    actor_hidden: tuple[int, ...] = (512, 512, 512)
    value_hidden: tuple[int, ...] = (512, 512, 512)
    layer_norm: bool = True
    batch_size: int = 1024
    learning_rate: float = 3e-4
    awr_temperature: float = 3.0
    w_max: float = 100.0
    discount: float = 0.99
    tau: float = 0.005
    expectile: float = 0.9
    latent_dim: int = 512
    dual_margin: float = 0.05
    extractor: str = "awr"
    sampling: GoalSamplingConfig = field(default_factory=GoalSamplingConfig)
    rep_dim: int = 10
    subgoal_steps: int = 25
    high_alpha: float | None = None
    low_alpha: float | None = None

    def __post_init__(self) -> None:
        for name in ("actor_hidden", "value_hidden"):
            dims = tuple(int(d) for d in getattr(self, name))
            if not dims or min(dims) < 1:
                raise ValueError(f"{name} must be a non-empty list of positive widths, got {getattr(self, name)!r}")
            object.__setattr__(self, name, dims)
        # One discount: the sampler's geometric goal offsets use the agent's γ.
        if self.sampling.discount != self.discount:
            object.__setattr__(self, "sampling", dataclasses.replace(self.sampling, discount=self.discount))
        checks = {
            "batch_size": self.batch_size >= 2,
            "learning_rate": self.learning_rate > 0,
            "awr_temperature": self.awr_temperature >= 0,
            "w_max": self.w_max > 0,
            "discount": 0 < self.discount < 1,
            "tau": 0 < self.tau <= 1,
            "expectile": 0 < self.expectile < 1,
            "latent_dim": self.latent_dim >= 1,
            "dual_margin": self.dual_margin > 0,
            "extractor": self.extractor in EXTRACTORS,
            "rep_dim": isinstance(self.rep_dim, int) and self.rep_dim >= 1,
            "subgoal_steps": isinstance(self.subgoal_steps, int) and self.subgoal_steps >= 1,
            "high_alpha": self.high_alpha is None or self.high_alpha >= 0,
            "low_alpha": self.low_alpha is None or self.low_alpha >= 0,
        }
        allowed = {
            "batch_size": "an integer >= 2",
            "learning_rate": "> 0",
            "awr_temperature": ">= 0",
            "w_max": "> 0",
            "discount": "in (0, 1)",
            "tau": "in (0, 1]",
            "expectile": "in (0, 1)",
            "latent_dim": ">= 1",
            "dual_margin": "> 0",
            "extractor": "one of " + ", ".join(repr(name) for name in EXTRACTORS),
            "rep_dim": "an integer >= 1",
            "subgoal_steps": "an integer >= 1",
            "high_alpha": ">= 0, or left out (the member's α)",
            "low_alpha": ">= 0, or left out (the member's α)",
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(
                    f"agent config field {name}={getattr(self, name)!r} is invalid: must be {allowed[name]}"
                )

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON-ready values; HIQL's ``rep_dim``, ``subgoal_steps``, ``high_alpha`` and ``low_alpha`` only
        where they differ from the defaults (so the dict of every other configuration, stored before they existed, is
        unchanged)."""
        out = dataclasses.asdict(self)
        out["actor_hidden"] = list(self.actor_hidden)
        out["value_hidden"] = list(self.value_hidden)
        for name in _OMITTED_AT_DEFAULT:
            if out[name] == _FIELD_DEFAULTS[name]:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AgentConfig:
        data = dict(data)
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown agent config field(s) {sorted(unknown)}")
        if isinstance(data.get("sampling"), dict):
            data["sampling"] = GoalSamplingConfig(**data["sampling"])
        for name in ("actor_hidden", "value_hidden"):
            if name in data:
                data[name] = tuple(data[name])
        return cls(**data)

    def replace(self, **changes: Any) -> AgentConfig:
        return dataclasses.replace(self, **changes)


_OMITTED_AT_DEFAULT = ("rep_dim", "subgoal_steps", "high_alpha", "low_alpha")
_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(AgentConfig) if f.name in _OMITTED_AT_DEFAULT}


def default_agent_config(agent: str) -> AgentConfig:
    """OGBench's defaults for ``agent``: its α (:data:`DEFAULT_AWR_TEMPERATURE`), goal sampling and other differing
    fields (:data:`DEFAULT_OVERRIDES`), 512×3 networks."""
    key = check_agent_name(agent)
    return AgentConfig(
        awr_temperature=DEFAULT_AWR_TEMPERATURE[key],
        sampling=GoalSamplingConfig.for_agent(key),
        **DEFAULT_OVERRIDES.get(key, {}),
    )


PRECISIONS = ("float32", "bfloat16", "tf32")


class PrecisionError(GcrlHpoError, ValueError):
    """An unknown precision name."""


def check_precision(name: str) -> str:
    """The canonical name of a precision (``bf16`` and ``fp32`` are accepted too); a clear error otherwise."""
    aliases = {"fp32": "float32", "bf16": "bfloat16", "float": "float32"}
    canonical = aliases.get(str(name).lower(), str(name).lower())
    if canonical not in PRECISIONS:
        raise PrecisionError(f"precision {name!r} is unknown: choose one of {', '.join(PRECISIONS)}")
    return canonical
