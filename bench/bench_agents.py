"""Training throughput of the batched agents, printed as ratios measured in this run.

1. Per agent at OGBench's default size (B 1024, 512×3, obs 29 / act 8), M = 1: update steps/s, achieved GFLOP/s
   (matrix-product FLOPs of one step counted by torch's FlopCounterMode) and the fraction of this machine's matmul peak
   (a 2048² float32 matmul, timed in the same run), next to OGBench's JAX reference steps/s on this machine kind
   (agents-reference §10, AWR variants).
2. At a small size (B 256, 256×2): aggregate member-steps/s for M = 1, 4, 16, 64, as the gain over training the
   M members one after another (member-steps/s at M ÷ member-steps/s at M = 1) and as a fraction of matmul peak,
   plus the training state and the peak resident memory per member.

Each measurement runs in a fresh subprocess (clean peak-memory numbers, no allocator state carried over).
Run: ``.venv/bin/python bench/bench_agents.py [--agents gcivl,gciql] [--quick] [--device cuda]``.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

# OGBench's JAX implementation with the AWR actor on this machine kind (agents-reference §10).
REFERENCE_STEPS_PER_S = {"gciql": 3.71, "gcivl": 4.02, "qrl": 1.24, "crl": 1.21}
GOAL_VS_REFERENCE = {"gciql": 1.2, "gcivl": 1.2, "qrl": 2.0, "crl": 1.2}


def matmul_peak_gflops(device: str) -> float:
    import torch

    a = torch.randn(2048, 2048, device=device)
    best = float("inf")
    for _ in range(5):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(4):
            a @ a
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        best = min(best, (time.perf_counter() - start) / 4)
    return 2 * 2048**3 / best / 1e9


def measure(
    agent_name: str, members: int, batch: int, hidden: tuple[int, ...], steps: int, device: str, compile: bool
) -> dict:
    """One configuration, in this process: steps/s, FLOPs per step, memory."""
    import numpy as np
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from gcrl_hpo.agents import agent_class, make_agent
    from gcrl_hpo.data.dataset import GoalDataset
    from gcrl_hpo.train import Member, MemberTrainer

    rng = np.random.default_rng(0)
    length, episodes = 1001, 100
    n = length * episodes
    last = np.zeros(n, np.float32)
    last[length - 1 :: length] = 1
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1).astype(np.float32)
    dataset = GoalDataset(
        rng.normal(size=(n, 29)).astype(np.float32),
        rng.uniform(-1, 1, (n, 8)).astype(np.float32),
        terminals,
        1 - last,
    )
    config = (
        agent_class(agent_name).default_config().replace(actor_hidden=hidden, value_hidden=hidden, batch_size=batch)
    )
    agent = make_agent(agent_name, config, 29, 8)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    trainer = MemberTrainer(
        agent, dataset, [Member(m, m, 3e-4, 3.0) for m in range(members)], device=device, compile=compile
    )
    counted = MemberTrainer(agent, dataset, trainer.members, device=device)  # eager: the counter sees every matmul
    with FlopCounterMode(display=False) as counter:
        counted.step()
    flops = counter.get_total_flops()
    del counted

    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    for _ in range(2):
        trainer.step()
    sync()
    times = []
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        sync()
        times.append((time.perf_counter() - start) / steps)
    step_time = sorted(times)[1]
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    state_floats = trainer.state.params.numel() * 3 + (
        trainer.state.target.numel() if trainer.state.target is not None else 0
    )
    return {
        "steps_per_s": 1 / step_time,
        "member_steps_per_s": members / step_time,
        "gflops_per_s": flops / step_time / 1e9,
        "params_per_member": agent.layout.total,
        "state_mb_per_member": state_floats * 4 / members / 2**20,
        "peak_rss_mb_per_member": (rss_after - rss_before) / 1024 / members,
        "peak_gpu_mb_per_member": torch.cuda.max_memory_allocated() / 2**20 / members
        if device.startswith("cuda")
        else None,
    }


def run_subprocess(*args: str) -> dict:
    result = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(result.stderr[-3000:])
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="gciql,gcivl,qrl,crl")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="fewer timed steps and M up to 16")
    parser.add_argument("--large-members", type=int, default=1, help="M at the default size (e.g. 64 on a GPU)")
    parser.add_argument("--compile", action="store_true", help="torch.compile the step (compilation not timed)")
    parser.add_argument("--sizes", default=None, help="which parts to run: default,small (both by default)")
    parser.add_argument("--child", nargs=5, metavar=("AGENT", "M", "B", "HIDDEN", "STEPS"))
    args = parser.parse_args()
    if args.child:
        agent, members, batch, hidden, steps = args.child
        dims = tuple(int(d) for d in hidden.split(","))
        print(json.dumps(measure(agent, int(members), int(batch), dims, int(steps), args.device, args.compile)))
        return

    from gcrl_hpo.agents import AGENTS

    agents = [a for a in args.agents.split(",") if a in AGENTS]
    extra = ["--device", args.device, *(["--compile"] if args.compile else [])]
    parts = set((args.sizes or "default,small").split(","))
    peak = matmul_peak_gflops(args.device)
    mode = "compiled" if args.compile else "eager"
    print(f"matmul peak (2048² float32 on {args.device}): {peak:.1f} GFLOP/s; mode: {mode}")
    if "default" in parts:
        default_size(agents, peak, args, extra)
    if "small" in parts:
        small_size(agents, peak, args, extra)
    # A shared machine's speed drifts: the peak again at the end, so a fraction above can be read against both.
    after = matmul_peak_gflops(args.device)
    print(f"matmul peak again at the end: {after:.1f} GFLOP/s (fractions above use {peak:.1f}; × {peak / after:.2f})")


def default_size(agents: list[str], peak: float, args: argparse.Namespace, extra: list[str]) -> None:
    print("\ndefault size: B 1024, hidden 512×3, obs 29 / act 8")
    print(f"{'agent':6} {'M':>3} {'steps/s':>8} {'ref':>6} {'×ref':>6} {'goal':>6} {'GFLOP/s':>8} {'of peak':>8}")
    for agent in agents:
        m = args.large_members
        r = run_subprocess(agent, str(m), "1024", "512,512,512", "3" if args.quick else "8", *extra)
        ref = REFERENCE_STEPS_PER_S[agent]
        print(
            f"{agent:6} {m:>3} {r['steps_per_s']:8.2f} {ref:6.2f} {r['steps_per_s'] / ref:6.2f} "
            f"{GOAL_VS_REFERENCE[agent]:6.1f} {r['gflops_per_s']:8.1f} {r['gflops_per_s'] / peak:8.1%}"
        )


def small_size(agents: list[str], peak: float, args: argparse.Namespace, extra: list[str]) -> None:
    print("\nsmall size: B 256, hidden 256×2; gain = member-steps/s at M ÷ member-steps/s at M = 1; ÷(M·r1) = gain / M")
    print(
        f"{'agent':6} {'M':>3} {'member-steps/s':>15} {'gain':>6} {'÷(M·r1)':>8} {'of peak':>8} "
        f"{'state MB/m':>10} {'RSS MB/m':>9}"
    )
    sizes = (1, 4, 16) if args.quick else (1, 4, 16, 64)
    for agent in agents:
        base = None
        for m in sizes:
            steps = "5" if args.quick else str(max(5, 40 // m))
            r = run_subprocess(agent, str(m), "256", "256,256", steps, *extra)
            base = base or r["member_steps_per_s"]
            print(
                f"{agent:6} {m:>3} {r['member_steps_per_s']:15.1f} {r['member_steps_per_s'] / base:6.2f} "
                f"{r['member_steps_per_s'] / base / m:8.3f} "
                f"{r['gflops_per_s'] / peak:8.1%} {r['state_mb_per_member']:10.2f} {r['peak_rss_mb_per_member']:9.1f}"
            )


if __name__ == "__main__":
    main()
