"""Lockstep against OGBench's own JAX agent: the same initial parameters, the same batches, step by step.

``bench/jax_lockstep.py`` (under ``--jax-python``) creates OGBench's agent (``--agent``, default ``hiql``) for one
``--seed``, draws ``--steps`` batches with OGBench's dataset class, trains on them and saves its initial and final
parameters, the batches and every logged loss. Here our agent (float32, one member) starts from those initial
parameters, copied name by name into its flat row (and its target), and takes its steps on the same batches. A
difference in the networks, the losses, Adam or the target EMA shows at once as a loss that parts from JAX's in the
first steps; float rounding alone makes the two drift apart slowly (the training is chaotic), not jump.

Prints, for each loss, JAX's value, ours and the relative difference at a few steps and the largest relative
difference over the first 10 and over all steps; then, per parameter group, the relative distance of the final
parameters (‖ours − JAX‖ / ‖JAX − initial‖: 0 is the same endpoint, 1 as far from it as training moved). With
``--eval-episodes``, OGBench's ``evaluate`` of JAX's final parameters beside our evaluator of the same parameters
(loaded into our agent: a difference here is the evaluation's, not the training's) and of our own final parameters.

    .venv/bin/python bench/bench_lockstep.py --jax-python /tmp/jaxvenv/bin/python --ogbench-impls /tmp/ogbench/impls
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_fidelity import DEFAULT_DATASET, LOSSES, _env  # noqa: E402

_ACTOR = {"actor/pi/mean": "modules_actor/mean_net", "actor/pi": "modules_actor/actor_net"}
# Our network prefix → OGBench's Flax module path, per agent (the target group's modules read ``modules_target_*``).
FLAX_MODULES = {
    "gcivl": {"value/v": "modules_value/value_net", **_ACTOR},
    "gciql": {"critic/q": "modules_critic/value_net", "value/v": "modules_value/value_net", **_ACTOR},
    "qrl": {"value/phi": "modules_value/phi", **_ACTOR},
    "crl": {
        "critic/phi": "modules_critic/phi",
        "critic/psi": "modules_critic/psi",
        "value/phi": "modules_value/phi",
        "value/psi": "modules_value/psi",
        **_ACTOR,
    },  # fmt: skip
    "hiql": {
        "goal_rep/phi": "modules_goal_rep/layers_0",
        "value/v": "modules_value/value_net",
        "actor/low/mean": "modules_low_actor/mean_net",
        "actor/low": "modules_low_actor/actor_net",
        "actor/high/mean": "modules_high_actor/mean_net",
        "actor/high": "modules_high_actor/actor_net",
    },
    "gcbc": _ACTOR,
}
# Single parameters, ours → OGBench's (QRL's IQE mixing logit and its dual variable's log).
FLAX_PARAMS = {
    "qrl": {"value/iqe/alpha_logit": "modules_value/alpha/value", "dual/lambda/log": "modules_lam/log_value"}
}
# OGBench's config where its default differs from ours: our AWR actor (OGBench's default for these is DDPG+BC).
AWR_ACTOR_AGENTS = ("gciql", "qrl", "crl")
# Our logged loss → OGBench's, for the agents bench_fidelity.py does not list.
LOCKSTEP_LOSSES = {
    **LOSSES,
    "gciql": {"value/loss": "value/value_loss", "critic/loss": "critic/critic_loss", "actor/loss": "actor/actor_loss"},
    "qrl": {
        "value/loss": "value/value_loss",
        "value/d_pos_loss": "value/d_pos_loss",
        "dual/loss": "value/lam_loss",
        "actor/loss": "actor/actor_loss",
    },  # fmt: skip
    "crl": {
        "critic/loss": "critic/contrastive_loss",
        "value/loss": "value/contrastive_loss",
        "actor/loss": "actor/actor_loss",
    },  # fmt: skip
}
# The agents whose losses read no value goals (their sampler statistics skip them).
NO_VALUE_GOALS = ("gcbc",)
# Our batch key → OGBench's, where they differ.
BATCH_KEYS = {"hiql": {"actor_goals": "high_actor_goals"}}
_KINDS = {"w": "kernel", "b": "bias", "ln_scale": "scale", "ln_bias": "bias"}


def flax_name(agent: str, name: str, target: bool = False) -> str:
    """OGBench's path of our parameter ``name`` (``value/v/1/ln_scale`` → ``modules_value/value_net/LayerNorm_1/
    scale``; a head's ``actor/pi/mean/w`` → ``modules_actor/mean_net/kernel``)."""
    if name in FLAX_PARAMS.get(agent, {}):
        return FLAX_PARAMS[agent][name]
    prefix = max((p for p in FLAX_MODULES[agent] if name.startswith(p + "/")), key=len, default=None)
    if prefix is None:
        raise KeyError(f"no OGBench module for {name!r} of {agent}")
    module = FLAX_MODULES[agent][prefix]
    if target:
        module = module.replace("modules_", "modules_target_", 1)
    *layer, kind = name[len(prefix) + 1 :].split("/")
    if not layer:
        return f"{module}/{_KINDS[kind]}"
    return f"{module}/{'LayerNorm' if kind.startswith('ln_') else 'Dense'}_{layer[0]}/{_KINDS[kind]}"


def flat_row(agent, saved, stage: str, layout=None, target: bool = False):
    """``[1, P]`` float32: our flat row of ``layout`` (the agent's, by default) from the saved ``<stage>/<path>``."""
    import torch

    layout = layout or agent.layout
    parts = []
    for spec in layout.specs:
        value = saved[f"{stage}/{flax_name(agent.name, spec.name, target)}"]
        if value.shape == () and spec.shape == (1,):  # a scalar Flax parameter
            value = value.reshape(1)
        if value.shape != spec.shape:
            raise ValueError(f"{spec.name}: OGBench's shape {value.shape}, ours {spec.shape}")
        parts.append(torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32)).reshape(-1))
    return torch.cat(parts).unsqueeze(0)


class RecordedBatches:
    """A sampler that returns JAX's batches in order (``[1, B, …]`` per key, our key names)."""

    def __init__(self, agent: str, saved, keys: list[str], dtype=None):
        import torch

        rename = BATCH_KEYS.get(agent, {})
        self._batches = {k: torch.from_numpy(saved[f"batch/{rename.get(k, k)}"]).to(dtype) for k in keys}
        self._step = 0

    def sample(self, batch_size: int) -> dict:
        batch = {k: v[self._step].unsqueeze(0) for k, v in self._batches.items()}
        self._step += 1
        return batch


def our_config(args: argparse.Namespace):
    """Our agent's default config at ``--hidden`` and ``--batch``."""
    from gcrl_hpo.agents.registry import agent_class

    hidden = tuple(int(h) for h in args.hidden.split(","))
    return agent_class(args.agent).default_config().replace(actor_hidden=hidden, value_hidden=hidden,
                                                             batch_size=args.batch)  # fmt: skip


def jax_settings(agent: str, alpha: float) -> list[str]:
    """``--set`` arguments giving OGBench's agent our actor: AWR at our α where its default is DDPG+BC."""
    return ["--set", "actor_loss='awr'", "--set", f"alpha={alpha!r}"] if agent in AWR_ACTOR_AGENTS else []


def run_jax(args: argparse.Namespace, out: Path) -> float:
    """OGBench's run (``jax_lockstep.py``) into ``out``; its wall time."""
    script = str(Path(__file__).with_name("jax_lockstep.py"))
    command = [args.jax_python, script, "--impls", args.ogbench_impls, "--agent", args.agent, "--dataset",
               args.dataset, "--dataset-dir", args.dataset_dir, "--seed", str(args.seed), "--steps", str(args.steps),
               "--batch", str(args.batch), "--hidden", args.hidden, "--eval-episodes", str(args.eval_episodes),
               "--out", str(out), *jax_settings(args.agent, our_config(args).awr_temperature)]  # fmt: skip
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env={"MUJOCO_GL": "egl", **_env()})
    if done.returncode != 0:
        raise RuntimeError(f"the JAX run failed:\n{done.stderr[-3000:]}")
    return time.perf_counter() - start


def run_ours(args: argparse.Namespace, saved, float64: bool = False):
    """Our agent (the default config at ``--hidden`` and ``--batch``) on the dataset, in :func:`lockstep` with the
    saved JAX run."""
    from gcrl_hpo.agents.registry import make_agent
    from gcrl_hpo.data.loading import load_offline_data

    data = load_offline_data(args.dataset, args.dataset_dir, download=False)
    agent = make_agent(args.agent, our_config(args), data.train.obs_dim, data.train.action_dim)
    return lockstep(agent, data.train, saved, args.steps, float64)


def lockstep(agent, dataset, saved, steps: int, float64: bool = False):
    """Our trainer (one member) from JAX's initial parameters on JAX's batches: ``(trainer, {our loss name: [steps]},
    our own sampler of ``dataset``)``; ``dataset`` only builds the trainer (its sampler is set aside).

    ``float64``: parameters, moments, target and batches in float64 (the losses compute in the parameters' dtype),
    the control run: the float32 runs' distance from it is what their rounding alone grows into."""
    import torch

    from gcrl_hpo.agents.optim import AdamState
    from gcrl_hpo.training.train import Member, MemberTrainer, TrainState

    config = agent.config
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, config.learning_rate, config.awr_temperature)])
    state = trainer.state
    state.params.copy_(flat_row(agent, saved, "init"))
    if state.target is not None:
        state.target.copy_(flat_row(agent, saved, "init", agent.target_layout, target=True))
    dtype = torch.float64 if float64 else torch.float32
    if float64:
        params = state.params.double()
        target = state.target.double() if state.target is not None else None
        trainer.state = TrainState(params, target, AdamState.zeros_like(params), state.steps, state.diverged_at)
    own = trainer.sampler
    keys = list(own.sample(config.batch_size))
    trainer.sampler = RecordedBatches(agent.name, saved, keys, dtype)
    losses: dict[str, list[float]] = {name: [] for name in LOCKSTEP_LOSSES[agent.name]}
    for _ in range(steps):
        info = trainer.step()
        for name in losses:
            losses[name].append(float(info[name][0]))
    return trainer, losses, own


def sampler_statistics(batches: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per sample: each goal's distance to the state (over all observation dimensions), whether it is the state,
    and the mask."""
    obs = batches["observations"].reshape(-1, batches["observations"].shape[-1])
    out = {"masks": batches["masks"].reshape(-1)}
    for key in ("next_observations", "value_goals", "actor_goals", "low_actor_goals", "high_actor_targets"):
        if key in batches:
            distance = np.linalg.norm(batches[key].reshape(obs.shape) - obs, axis=-1)
            out[f"‖{key} − s‖"] = distance
            if key != "next_observations":
                out[f"{key} = s"] = (distance == 0).astype(float)
    return out


def print_sampler(agent: str, saved, own, steps: int, batch: int) -> None:
    """OGBench's batches beside as many of our sampler's, statistic by statistic (z: difference / standard error)."""
    rename = BATCH_KEYS.get(agent, {})
    drawn = [own.sample(batch) for _ in range(steps)]
    mine = sampler_statistics({k: np.stack([d[k][0].numpy() for d in drawn]) for k in drawn[0]})
    theirs = sampler_statistics({k: saved[f"batch/{rename.get(k, k)}"] for k in drawn[0]})
    print(f"sampler, {steps} × {batch} samples each side (mean; z = difference / its standard error):")
    skipped = ("masks", "value_goals") if agent in NO_VALUE_GOALS else ()
    if skipped:
        print(f"  ({agent} reads no value goals: their rows are left out)")
    for name, a in theirs.items():
        if any(key in name for key in skipped):
            continue
        b = mine[name]
        z = (b.mean() - a.mean()) / np.sqrt(a.var() / a.size + b.var() / b.size + 1e-30)
        print(f"  {name:26} JAX {a.mean():9.4f}  ours {b.mean():9.4f}  z {z:+6.2f}")


def print_losses(agent: str, saved, losses: dict, exact: dict, steps: int) -> None:
    """Per loss: JAX's and ours and their relative difference at a few steps, beside the relative distance of each
    float32 run from our float64 run on the same batches (the run without rounding to speak of)."""
    marks = sorted({s for s in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000) if s <= steps} | {steps})
    for ours_name, theirs_name in LOCKSTEP_LOSSES[agent].items():
        theirs = saved[f"info/{theirs_name}"]
        mine, reference = np.asarray(losses[ours_name]), np.asarray(exact[ours_name])
        scale = np.maximum(np.abs(reference), 1e-12)
        apart, jax_off, ours_off = (
            np.abs(mine - theirs) / scale,
            np.abs(theirs - reference) / scale,
            np.abs(mine - reference) / scale,
        )
        print(f"{theirs_name}: largest relative difference JAX–ours {apart[:10].max():.1e} over steps 1–10, "
              f"{apart.max():.1e} over all {steps}")  # fmt: skip
        print(f"  {'step':>6} {'JAX':>12} {'ours':>12} {'JAX–ours':>9} {'JAX–float64':>12} {'ours–float64':>13}")
        for s in marks:
            i = s - 1
            print(f"  {s:>6} {theirs[i]:12.6f} {mine[i]:12.6f} {apart[i]:9.1e} {jax_off[i]:12.1e} {ours_off[i]:13.1e}")


def print_params(trainer, exact, saved) -> None:
    """Per group, the final parameters' distances (JAX–ours, JAX–float64, ours–float64) over how far JAX's moved."""
    agent = trainer.agent
    init, final = flat_row(agent, saved, "init")[0], flat_row(agent, saved, "final")[0]
    ours, reference = trainer.state.params[0], exact.state.params[0].float()
    print("final parameters, ‖a − b‖ / ‖JAX's final − initial‖ per group:")
    print(f"  {'group':9} {'JAX–ours':>9} {'JAX–float64':>12} {'ours–float64':>13}")
    for group, (start, end) in agent.layout.groups.items():
        moved = float((final[start:end] - init[start:end]).norm())
        a, b, c = (float((x[start:end] - y[start:end]).norm()) / moved
                   for x, y in ((ours, final), (final, reference), (ours, reference)))  # fmt: skip
        print(f"  {group:9} {a:9.1e} {b:12.1e} {c:13.1e}")


def print_evaluation(args: argparse.Namespace, trainer, saved) -> None:
    import torch

    from gcrl_hpo.evaluation.rollout import evaluate_members

    agent = trainer.agent
    rows = torch.cat([flat_row(agent, saved, "final"), trainer.state.params])
    result = evaluate_members(agent, rows, args.dataset, episodes_per_task=args.eval_episodes, seed=args.seed)
    success = np.asarray(result.episode_success, dtype=float).reshape(2, -1)
    distance = np.asarray(result.final_distance, dtype=float).reshape(2, -1)
    print(f"evaluation, {args.eval_episodes} episodes per task (mean ± standard error over episodes):")
    for label, s, d in (
        ("JAX's parameters, OGBench's evaluate", saved["eval/success"].ravel(), saved["eval/final_distance"].ravel()),
        ("JAX's parameters, our evaluator", success[0], distance[0]),
        ("our parameters, our evaluator", success[1], distance[1]),
    ):
        se = lambda x: x.std(ddof=1) / np.sqrt(len(x))  # noqa: E731
        print(f"  {label:38} success {s.mean():.3f} ± {se(s):.3f}   final distance {d.mean():6.2f} ± {se(d):.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jax-python", required=True)
    parser.add_argument("--ogbench-impls", required=True)
    parser.add_argument("--agent", default="hiql", choices=sorted(FLAX_MODULES))
    parser.add_argument("--dataset", default=DEFAULT_DATASET)
    parser.add_argument("--dataset-dir", default="/tmp/fidelity-data")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--eval-episodes", type=int, default=0, help="evaluation episodes per task (0: none)")
    parser.add_argument("--saved", help="the .npz of an earlier JAX run (skips the JAX run)")
    args = parser.parse_args()
    path = Path(args.saved or f"/tmp/lockstep-{args.agent}-{args.seed}-{args.steps}.npz")
    if not args.saved:
        seconds = run_jax(args, path)
        print(f"JAX: {args.steps} steps of {args.agent} (seed {args.seed}) in {seconds:.0f} s → {path}")
    saved = np.load(path)
    start = time.perf_counter()
    trainer, losses, own = run_ours(args, saved)
    print(f"ours: the same {args.steps} steps in {time.perf_counter() - start:.0f} s (float32, eager)")
    exact_trainer, exact, _ = run_ours(args, saved, float64=True)
    print_losses(args.agent, saved, losses, exact, args.steps)
    print_params(trainer, exact_trainer, saved)
    print_sampler(args.agent, saved, own, args.steps, args.batch)
    if args.eval_episodes:
        print_evaluation(args, trainer, saved)


if __name__ == "__main__":
    main()
