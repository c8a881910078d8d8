"""The batched member trainer: M members (configuration × seed) of one agent trained as one model.

Each member has its own initial parameters (``init_seed``), minibatch stream (``data_seed``), learning rate η, AWR
temperature α and, optionally, its own values of the scalar hyperparameters of :mod:`gcrl_hpo.agents.hyper`
(``Member.hyper``: the losses, the target EMA's τ and the goal sampler read them per member). One step draws
``[M, B, ·]`` batches, computes every member's loss ``[M]``, backpropagates their sum (members share no parameters, so
gradients never mix), updates the target network (EMA, on the parameters *before*
the step, as OGBench does) and takes one Adam step per member. A member whose loss or gradient is non-finite is
frozen at that step (parameters, moments and step counter stay) and marked diverged; the others go on. Nothing in the
step synchronises with the device, so a GPU runs ahead of the Python loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.profiler import record_function

from gcrl_hpo.agents.awr import ADVANTAGES_KEY
from gcrl_hpo.agents.base import Agent
from gcrl_hpo.agents.config import check_precision
from gcrl_hpo.agents.hyper import (
    MEMBER_HYPER_FIELDS,
    SAMPLER_HYPER_FIELDS,
    Hyper,
    config_value,
    member_config,
    normalise_hyper,
)
from gcrl_hpo.agents.optim import AdamState, BatchedAdam
from gcrl_hpo.agents.precision import matmul_precision, warn_if_slow
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.sampler import MemberBatchSampler
from gcrl_hpo.training.chunks import member_chunk_size
from gcrl_hpo.training.curves import TrainingCurves


@dataclass(frozen=True)
class Member:
    """One trained member: its seeds, its point (η, α) of the plane and any other hyperparameters of its own.

    ``hyper``: ``((name, value), …)`` with names from :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS` (e.g.
    ``(("expectile", 0.7), ("sampling.value_p_curgoal", 0.1), …)``); a name the member does not carry takes the agent
    config's value. A mapping or a list of pairs (JSON) is accepted and normalised to pairs in
    ``MEMBER_HYPER_FIELDS`` order with float values, so equal members compare equal. Unknown names raise
    ``ValueError``.
    """

    init_seed: int
    data_seed: int
    learning_rate: float
    awr_temperature: float
    hyper: Hyper = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "hyper", normalise_hyper(self.hyper))

    def hyper_dict(self) -> dict[str, float]:
        """``hyper`` as ``{name: value}``."""
        return dict(self.hyper)


@dataclass
class TrainState:
    """Everything that continues a member's training, stacked over members.

    Attributes:
        params: ``[M, P]`` online parameters.
        target: ``[M, P_target]`` target network (EMA of the agent's ``target_group``), or ``None``.
        adam: moments ``[M, P]`` and Adam counters ``[M]``.
        steps: ``[M]`` int64 gradient steps taken.
        diverged_at: ``[M]`` int64, the step at which the member diverged, −1 if it has not.
    """

    params: torch.Tensor
    target: torch.Tensor | None
    adam: AdamState
    steps: torch.Tensor
    diverged_at: torch.Tensor

    @property
    def active(self) -> torch.Tensor:
        """``[M]`` bool: members still training."""
        return self.diverged_at < 0

    @classmethod
    def initial(cls, agent: Agent, init_seeds: Sequence[int], device: torch.device | str) -> TrainState:
        params = agent.layout.init(init_seeds, device)
        target = params[:, agent.layout.group_slice(agent.target_group)].clone() if agent.target_group else None
        members = params.shape[0]
        return cls(
            params=params,
            target=target,
            adam=AdamState.zeros_like(params),
            steps=torch.zeros(members, dtype=torch.int64, device=params.device),
            diverged_at=torch.full((members,), -1, dtype=torch.int64, device=params.device),
        )


class MemberTrainer:
    """Trains members of one agent on one dataset; see the module docstring.

    Args:
        agent: the agent (its layout fixes P).
        dataset: the training split.
        members: one entry per member.
        device: where parameters, optimiser state and batches live.
        state: a state to continue from (e.g. loaded from checkpoints); default: fresh initialisation.
        compile: run the loss (forward and backward) and the optimiser update through ``torch.compile``. This fuses
            the element-wise work (GELU, LayerNorm, Adam) into few kernels — several times faster for long runs on
            CPU and GPU — at a one-off compilation cost of tens of seconds per agent and member count.
        member_chunk: run the forward and backward passes over at most this many members at a time (one update for
            all): on a CPU, the activations of many members spill out of the caches and every element-wise pass slows
            down, while a chunk's stay close. ``"auto"``: on a CPU, chunks whose largest intermediate tensor is
            about :data:`~gcrl_hpo.training.chunks.CPU_CHUNK_ELEMENTS` elements; no chunking on a GPU;
            ``None``: no chunking. A member's result does not depend on it (up to float rounding).
        precision: ``"float32"``, ``"bfloat16"`` or ``"tf32"`` (:mod:`gcrl_hpo.agents.precision`). Parameters,
            gradients, optimiser state and targets are float32 whatever it is; with bfloat16 the losses' hidden
            layers compute in bfloat16, and with TF32 float32 matrix products may use TF32 on CUDA.
    """

    def __init__(
        self,
        agent: Agent,
        dataset: GoalDataset,
        members: Sequence[Member],
        device: torch.device | str = "cpu",
        state: TrainState | None = None,
        compile: bool = False,
        member_chunk: int | str | None = "auto",
        precision: str = "float32",
    ):
        self.agent = agent
        self.precision = check_precision(precision)
        #: The agent the losses run with: ``agent`` itself, or its copy computing in ``precision``'s dtype.
        self.compute_agent = agent.with_precision(self.precision) if self.precision != "float32" else agent
        self.members = list(members)
        self.device = torch.device(device)
        warn_if_slow(self.precision, self.device)
        # Every member's own config (validated: values in range, goal probabilities summing to 1).
        configs = [member_config(agent.config, m.hyper) for m in self.members]
        carried = {name for m in self.members for name, _ in m.hyper}
        #: The per-member hyperparameters: ``{name: [M] float32}`` for every name some member carries (the others
        #: use the config's value); the losses get them chunk-sliced, the target EMA reads ``tau``.
        self.hyper: dict[str, torch.Tensor] = {
            name: torch.tensor([config_value(c, name) for c in configs], dtype=torch.float32, device=self.device)
            for name in MEMBER_HYPER_FIELDS
            if name in carried
        }
        per_member_sampling = bool(carried.intersection(SAMPLER_HYPER_FIELDS))
        self.sampler = MemberBatchSampler(
            dataset,
            agent.config.sampling,
            [m.data_seed for m in self.members],
            device=self.device,
            member_configs=[c.sampling for c in configs] if per_member_sampling else None,
            subgoal_steps=agent.config.subgoal_steps if agent.hierarchical else None,
        )
        self.state = state if state is not None else TrainState.initial(agent, [m.init_seed for m in members], device)
        self.learning_rates = torch.tensor([m.learning_rate for m in members], device=self.device)
        self.temperatures = torch.tensor([m.awr_temperature for m in members], device=self.device)
        self.optimizer = BatchedAdam(self.learning_rates)
        self._target_slice = agent.layout.group_slice(agent.target_group) if agent.target_group else None
        self._loss_fn = torch.compile(self._member_losses, dynamic=False) if compile else self._member_losses
        self._update_fn = torch.compile(self._update, dynamic=False) if compile else self._update
        self.member_chunk = member_chunk_size(member_chunk, len(self.members), self.device, agent)
        count = -(-len(self.members) // self.member_chunk)
        bounds = np.linspace(0, len(self.members), count + 1).round().astype(int)  # near-equal chunks
        self._chunks = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        #: ``[M, B]`` the AWR advantages of the last step's actor minibatch (``None`` before the first step).
        self.last_actor_advantages: torch.Tensor | None = None
        #: The members' learning curves: the scalars of the steps the training loop records.
        self.curves = TrainingCurves(len(self.members))

    def _member_losses(
        self,
        params: torch.Tensor,
        target: torch.Tensor | None,
        batch: dict[str, torch.Tensor],
        temperatures: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        target_views = self.agent.target_layout.unpack(target) if target is not None else None
        views = self.agent.layout.unpack(params)
        if hyper is None:  # a batch in which no member carries its own hyperparameters
            return self.compute_agent.losses(views, target_views, batch, temperatures)
        return self.compute_agent.losses(views, target_views, batch, temperatures, hyper=hyper)

    def _update(self, grads: torch.Tensor, loss: torch.Tensor) -> None:
        """Divergence check, target EMA on the pre-step parameters, Adam step, step counters (all in place).

        A member diverges at a step whose loss or gradient is not finite. The gradient is checked through its sum,
        one pass over ``[M, P]`` (a NaN or ±∞ anywhere makes the sum non-finite; finite gradients whose sum overflows
        float32, entries near 10³⁸, count as diverged too) instead of the four passes of ``isfinite(grads).all()``."""
        state = self.state
        active = state.active
        finite = torch.isfinite(loss) & torch.isfinite(grads.sum(dim=1))
        state.diverged_at.copy_(torch.where(active & ~finite, state.steps, state.diverged_at))
        active = active & finite
        if state.target is not None:
            tau = self.hyper.get("tau", self.agent.config.tau) * active.to(state.target.dtype)
            tau = tau.unsqueeze(1)
            state.target.lerp_(state.params[:, self._target_slice], tau)
        self.optimizer.step(state.params, grads, state.adam, active)
        state.steps.add_(active.to(torch.int64))

    @property
    def num_members(self) -> int:
        return len(self.members)

    def step(self) -> dict[str, torch.Tensor]:
        """One gradient step for every active member; returns logged scalars ``[M]`` (on the device).

        The step's actor advantages ``[M, B]`` are kept as :attr:`last_actor_advantages`. With member chunks, the
        forward and backward passes run chunk by chunk (their activations never coexist) and one update follows. The
        three parts are marked for ``torch.profiler`` (``step/sample``, ``step/forward_backward``, ``step/update``;
        ``bench/step_profile.py`` sorts a step's time by them)."""
        with record_function("step/sample"):
            batch = self.sampler.sample(self.agent.config.batch_size)
        with record_function("step/forward_backward"), matmul_precision(self.precision, self.device):
            grads, losses, infos = self._forward_backward(batch)
            if len(self._chunks) == 1:
                grads, loss, info = grads[0], losses[0], infos[0]
            else:
                grads, loss = torch.cat(grads), torch.cat(losses)
                info = {key: torch.cat([i[key] for i in infos]) for key in infos[0]}
        with record_function("step/update"), torch.no_grad():
            self._update_fn(grads, loss)
        info["loss"] = loss
        self.last_actor_advantages = info.pop(ADVANTAGES_KEY, None)
        return info

    def _forward_backward(self, batch: dict[str, torch.Tensor]) -> tuple[list, list, list]:
        """Per member chunk: the float32 gradients ``[M_chunk, P]``, the losses and the logged values."""
        state = self.state
        grads, losses, infos = [], [], []
        for chunk in self._chunks:
            params = state.params[chunk].detach().requires_grad_(True)
            target = state.target[chunk] if state.target is not None else None
            part = {key: value[chunk] for key, value in batch.items()}
            hyper = {name: values[chunk] for name, values in self.hyper.items()} or None
            loss, info = self._loss_fn(params, target, part, self.temperatures[chunk], hyper)
            torch.where(state.active[chunk], loss, 0.0).sum().backward()
            grads.append(params.grad)
            losses.append(loss.detach())
            infos.append(info)
        return grads, losses, infos

    def train(
        self,
        num_steps: int,
        log_every: int = 100,
        callback: Callable[[int, dict[str, torch.Tensor]], None] | None = None,
    ) -> None:
        """Run ``num_steps`` steps; every ``log_every`` steps (and at the end) call ``callback(step, info)``."""
        for step in range(1, num_steps + 1):
            info = self.step()
            if callback is not None and (step % log_every == 0 or step == num_steps):
                callback(step, info)
