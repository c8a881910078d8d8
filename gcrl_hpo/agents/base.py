"""What every agent provides, and the configuration they share.

An agent is a pure description: a :class:`~gcrl_hpo.agents.params.ParamLayout` and loss functions of
``(params, target, batch, temperature, hyper)``. The trainer owns the tensors, the optimiser and the loop; it knows
nothing about the algorithm (OGBench's ``impls/`` style).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch

from gcrl_hpo.agents.params import ParamLayout
from gcrl_hpo.data.sampler import GoalSamplingConfig

Params = dict[str, torch.Tensor]
Batch = dict[str, torch.Tensor]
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
    Fields an agent does not use are ignored by it.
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
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(
                    f"agent config field {name}={getattr(self, name)!r} is invalid: must be {allowed[name]}"
                )

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["actor_hidden"] = list(self.actor_hidden)
        out["value_hidden"] = list(self.value_hidden)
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


class Agent:
    """Base class: a layout over groups (the actor is group ``actor``) and batched loss functions.

    Subclasses set ``name``, ``target_group`` (the group with an EMA target network, or ``None``) and implement
    :meth:`specs`, :meth:`losses`, :meth:`advantage` and :meth:`goal_score`.
    """

    name: ClassVar[str]
    target_group: ClassVar[str | None] = None

    def __init__(self, config: AgentConfig, obs_dim: int, action_dim: int):
        self.config = config
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        #: The hidden layers' compute dtype (:mod:`gcrl_hpo.agents.precision`): ``None`` (the parameters' own
        #: dtype, float32) unless :meth:`with_precision` made this copy for a bfloat16 trainer.
        self.compute_dtype: torch.dtype | None = None
        self.layout = ParamLayout(self.specs())
        self.target_layout = self.layout.sub_layout(self.target_group) if self.target_group else None

    @classmethod
    def default_config(cls) -> AgentConfig:
        raise NotImplementedError

    def with_precision(self, precision: str) -> Agent:
        """A copy of this agent whose networks compute their hidden layers in ``precision``'s dtype (the layout and
        config are shared; this agent is unchanged, so evaluation keeps its own float32 policy calls)."""
        from gcrl_hpo.agents.precision import compute_dtype

        agent = copy.copy(self)
        agent.compute_dtype = compute_dtype(precision)
        return agent

    def specs(self) -> list:
        raise NotImplementedError

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        """Total loss per member ``[M]`` and a dict of logged scalars ``[M]``.

        ``temperature`` ``[M]`` is each member's α of the configured extractor: the AWR temperature, or the DDPG+BC
        behaviour-cloning coefficient. ``hyper``: per-member values ``{name: [M] float32}`` of
        :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS` (only the names some member of the batch carries); a name
        not in it is the config's float (:meth:`member_value`)."""
        raise NotImplementedError

    def member_value(self, name: str, hyper: dict[str, torch.Tensor] | None) -> float | torch.Tensor:
        """Hyperparameter ``name`` per member: ``hyper[name]`` as ``[M, 1]`` where given, else the config's float.

        The float path is the computation of a batch in which no member carries ``name``, so it stays exactly what
        it was before per-member values existed."""
        if hyper is not None and name in hyper:
            return hyper[name].reshape(-1, 1)
        from gcrl_hpo.agents.hyper import config_value

        return config_value(self.config, name)

    def advantage(
        self,
        params: Params,
        observations: torch.Tensor,
        actions: torch.Tensor,
        next_observations: torch.Tensor,
        goals: torch.Tensor,
    ) -> torch.Tensor:
        """The agent's AWR advantage A(s, a, s', g) ``[M, B]`` (no gradient).

        With the DDPG+BC extractor it is the agent's critic-based score of (s, a, s', g) where one exists (each agent
        documents its choice); the AWR-only diagnostics (weights exp(α·A)) do not apply to it."""
        raise NotImplementedError

    def goal_score(self, params: Params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """The state–goal score the agent ranks goals by (a value, or minus a distance) ``[M, B]``."""
        raise NotImplementedError

    def actor_mean(self, params: Params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        from gcrl_hpo.agents.awr import actor_mean

        return actor_mean(params, observations, goals, len(self.config.actor_hidden), self.compute_dtype)
