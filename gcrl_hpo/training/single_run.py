"""One batch of members trained and evaluated outside any landscape: what ``gcrl-hpo train`` runs.

K seeds of one (η, α) configuration train as K members of one batched model, are evaluated in OGBench's tasks and
written as member checkpoints. The library reports progress through callbacks and never prints.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.registry import agent_class, make_agent
from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.evaluation import EvaluationResult, evaluate_members
from gcrl_hpo.training.checkpoint import save_member_checkpoint
from gcrl_hpo.training.train import Member, MemberTrainer


@dataclass(frozen=True)
class TrainingRequest:
    """What to train: agent, dataset, steps, the (η, α) point, seeds, sizes, evaluation and output settings.

    ``config_overrides`` replace fields of the agent's default :class:`~gcrl_hpo.agents.config.AgentConfig`
    (e.g. ``{"actor_hidden": (64, 64), "value_hidden": (64, 64), "batch_size": 256}``).
    """

    agent: str
    dataset: str
    steps: int
    learning_rate: float
    awr_temperature: float
    seeds: int = 1
    first_seed: int = 0
    config_overrides: dict[str, Any] = field(default_factory=dict)
    dataset_dir: str | None = None
    device: str = "cpu"
    episodes_per_task: int = 2
    eval_seed: int = 0
    eval_workers: int = 0
    out_dir: str | None = None
    compile: bool = False
    precision: str = "float32"
    log_every: int = 50


@dataclass
class TrainingResult:
    members: list[Member]
    evaluation: EvaluationResult
    diverged_at: list[int]
    steps: list[int]
    train_seconds: float
    checkpoints: list[Path]
    final_info: dict[str, list[float]]


def finite_mean(values: torch.Tensor) -> float:
    """Mean over the finite entries of a ``[M]`` tensor (diverged members are left out); NaN if none is finite."""
    values = values.float()
    finite = values[torch.isfinite(values)]
    return float(finite.mean()) if finite.numel() else float("nan")


def run_training(
    request: TrainingRequest,
    on_train_progress: Callable[[int, int, dict[str, float]], None] | None = None,
    on_eval_progress: Callable[[int, int], None] | None = None,
) -> TrainingResult:
    """Train ``request.seeds`` members, evaluate them, and write their checkpoints to ``request.out_dir``.

    ``on_train_progress(step, total_steps, mean_info)`` is called every ``log_every`` steps with member-mean scalars.
    """
    data = load_offline_data(request.dataset, request.dataset_dir)
    config = agent_class(request.agent).default_config().replace(**request.config_overrides)
    agent = make_agent(request.agent, config, data.train.obs_dim, data.train.action_dim)
    members = _request_members(request)
    trainer = MemberTrainer(
        agent, data.train, members, device=request.device, compile=request.compile, precision=request.precision
    )
    last_info, train_seconds = _train(trainer, request, on_train_progress)
    evaluation = evaluate_members(
        agent,
        trainer.state.params,
        request.dataset,
        episodes_per_task=request.episodes_per_task,
        seed=request.eval_seed,
        active=trainer.state.active,
        num_workers=request.eval_workers,
        progress=on_eval_progress,
    )
    checkpoints = [] if request.out_dir is None else _save_checkpoints(trainer, request, Path(request.out_dir))
    return TrainingResult(
        members=members,
        evaluation=evaluation,
        diverged_at=trainer.state.diverged_at.tolist(),
        steps=trainer.state.steps.tolist(),
        train_seconds=train_seconds,
        checkpoints=checkpoints,
        final_info={key: np.asarray(value.float().cpu()).tolist() for key, value in last_info.items()},
    )


def _request_members(request: TrainingRequest) -> list[Member]:
    """One member per seed, its init and data seed both the seed, all at the request's (η, α)."""
    return [
        Member(
            init_seed=seed, data_seed=seed, learning_rate=request.learning_rate, awr_temperature=request.awr_temperature
        )
        for seed in range(request.first_seed, request.first_seed + request.seeds)
    ]


def _train(
    trainer: MemberTrainer,
    request: TrainingRequest,
    on_train_progress: Callable[[int, int, dict[str, float]], None] | None,
) -> tuple[dict[str, torch.Tensor], float]:
    """Train ``request.steps`` steps, reporting member-mean scalars every ``log_every`` steps; returns the last logged
    scalars and the seconds it took."""
    last_info: dict[str, torch.Tensor] = {}

    def log(step: int, info: dict[str, torch.Tensor]) -> None:
        last_info.update(info)
        if on_train_progress is not None:
            on_train_progress(step, request.steps, {key: finite_mean(value) for key, value in info.items()})

    start = time.perf_counter()
    trainer.train(request.steps, log_every=request.log_every, callback=log)
    return last_info, time.perf_counter() - start


def _save_checkpoints(trainer: MemberTrainer, request: TrainingRequest, out: Path) -> list[Path]:
    """Write every member's checkpoint into the folder ``out``; returns their paths."""
    checkpoints: list[Path] = []
    for index, member in enumerate(trainer.members):
        path = out / f"{request.agent}-seed{member.init_seed}-step{int(trainer.state.steps[index])}.safetensors"
        save_member_checkpoint(trainer, index, path, extra={"dataset": request.dataset})
        checkpoints.append(path)
    return checkpoints
