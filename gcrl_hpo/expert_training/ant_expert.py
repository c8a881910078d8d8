"""The ant expert file: K seeds trained by the online SAC loop (:mod:`gcrl_hpo.expert_training.train_online`), the
member with the highest final evaluation return written with :func:`gcrl_hpo.expert.policy.save_expert`, with the
record of how it was made (task, training, every member's curve, software versions)."""

from __future__ import annotations

import dataclasses
import datetime
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.sac import SAC, SACConfig
from gcrl_hpo.expert.policy import ExpertError, default_expert_path, save_expert, sidecar_path
from gcrl_hpo.expert_training.envs import AntDirectionEnv
from gcrl_hpo.expert_training.train_online import OnlineConfig, OnlineResult, OnlineSACTrainer, ProgressCallback


def software_versions() -> dict[str, str]:
    """Versions of what produced an expert (written into its metadata)."""
    from importlib.metadata import version

    import gymnasium
    import mujoco

    return {
        "gcrl_hpo": version("gcrl-hpo"),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "ogbench": version("ogbench"),
        "mujoco": mujoco.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
    }


def expert_paths(out_dir: str | Path | None, robot: str = "ant") -> tuple[Path, Path]:
    """``(<out>/<robot>.safetensors, <out>/<robot>.json)``; default folder: the shipped assets."""
    path = default_expert_path(robot) if out_dir is None else Path(out_dir).expanduser() / f"{robot}.safetensors"
    return path, sidecar_path(path)


def train_ant_experts(
    seeds: Sequence[int],
    config: OnlineConfig,
    sac_config: SACConfig | None = None,
    out_dir: str | Path | None = None,
    device: torch.device | str = "cpu",
    force: bool = False,
    command: str = "",
    progress: ProgressCallback | None = None,
) -> tuple[OnlineResult, Path]:
    """Train one SAC ant expert per seed as batched members and write the best (by final evaluation return).

    Returns the run and the written ``ant.safetensors`` (its ``ant.json`` beside it). Existing files are refused
    before anything is trained unless ``force``.
    """
    path, sidecar = expert_paths(out_dir)
    existing = [str(p) for p in (path, sidecar) if p.exists()]
    if existing and not force:
        raise ExpertError(f"expert file(s) already exist: {', '.join(existing)}; pass --force to replace them")
    sac_config = sac_config or SACConfig()
    agent = SAC(sac_config, AntDirectionEnv.observation_dim, AntDirectionEnv.action_dim)
    trainer = OnlineSACTrainer(agent, seeds, config, device=device)
    result = trainer.train(progress)
    if all(result.diverged):
        raise ExpertError(f"every member diverged (seeds {result.seeds}); nothing was written")
    best = result.best_index
    metadata = _expert_metadata(agent, sac_config, config, result, best, command, device)
    members = _member_records(result)
    save_expert(path, trainer.actor_tensors(best), metadata, sidecar={"selected_member": best, "members": members})
    return result, path


def _expert_metadata(
    agent: SAC,
    sac_config: SACConfig,
    config: OnlineConfig,
    result: OnlineResult,
    best: int,
    command: str,
    device: torch.device | str,
) -> dict[str, Any]:
    """The expert file's metadata: robot, sizes, SAC config, task, how member ``best`` was trained, and versions."""
    returns = result.final_eval_returns[best]
    return {
        "robot": "ant",
        "obs_dim": agent.obs_dim,
        "action_dim": agent.action_dim,
        "sac_config": sac_config.to_dict(),
        "task": {
            "env": "online-ant-v0",
            "wrapper": f"ogbench.online_locomotion.wrappers.GymXYWrapper(resample_interval={config.resample_interval})",
            "observation": "ant qpos[2:] and qvel (27) + unit direction (2)",
            "reward": "xy displacement along the direction",
            "action": "tanh(mean) at temperature 0",
        },
        "training": {
            "command": command,
            "online_config": dataclasses.asdict(config),
            "steps": result.env_steps,
            "updates": result.updates,
            "seed": result.seeds[best],
            "seeds": result.seeds,
            "member_index": best,
            "eval_episodes": config.eval_episodes,
            "eval_return_mean": float(returns.mean()),
            "eval_return_std": float(returns.std()),
            "seconds": result.seconds,
            "device": str(torch.device(device)),
            "finished_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        },
        "versions": software_versions(),
    }


def _member_records(result: OnlineResult) -> list[dict[str, Any]]:
    """Every member's seed, divergence, mean final evaluation return and training curve (the sidecar's ``members``)."""
    return [
        {
            "seed": seed,
            "diverged": result.diverged[m],
            "final_eval_return_mean": float(result.final_eval_returns[m].mean()),
            "curve": result.curves[m],
        }
        for m, seed in enumerate(result.seeds)
    ]
