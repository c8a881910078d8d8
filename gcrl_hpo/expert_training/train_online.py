"""Online SAC for the ant locomotion expert, K seeds at once as batched members (OGBench's ``main_sac.py`` loop).

Every member has its own environment (:class:`~gcrl_hpo.expert_training.envs.AntDirectionEnv`), replay slice,
parameters,
Adam state and random streams, all derived from its seed alone, so a member's run does not depend on what it is
trained with (up to float rounding of the batched matrix products). All members step in lockstep:

1. act: a uniform random action for the first ``seed_steps − 1`` steps, then ``a = clip(tanh(μ + σε), −1, 1)`` from
   the member's actor (one batched forward for all members);
2. step every member's environment, store ``(s, a, r, mask = 1 − terminated, s')``; a time-limit truncation keeps
   mask 1 (OGBench's ant run has ``terminate_at_end = 0``); an episode that ends is reset;
3. once the replay holds ``seed_steps`` transitions, one SAC update per env step: each member samples its own
   minibatch of ``batch_size`` and its own action noise; the target critic moves by τ towards the parameters before
   the step; a member whose loss or gradient turns non-finite is frozen and marked diverged;
4. every ``eval_every`` steps and at the end: ``eval_episodes`` episodes per member at temperature 0 (``tanh(μ)``)
   in separate evaluation environments; the return is the summed xy displacement along the direction.

:func:`gcrl_hpo.expert_training.ant_expert.train_ant_experts` runs it and writes the best member as the expert.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.optim import AdamState, BatchedAdam
from gcrl_hpo.agents.sac import SAC
from gcrl_hpo.expert_training.envs import MAX_EPISODE_STEPS, RESAMPLE_INTERVAL, AntDirectionEnv
from gcrl_hpo.expert_training.replay import MemberReplayBuffer

#: Training episodes whose returns make a member's "recent return".
RECENT_EPISODES = 10
# Streams spawned from each member's seed (their order fixes what each seed means).
_STREAMS = ("init", "update_noise", "replay", "explore", "env", "eval_env")


@dataclass(frozen=True)
class OnlineConfig:
    """The online loop's settings; the defaults are OGBench's ant run (``data_gen_scripts/commands.sh``).

    Attributes:
        total_steps: env steps per member (OGBench: 400,000).
        seed_steps: random-action steps before the first update (OGBench: 10,000).
        replay_size: replay capacity per member (OGBench: 1M; never more than ``total_steps`` is allocated).
        eval_every: env steps between evaluations (OGBench: 100,000); one more at the end.
        eval_episodes: evaluation episodes per member (OGBench: 50).
        log_every: env steps between training-curve points (OGBench: 5,000).
        resample_interval: steps between direction draws (OGBench: 100).
        max_episode_steps: the environment's time limit (``online-ant-v0``: 1000).
    """

    total_steps: int = 400_000
    seed_steps: int = 10_000
    replay_size: int = 1_000_000
    eval_every: int = 100_000
    eval_episodes: int = 50
    log_every: int = 5_000
    resample_interval: int = RESAMPLE_INTERVAL
    max_episode_steps: int = MAX_EPISODE_STEPS

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"online config field {field.name}={value!r} is invalid: must be an integer >= 1")
        if self.seed_steps > min(self.total_steps, self.replay_size):
            raise ValueError(
                f"seed_steps={self.seed_steps} must be <= total_steps={self.total_steps} and "
                f"replay_size={self.replay_size}: updates start once the replay holds seed_steps transitions"
            )


@dataclass(frozen=True)
class OnlineProgress:
    """What the progress callback sees.

    Attributes:
        env_steps / total_steps: env steps per member done / to do.
        updates: SAC updates per member done.
        env_steps_per_second / updates_per_second: rates since the previous report (per member, all stepping
            together).
        recent_return: the mean over members of their last :data:`RECENT_EPISODES` training-episode returns
            (``None`` before any episode ended).
        eval_returns: per member, the latest evaluation's mean return (``None`` before the first evaluation).
    """

    env_steps: int
    total_steps: int
    updates: int
    env_steps_per_second: float
    updates_per_second: float
    recent_return: float | None
    eval_returns: list[float] | None


ProgressCallback = Callable[[OnlineProgress], None]


@dataclass
class OnlineResult:
    """A finished run: final evaluation returns ``[M, eval_episodes]`` and a training curve per member.

    A curve is ``{"seed", "log": [point every log_every steps], "eval": [{"env_steps", "return_mean",
    "return_std"}]}``; a point holds ``env_steps``, ``updates``, ``recent_return`` (``None`` before any episode ended)
    and, once updates have started, the last update's logged values (``critic/loss``, ``alpha/value``, …).
    """

    seeds: list[int]
    final_eval_returns: np.ndarray
    diverged: list[bool]
    curves: list[dict[str, Any]]
    env_steps: int
    updates: int
    seconds: float

    @property
    def best_index(self) -> int:
        """The non-diverged member with the highest mean final evaluation return (any member if all diverged)."""
        means = self.final_eval_returns.mean(axis=1)
        candidates = [m for m in range(len(self.seeds)) if not self.diverged[m]] or list(range(len(self.seeds)))
        return max(candidates, key=lambda m: (means[m], -m))


def _seed_int(sequence: np.random.SeedSequence) -> int:
    return int(sequence.generate_state(1)[0])


class OnlineSACTrainer:
    """SAC members with their environments, replay slices and streams; see the module docstring.

    Args:
        agent: the SAC description (its observation and action sizes must be the ant's: 29, 8).
        seeds: one seed per member; everything random about member m derives from ``seeds[m]``.
        config: the loop's settings.
        device: where parameters, optimiser state and the replay live (environments always run on the CPU).
        learning_rates: η per member (default: the agent config's for every member).
    """

    def __init__(
        self,
        agent: SAC,
        seeds: Sequence[int],
        config: OnlineConfig,
        device: torch.device | str = "cpu",
        learning_rates: Sequence[float] | None = None,
    ):
        if not seeds:
            raise ValueError("at least one seed is needed")
        if (agent.obs_dim, agent.action_dim) != (AntDirectionEnv.observation_dim, AntDirectionEnv.action_dim):
            raise ValueError(f"the ant task has observation 29 and action 8, not {agent.obs_dim}, {agent.action_dim}")
        self.agent = agent
        self.seeds = [int(s) for s in seeds]
        self.config = config
        self.device = torch.device(device)
        members = len(self.seeds)
        streams = [dict(zip(_STREAMS, np.random.SeedSequence(s).spawn(len(_STREAMS)), strict=True)) for s in seeds]

        self.params = agent.layout.init([_seed_int(s["init"]) for s in streams], self.device)
        self._critic = agent.layout.group_slice(agent.target_group)
        self._actor = agent.layout.group_slice("actor")
        self.target = self.params[:, self._critic].clone()
        self.adam = AdamState.zeros_like(self.params)
        rates = learning_rates if learning_rates is not None else [agent.config.learning_rate] * members
        self.optimizer = BatchedAdam(torch.tensor(list(rates), dtype=torch.float32, device=self.device))
        self.updates = torch.zeros(members, dtype=torch.int64, device=self.device)
        self.diverged_at = torch.full((members,), -1, dtype=torch.int64, device=self.device)

        self._noise = [torch.Generator().manual_seed(_seed_int(s["update_noise"])) for s in streams]
        self._replay_rngs = [np.random.default_rng(s["replay"]) for s in streams]
        self._explore_rngs = [np.random.default_rng(s["explore"]) for s in streams]
        env_args = (config.resample_interval, config.max_episode_steps)
        self.envs = [AntDirectionEnv(s["env"], *env_args) for s in streams]
        self.eval_envs = [AntDirectionEnv(s["eval_env"], *env_args) for s in streams]
        capacity = min(config.replay_size, config.total_steps)
        self.replay = MemberReplayBuffer(members, capacity, agent.obs_dim, agent.action_dim, self.device)

    @property
    def num_members(self) -> int:
        return len(self.seeds)

    @property
    def active(self) -> torch.Tensor:
        """``[M]`` bool: members still training."""
        return self.diverged_at < 0

    # ---- acting --------------------------------------------------------------------------------------------------

    @torch.no_grad()
    def policy_actions(self, observations: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions ``[M, A]`` for one observation per member ``[M, obs]``: ``tanh(μ)`` or a sample, clipped."""
        views = self.agent.actor_layout.unpack(self.params[:, self._actor])
        obs = torch.as_tensor(observations, dtype=torch.float32, device=self.device).unsqueeze(1)
        mean, log_std = (t[:, 0].double().cpu().numpy() for t in self.agent.actor_distribution(views, obs))
        if deterministic:
            return np.tanh(mean)
        noise = np.stack([rng.standard_normal(self.agent.action_dim) for rng in self._explore_rngs])
        return np.clip(np.tanh(mean + np.exp(log_std) * noise), -1.0, 1.0)

    def random_actions(self) -> np.ndarray:
        """Uniform actions in [−1, 1] ``[M, A]``, each member from its own stream (the seed steps)."""
        return np.stack([rng.uniform(-1.0, 1.0, self.agent.action_dim) for rng in self._explore_rngs])

    # ---- learning ------------------------------------------------------------------------------------------------

    def sample_batch(self) -> dict[str, torch.Tensor]:
        """Each member's minibatch ``[M, B, ·]`` from its replay slice, plus its action noise ``[M, B, A]``."""
        batch_size = self.agent.config.batch_size
        indices = np.stack([rng.integers(self.replay.size, size=batch_size) for rng in self._replay_rngs])
        batch = self.replay.sample(torch.from_numpy(indices).to(self.device))
        noise = torch.stack([torch.randn((2, batch_size, self.agent.action_dim), generator=g) for g in self._noise])
        noise = noise.to(self.device)
        batch["actor_noise"], batch["next_actor_noise"] = noise[:, 0], noise[:, 1]
        return batch

    def update(self, batch: dict[str, torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
        """One SAC step for every active member; returns logged scalars ``[M]`` (on the device)."""
        batch = self.sample_batch() if batch is None else batch
        params = self.params.detach().requires_grad_(True)
        target = self.agent.target_layout.unpack(self.target)
        loss, info = self.agent.losses(self.agent.layout.unpack(params), target, batch)
        active = self.active
        torch.where(active, loss, 0.0).sum().backward()
        grads = params.grad
        with torch.no_grad():
            finite = torch.isfinite(loss) & torch.isfinite(grads).all(dim=1)
            self.diverged_at.copy_(torch.where(active & ~finite, self.updates, self.diverged_at))
            active = active & finite
            tau = self.agent.config.tau * active.to(self.target.dtype).unsqueeze(1)
            self.target.lerp_(self.params[:, self._critic], tau)  # EMA on the parameters before the step
            self.optimizer.step(self.params, grads, self.adam, active)
            self.updates.add_(active.to(torch.int64))
        info["loss"] = loss.detach()
        return info

    # ---- evaluation ----------------------------------------------------------------------------------------------

    def evaluate(self, episodes: int) -> np.ndarray:
        """Returns ``[M, episodes]`` of the temperature-0 policy in the evaluation environments."""
        returns = np.zeros((self.num_members, episodes))
        for episode in range(episodes):
            obs = np.stack([env.reset() for env in self.eval_envs])
            done = np.zeros(self.num_members, dtype=bool)
            while not done.all():
                actions = self.policy_actions(obs, deterministic=True)
                for m, env in enumerate(self.eval_envs):
                    if done[m]:
                        continue
                    obs[m], reward, terminated, truncated = env.step(actions[m])
                    returns[m, episode] += reward
                    done[m] = terminated or truncated
        return returns

    # ---- the loop ------------------------------------------------------------------------------------------------

    def train(self, progress: ProgressCallback | None = None, report_every: int = 1000) -> OnlineResult:
        """Run ``config.total_steps`` env steps per member; call ``progress`` every ``report_every`` steps."""
        cfg, members = self.config, self.num_members
        started = time.perf_counter()
        curves: list[dict[str, Any]] = [{"seed": seed, "log": [], "eval": []} for seed in self.seeds]
        recent = [deque(maxlen=RECENT_EPISODES) for _ in range(members)]
        episode_returns = np.zeros(members)
        obs = np.stack([env.reset() for env in self.envs])
        info: dict[str, torch.Tensor] | None = None
        updates = 0
        eval_returns: np.ndarray | None = None
        last_report = (time.perf_counter(), 0, 0)
        for step in range(1, cfg.total_steps + 1):
            actions = self.random_actions() if step < cfg.seed_steps else self.policy_actions(obs, False)
            obs = self._collect(obs, actions, episode_returns, recent)
            if self.replay.size >= cfg.seed_steps:
                info = self.update()
                updates += 1
            final = step == cfg.total_steps
            if step % cfg.eval_every == 0 or final:
                eval_returns = self.evaluate(cfg.eval_episodes)
                _record_evaluation(curves, step, eval_returns)
            if step % cfg.log_every == 0 or final:
                self._log_curves(curves, step, info, recent)
            if progress is not None and (step % report_every == 0 or final):
                last_report = _report(progress, cfg.total_steps, step, updates, last_report, recent, eval_returns)

        assert eval_returns is not None
        return OnlineResult(
            seeds=list(self.seeds),
            final_eval_returns=eval_returns,
            diverged=[bool(d >= 0) for d in self.diverged_at.cpu()],
            curves=curves,
            env_steps=cfg.total_steps,
            updates=updates,
            seconds=time.perf_counter() - started,
        )

    def _collect(self, obs: np.ndarray, actions: np.ndarray, episode_returns: np.ndarray, recent: list) -> np.ndarray:
        """One env step per member into the replay buffer; ended episodes' returns go to ``recent`` and their envs
        reset. Returns the next observations."""
        next_obs, rewards, masks, ended = self._step_envs(obs, actions)
        self.replay.add(observations=obs, actions=actions, rewards=rewards, masks=masks, next_observations=next_obs)
        episode_returns += rewards
        for m in np.flatnonzero(ended):
            recent[m].append(float(episode_returns[m]))
            episode_returns[m] = 0.0
            next_obs[m] = self.envs[m].reset()
        return next_obs

    def _step_envs(self, obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step of every member's env from ``obs``: next observations (``obs``'s shape and dtype), rewards, masks
        (0 where it terminated) and whether each episode ended (terminated or truncated)."""
        members = self.num_members
        next_obs = np.empty_like(obs)
        rewards, masks, ended = np.zeros(members), np.ones(members), np.zeros(members, dtype=bool)
        for m, env in enumerate(self.envs):
            next_obs[m], rewards[m], terminated, truncated = env.step(actions[m])
            masks[m] = 0.0 if terminated else 1.0
            ended[m] = terminated or truncated
        return next_obs, rewards, masks, ended

    def _log_curves(
        self, curves: list[dict[str, Any]], step: int, info: dict[str, torch.Tensor] | None, recent: list[deque]
    ) -> None:
        """Append every member's logged point at ``step``: its updates, recent return and the update's scalars."""
        logged = {k: v.detach().cpu().numpy() for k, v in info.items()} if info is not None else {}
        for m, curve in enumerate(curves):
            point = {
                "env_steps": step,
                "updates": int(self.updates[m]),
                "recent_return": float(np.mean(recent[m])) if recent[m] else None,
            }
            point.update({key: float(values[m]) for key, values in logged.items()})
            curve["log"].append(point)

    def actor_tensors(self, index: int) -> dict[str, np.ndarray]:
        """Member ``index``'s actor as named float32 arrays (the expert file's tensors)."""
        views = self.agent.actor_layout.unpack(self.params[index : index + 1, self._actor].detach().cpu())
        return {name: view[0].numpy().astype(np.float32) for name, view in views.items()}


def _record_evaluation(curves: list[dict[str, Any]], step: int, eval_returns: np.ndarray) -> None:
    """Each member's evaluation returns at ``step``, appended to its curve."""
    for m, curve in enumerate(curves):
        curve["eval"].append(
            {
                "env_steps": step,
                "return_mean": float(eval_returns[m].mean()),
                "return_std": float(eval_returns[m].std()),
            }
        )


def _report(progress, total_steps: int, step: int, updates: int, last_report: tuple, recent: list, eval_returns):
    """Call ``progress`` with the rates since ``last_report`` (time, step, updates); returns the new one."""
    now = time.perf_counter()
    seconds = max(now - last_report[0], 1e-9)
    means = [float(np.mean(r)) for r in recent if r]
    progress(
        OnlineProgress(
            env_steps=step,
            total_steps=total_steps,
            updates=updates,
            env_steps_per_second=(step - last_report[1]) / seconds,
            updates_per_second=(updates - last_report[2]) / seconds,
            recent_return=float(np.mean(means)) if means else None,
            eval_returns=None if eval_returns is None else [float(r) for r in eval_returns.mean(axis=1)],
        )
    )
    return now, step, updates
