"""Training throughput of the batched agents, printed as ratios measured in this run.

1. Per agent at OGBench's default size (B 1024, 512×3, obs 29 / act 8), M = ``--large-members`` (1), for every
   precision (``--precision``) and mode (``--modes``): update steps/s; achieved GFLOP/s (matrix-product FLOPs of one
   step counted by torch's FlopCounterMode); the share of those FLOPs the precision runs in bfloat16 (one eager step,
   :func:`matmul_flops_by_dtype`: the float32 input and output layers, GCIQL's critic before 2026-12-18, QRL's IQE
   latent products, are what is left); the fraction of this machine's float32 and bfloat16 matmul peaks (the faster
   of a 2048² product and the networks' own 1024×512·512×512, best of 7 timings, in the same run); and OGBench's
   JAX reference steps/s *for this run*: the JAX agents reach a fixed fraction of the float32 2048² matmul rate
   (:data:`REFERENCE_PEAK_FRACTION`, measured against that rate), so their steps/s here are that fraction × the
   2048² float32 rate measured now ÷ the FLOPs of one step (*derived*). With ``--jax-python`` (a scratch venv's
   Python with ``jax flax optax distrax ml_collections``) and ``--ogbench-impls`` (OGBench's ``impls/`` folder) the
   reference is *timed* instead: ``bench/jax_reference.py`` runs OGBench's own agents in that Python just before and
   just after each of ours, and the mean of the two is the reference (JAX is never one of our dependencies).
2. At a small size (B 256, 256×2): aggregate member-steps/s for M = 1, 4, 16, 64 per precision (first mode), as the
   gain over training the M members one after another (member-steps/s at M ÷ member-steps/s at M = 1) and as a
   fraction of matmul peak, plus the training state and the peak resident memory per member; with two precisions
   also bfloat16 ÷ float32 at each M — where bfloat16 pays and where it does not.

3. With ``--profile``: per agent, precision and mode at the default size, where one step's time goes (``torch.profiler``
   events sorted by ``bench/step_profile.py`` into matrix products, elementwise / normalisation, casts, optimiser,
   target update, sampling and other / Python), the matrix products' share of the step, and for compiled steps the
   graph breaks torch.compile reported.

Each measurement runs in a fresh subprocess (clean peak-memory numbers, no allocator state carried over).
Run: ``.venv/bin/python bench/bench_agents.py [--agents gcivl,gciql] [--precision float32,bfloat16]
[--modes eager,compiled] [--quick] [--device cuda]``.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

sys.path.insert(0, str(Path(__file__).parent))
from matmul_peak import matmul_peak_gflops, report_peaks  # noqa: E402

if TYPE_CHECKING:
    from gcrl_hpo.agents.base import Agent
    from gcrl_hpo.data.dataset import GoalDataset
    from gcrl_hpo.training.train import Member, MemberTrainer

#: OGBench's JAX agents (JAX 0.10.2 jit, AWR actor, B 1024, 512×3, M = 1) timed on this machine kind beside ours:
#: GCIQL 6.4, GCIVL 8.2, QRL 2.7, CRL 2.3 update steps/s at a measured float32 matmul peak of 330 GFLOP/s. As the
#: fraction of that peak they reach (steps/s × FLOPs per step counted here ÷ 330 GFLOP/s), which carries over to a
#: run on a faster or slower day of the same machine kind.
REFERENCE_PEAK_FRACTION = {"gciql": 0.3934, "gcivl": 0.4757, "qrl": 0.1611, "crl": 0.3300}
#: Goals as multiples of the JAX reference (issue 11): bfloat16 ≥ 2.5× compiled and ≥ 1.5× eager.
GOAL_VS_REFERENCE = {("bfloat16", "compiled"): 2.5, ("bfloat16", "eager"): 1.5}
PRECISIONS = ("float32", "bfloat16", "tf32")


def matmul_flops_by_dtype(fn) -> dict[str, int]:
    """``{dtype name: FLOPs}`` of the matrix products (mm, addmm, bmm, baddbmm: 2·m·k·n each) that ``fn()`` runs,
    forward and backward, by the dtype of the product's inputs."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    aten = torch.ops.aten
    plain, with_input = (aten.mm, aten.bmm), (aten.addmm, aten.baddbmm)

    class Count(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.flops: dict[str, int] = {}

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            packet = func.overloadpacket
            if packet in plain or packet in with_input:
                a, b = args[:2] if packet in plain else args[1:3]
                name = str(a.dtype).removeprefix("torch.")
                self.flops[name] = self.flops.get(name, 0) + 2 * a.numel() * b.shape[-1]
            return func(*args, **(kwargs or {}))

    with Count() as counter:
        fn()
    return counter.flops


def measure(
    agent_name: str,
    members: int,
    batch: int,
    hidden: tuple[int, ...],
    steps: int,
    device: str,
    compile: bool,
    precision: str = "float32",
    profile: bool = False,
) -> dict:
    """One configuration, in this process: steps/s, FLOPs per step, memory; with ``profile``, the step's time by
    category (:func:`step_profile.profile_step`) and torch.compile's graph breaks."""
    import torch

    from gcrl_hpo.agents.registry import agent_class, make_agent
    from gcrl_hpo.training.train import Member, MemberTrainer

    dataset = _synthetic_dataset()
    config = (
        agent_class(agent_name).default_config().replace(actor_hidden=hidden, value_hidden=hidden, batch_size=batch)
    )
    agent = make_agent(agent_name, config, 29, 8)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    population = [Member(m, m, 3e-4, 3.0) for m in range(members)]
    trainer = MemberTrainer(agent, dataset, population, device=device, compile=compile, precision=precision)
    flops, bf16_share = _flops_per_step(agent, dataset, trainer.members, device, precision)
    step_time = _seconds_per_step(trainer, steps, device)
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    extra = _profile(trainer, steps, device, compile) if profile else {}
    return {
        "steps_per_s": 1 / step_time,
        "member_chunk": trainer.member_chunk,
        "member_steps_per_s": members / step_time,
        "gflops_per_s": flops / step_time / 1e9,
        "bf16_flop_share": bf16_share,
        "params_per_member": agent.layout.total,
        "state_mb_per_member": _state_floats(trainer) * 4 / members / 2**20,
        "peak_rss_mb_per_member": (rss_after - rss_before) / 1024 / members,
        "peak_gpu_mb_per_member": torch.cuda.max_memory_allocated() / 2**20 / members
        if device.startswith("cuda")
        else None,
        **extra,
    }


def _synthetic_dataset() -> GoalDataset:
    """100 episodes of 1001 steps with random observations (29) and actions (8), generator seed 0, in OGBench's
    terminals/valids form."""
    import numpy as np

    from gcrl_hpo.data.dataset import GoalDataset

    rng = np.random.default_rng(0)
    length, episodes = 1001, 100
    n = length * episodes
    last = np.zeros(n, np.float32)
    last[length - 1 :: length] = 1
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1).astype(np.float32)
    return GoalDataset(
        rng.normal(size=(n, 29)).astype(np.float32),
        rng.uniform(-1, 1, (n, 8)).astype(np.float32),
        terminals,
        1 - last,
    )


def _flops_per_step(
    agent: Agent, dataset: GoalDataset, members: list[Member], device: str, precision: str
) -> tuple[int, float]:
    """FLOPs of one update step (torch's FlopCounterMode) and the share of its matrix-product FLOPs run in bfloat16,
    counted on an eager trainer in the run's precision: the counters see every matmul, and which dtype it runs in."""
    from torch.utils.flop_counter import FlopCounterMode

    from gcrl_hpo.training.train import MemberTrainer

    counted = MemberTrainer(agent, dataset, members, device=device, precision=precision)
    with FlopCounterMode(display=False) as counter:
        by_dtype = matmul_flops_by_dtype(counted.step)
    return counter.get_total_flops(), by_dtype.get("bfloat16", 0) / sum(by_dtype.values())


def _sync(device: str) -> None:
    """Waits for the work queued on a CUDA ``device``; nothing on any other."""
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _seconds_per_step(trainer: MemberTrainer, steps: int, device: str) -> float:
    """Seconds per update step: after 2 warm-up steps, the median of 3 timings of ``steps`` steps."""
    for _ in range(2):
        trainer.step()
    _sync(device)
    times = []
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        _sync(device)
        times.append((time.perf_counter() - start) / steps)
    return sorted(times)[1]


def _profile(trainer: MemberTrainer, steps: int, device: str, compile: bool) -> dict:
    """``{"profile": the step's time by category}`` (:func:`step_profile.profile_step`), with ``compile`` also
    ``"graph_breaks"``: the graph breaks torch.compile reported."""
    from step_profile import profile_step

    extra = {"profile": profile_step(trainer.step, steps=max(3, min(steps, 5)), sync=partial(_sync, device))}
    if compile:
        from torch._dynamo.utils import counters

        extra["graph_breaks"] = sum(counters["graph_break"].values())
    return extra


def _state_floats(trainer: MemberTrainer) -> int:
    """The floats of the training state as counted here: 3 per parameter, plus the target parameters if any."""
    state = trainer.state
    return state.params.numel() * 3 + (state.target.numel() if state.target is not None else 0)


def run_subprocess(*args: str) -> dict:
    result = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(result.stderr[-3000:])
    return json.loads(result.stdout.strip().splitlines()[-1])


def jax_reference(args: argparse.Namespace, agent: str, batch: int, hidden: str) -> float | None:
    """OGBench's JAX ``agent`` timed now (update steps/s, ``bench/jax_reference.py`` under ``--jax-python``), or
    ``None`` without ``--jax-python``."""
    if not args.jax_python:
        return None
    script = str(Path(__file__).with_name("jax_reference.py"))
    command = [args.jax_python, script, "--impls", args.ogbench_impls, "--agents", agent, "--batch", str(batch)]
    result = subprocess.run([*command, "--hidden", hidden], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"the JAX reference failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])[agent]


def child_flags(device: str, mode: str, precision: str, profile: bool = False) -> list[str]:
    flags = ["--device", device, "--precision", precision, *(["--compile"] if mode == "compiled" else [])]
    return flags + (["--profile"] if profile else [])


def main() -> None:
    parser = _parser()
    args = parser.parse_args()
    if (args.jax_python is None) != (args.ogbench_impls is None):
        parser.error("--jax-python and --ogbench-impls go together: the scratch Python and OGBench's impls/ folder")
    precisions, modes = _checked_choices(parser, args)
    if args.child:
        print(json.dumps(_measure_child(args, precisions[0])))
        return

    from gcrl_hpo.agents.registry import AGENTS

    agents = [a for a in args.agents.split(",") if a in AGENTS]
    parts = set((args.sizes or "default,small").split(","))
    peak, peak_bf16, reference_rate = report_peaks(args.device)
    if args.profile:
        profile_table(agents, args, precisions, modes)
        return
    if "default" in parts:
        default_size(agents, peak, peak_bf16, args, precisions, modes, reference_rate)
    if "small" in parts:
        small_size(agents, peak, args, precisions, modes[0])
    # A shared machine's speed drifts: the peak again at the end, so a fraction above can be read against both.
    after = matmul_peak_gflops(args.device)
    print(f"matmul peak again at the end: {after:.1f} GFLOP/s (fractions above use {peak:.1f}; × {peak / after:.2f})")


def _parser() -> argparse.ArgumentParser:
    """The command line: the benchmark's options and ``--child``, one measurement (:func:`measure`)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="gciql,gcivl,qrl,crl")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="fewer timed steps and M up to 16")
    parser.add_argument("--large-members", type=int, default=1, help="M at the default size (e.g. 64 on a GPU)")
    parser.add_argument(
        "--precision", default="float32", help="comma-separated: float32, bfloat16, tf32 (e.g. float32,bfloat16)"
    )
    parser.add_argument("--modes", default="eager", help="comma-separated: eager, compiled (compilation not timed)")
    parser.add_argument("--compile", action="store_true", help="the same as --modes compiled")
    parser.add_argument("--sizes", default=None, help="which parts to run: default,small (both by default)")
    parser.add_argument("--profile", action="store_true", help="where one step's time goes, at the default size")
    parser.add_argument("--jax-python", default=None, help="a scratch venv's python with jax, flax, optax, distrax")
    parser.add_argument("--ogbench-impls", default=None, help="OGBench's impls/ folder (with --jax-python)")
    parser.add_argument("--child", nargs=5, metavar=("AGENT", "M", "B", "HIDDEN", "STEPS"))
    return parser


def _checked_choices(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """The ``--precision`` and ``--modes`` lists (``--compile``: compiled only); a parser error for an empty list or
    a value not offered."""
    precisions = [p.strip() for p in args.precision.split(",") if p.strip()]
    modes = ["compiled"] if args.compile else [m.strip() for m in args.modes.split(",") if m.strip()]
    for name, values, allowed in (("--precision", precisions, PRECISIONS), ("--modes", modes, ("eager", "compiled"))):
        if not values or any(v not in allowed for v in values):
            parser.error(f"{name} takes a comma-separated list of {', '.join(allowed)}; got {values}")
    return precisions, modes


def _measure_child(args: argparse.Namespace, precision: str) -> dict:
    """:func:`measure` of the configuration ``--child AGENT M B HIDDEN STEPS`` names, in ``precision``."""
    agent, members, batch, hidden, steps = args.child
    dims = tuple(int(d) for d in hidden.split(","))
    return measure(
        agent, int(members), int(batch), dims, int(steps), args.device, args.compile, precision, args.profile
    )


def default_size(
    agents: list[str],
    peak: float,
    peak_bf16: float,
    args: argparse.Namespace,
    precisions: list[str],
    modes: list[str],
    reference_rate: float,
) -> None:
    print("\ndefault size: B 1024, hidden 512×3, obs 29 / act 8")
    if args.jax_python:
        print("ref = OGBench's JAX agent timed in this run (bench/jax_reference.py), mean of just before and after")
    else:
        print(
            "ref = the JAX reference here, derived: its fraction of the float32 2048² rate (REFERENCE_PEAK_FRACTION) "
            f"× {reference_rate:.1f} GFLOP/s ÷ the FLOPs of one step"
        )
    print(
        f"{'agent':6} {'precision':9} {'mode':8} {'M':>3} {'steps/s':>8} {'ref':>6} {'×ref':>6} {'goal':>5} "
        f"{'GFLOP/s':>8} {'of f32 pk':>9} {'of bf16 pk':>10} {'bf16 FLOPs':>10}"
    )
    for agent in agents:
        m = args.large_members
        for precision in precisions:
            for mode in modes:
                flags = child_flags(args.device, mode, precision)
                before = jax_reference(args, agent, 1024, "512,512,512")
                r = run_subprocess(agent, str(m), "1024", "512,512,512", "3" if args.quick else "8", *flags)
                if before is None and agent not in REFERENCE_PEAK_FRACTION:
                    ref = math.nan  # HIQL, GCBC: never timed beside JAX on the reference machine; pass --jax-python
                elif before is None:
                    ref = REFERENCE_PEAK_FRACTION[agent] * reference_rate / (r["gflops_per_s"] / r["steps_per_s"])
                else:
                    ref = (before + jax_reference(args, agent, 1024, "512,512,512")) / 2
                goal = GOAL_VS_REFERENCE.get((precision, mode))
                ratio = r["steps_per_s"] / ref
                verdict = "" if goal is None or math.isnan(ratio) else (" ok" if ratio >= goal else " BELOW")
                print(
                    f"{agent:6} {precision:9} {mode:8} {m:>3} {r['steps_per_s']:8.2f} {ref:6.2f} {ratio:6.2f} "
                    f"{goal if goal is not None else '—':>5} {r['gflops_per_s']:8.1f} {r['gflops_per_s'] / peak:9.1%} "
                    f"{r['gflops_per_s'] / peak_bf16:10.1%} {r.get('bf16_flop_share', 0.0):10.1%}{verdict}",
                    flush=True,
                )


def profile_table(agents: list[str], args: argparse.Namespace, precisions: list[str], modes: list[str]) -> None:
    """Milliseconds of one step by category, per agent, precision and mode (B 1024, 512×3, M = --large-members)."""
    from step_profile import CATEGORIES

    short = {"matrix products": "matmul", "elementwise / normalisation": "elemwise", "other / Python": "other"}
    names = [short.get(c, c.split()[0]) for c in CATEGORIES]
    print(f"\nprofile: ms per step by category, B 1024, 512×3, M {args.large_members} (torch.profiler, self CPU time)")
    print(f"{'agent':6} {'precision':9} {'mode':8} " + " ".join(f"{n:>9}" for n in names) + "   total  matmul%  breaks")
    for agent in agents:
        for precision in precisions:
            for mode in modes:
                flags = child_flags(args.device, mode, precision, profile=True)
                r = run_subprocess(agent, str(args.large_members), "1024", "512,512,512", "5", *flags)
                p = r["profile"]
                cells = " ".join(f"{1e3 * p[c]:9.2f}" for c in CATEGORIES)
                breaks = r.get("graph_breaks")
                print(
                    f"{agent:6} {precision:9} {mode:8} {cells} {1e3 * p['total']:7.1f} "
                    f"{p['matrix products'] / p['total']:7.1%} {'—' if breaks is None else breaks:>7}",
                    flush=True,
                )


def small_size(agents: list[str], peak: float, args: argparse.Namespace, precisions: list[str], mode: str) -> None:
    print(
        f"\nsmall size ({mode}): B 256, hidden 256×2; gain = member-steps/s at M ÷ member-steps/s at M = 1; "
        "÷(M·r1) = gain / M; vs f32 = member-steps/s ÷ float32's at the same M"
    )
    print(
        f"{'agent':6} {'precision':9} {'M':>3} {'member-steps/s':>15} {'gain':>6} {'÷(M·r1)':>8} {'vs f32':>7} "
        f"{'of f32 pk':>9} {'state MB/m':>10} {'RSS MB/m':>9} {'chunk':>5}"
    )
    sizes = (1, 4, 16) if args.quick else (1, 4, 16, 64)
    for agent in agents:
        float32_rates: dict[int, float] = {}
        jax_rate = jax_reference(args, agent, 256, "256,256")
        if jax_rate is not None:
            print(f"{agent:6} OGBench's JAX agent, one member, timed now: {jax_rate:.1f} steps/s")
        for precision in precisions:
            base = None
            for m in sizes:
                steps = "5" if args.quick else str(max(5, 40 // m))
                r = run_subprocess(agent, str(m), "256", "256,256", steps, *child_flags(args.device, mode, precision))
                rate = r["member_steps_per_s"]
                base = base or rate
                if precision == "float32":
                    float32_rates[m] = rate
                versus = f"{rate / float32_rates[m]:7.2f}" if m in float32_rates else f"{'—':>7}"
                print(
                    f"{agent:6} {precision:9} {m:>3} {rate:15.1f} {rate / base:6.2f} {rate / base / m:8.3f} {versus} "
                    f"{r['gflops_per_s'] / peak:9.1%} {r['state_mb_per_member']:10.2f} "
                    f"{r['peak_rss_mb_per_member']:9.1f} {r['member_chunk']:>5}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
