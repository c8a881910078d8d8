"""What every agent provides (its configuration, :class:`~gcrl_hpo.agents.config.AgentConfig`, has its own module).

An agent is a pure description: a :class:`~gcrl_hpo.agents.params.ParamLayout` and loss functions of
``(params, target, batch, temperature, hyper)``. The trainer owns the tensors, the optimiser and the loop; it knows
nothing about the algorithm (OGBench's ``impls/`` style).
"""

from __future__ import annotations

import copy
from typing import ClassVar

import torch

from gcrl_hpo.agents.config import AgentConfig, default_agent_config
from gcrl_hpo.agents.params import ParamLayout

Params = dict[str, torch.Tensor]
Batch = dict[str, torch.Tensor]


class NoValueError(NotImplementedError):
    """The agent learns no value function (GCBC): it has no advantage and no goal score."""


class Agent:
    """Base class: a layout over groups (the actor is group ``actor``) and batched loss functions.

    Subclasses set ``name``, ``target_group`` (the group with an EMA target network, or ``None``) and implement
    :meth:`specs`, :meth:`losses`, :meth:`advantage` and :meth:`goal_score`.
    """

    name: ClassVar[str]
    target_group: ClassVar[str | None] = None
    #: Whether the agent learns a value (or critic) that scores goals and gives advantages (GCBC: no).
    has_value: ClassVar[bool] = True
    #: Whether the members' α enters the losses (GCBC: no, so a GCBC landscape cannot sweep it).
    uses_temperature: ClassVar[bool] = True
    #: Whether the losses read the sampler's hierarchical goals (HIQL: ``low_actor_goals``, ``high_actor_targets``,
    #: ``subgoal_steps`` of the config ahead).
    hierarchical: ClassVar[bool] = False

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
        """OGBench's defaults for this agent (:func:`~gcrl_hpo.agents.config.default_agent_config`)."""
        return default_agent_config(cls.name)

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

        The float path is the computation of a batch in which no member carries ``name``: one Python float for the
        whole batch."""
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
