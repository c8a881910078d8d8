"""The chance spread of ``bench/bench_precision.py --report``: every run's Δ from the unperturbed float32 run, the
float32 controls' |Δ| (same code, same seeds, initial parameters moved by ~1e-6) and where each bfloat16 run falls
among them. ``runs`` maps ``(agent, stored run name)`` to a run's JSON record."""

from __future__ import annotations


def mean(values: list[float]) -> float:
    """The plain mean, sum ÷ count: every mean the precision report prints or compares."""
    return sum(values) / len(values)


def report_spread(agent: str, tags: list[str], runs: dict, width: int) -> None:
    """Every run's Δ from the unperturbed float32 run; the float32 controls' |Δ| (the chance spread: same code, same
    seeds, initial parameters moved by ~1e-6) and where each bfloat16 run falls among them."""
    _report_every_run(agent, tags, runs, width)
    controls = [t for t in tags if t.startswith("float32-perturbed")]
    if not controls:
        print("  no float32 controls (--perturb): no chance spread")
        return
    spread = _report_controls(agent, controls, runs, width)
    sds = _report_run_mean_sd(agent, controls, runs), _report_per_seed_sd(agent, controls, runs)
    for tag in tags:
        if not tag.startswith("float32"):
            _report_placement(agent, tag, runs, width, spread, sds)


def _deltas(run: dict, f32: dict) -> tuple[float, float]:
    """``run``'s mean success and mean final distance less the float32 run ``f32``'s."""
    return mean(run["success"]) - mean(f32["success"]), mean(run["final_distance"]) - mean(f32["final_distance"])


def _rank(value: float, spread: list[float]) -> str:
    below = sum(v < value for v in spread)
    return f"larger than {below} of {len(spread)} controls" if spread else "no controls"


def _control_seed(run: dict) -> str:
    seed = run.get("perturb_seed")
    return str(seed if seed is not None else 12345)  # runs before --perturb-seed used generator seed 12345


def _report_every_run(agent: str, tags: list[str], runs: dict, width: int) -> None:
    """The table of every run's mean success, mean final distance, their Δ from float32 and its training time."""
    f32 = runs[agent, "float32"]
    base_s, base_d = mean(f32["success"]), mean(f32["final_distance"])
    print(f"\n  {agent}: every run vs float32 (mean success {base_s:.3f}, mean final distance {base_d:.2f})")
    print(f"  {'run':{width}} {'success':>8} {'distance':>8} {'Δ succ':>8} {'Δ dist':>8} {'train s':>8}")
    for tag in tags:
        run = runs[agent, tag]
        ds, dd = _deltas(run, f32)
        print(
            f"  {tag:{width}} {mean(run['success']):8.3f} {mean(run['final_distance']):8.2f} {ds:+8.3f} {dd:+8.2f}"
            f" {run['train_seconds']:8.0f}"
        )


def _report_controls(agent: str, controls: list[str], runs: dict, width: int) -> tuple[list[float], list[float]]:
    """Prints each float32 control's |Δ mean success| and |Δ mean final distance| and their mean and max; returns the
    two lists (the chance spread), in the order of ``controls``."""
    f32 = runs[agent, "float32"]
    spread_s = [abs(_deltas(runs[agent, t], f32)[0]) for t in controls]
    spread_d = [abs(_deltas(runs[agent, t], f32)[1]) for t in controls]
    perturb = runs[agent, controls[0]]["perturb"]
    print(f"  chance spread: float32 controls, initial parameters × (1 + {perturb:g}·N(0, 1)), vs float32")
    for tag, ds, dd in zip(controls, spread_s, spread_d, strict=True):
        print(
            f"    {tag:{width}} (generator seed {_control_seed(runs[agent, tag]):>5}): |Δ mean success| {ds:.3f}, "
            f"|Δ mean final distance| {dd:.2f}"
        )
    print(
        f"    {len(controls)} controls: |Δ mean success| mean {mean(spread_s):.3f}, max {max(spread_s):.3f}; "
        f"|Δ mean final distance| mean {mean(spread_d):.2f}, max {max(spread_d):.2f}"
    )
    return spread_s, spread_d


def _report_run_mean_sd(agent: str, controls: list[str], runs: dict) -> float:
    """Prints the sd of float32's seed mean of final distance over the unperturbed run and its controls (every float32
    run is one draw of that mean) and returns it."""
    seeds = len(runs[agent, "float32"]["final_distance"])
    dists = [mean(runs[agent, t]["final_distance"]) for t in ["float32", *controls]]
    sd_d = (sum((d - mean(dists)) ** 2 for d in dists) / (len(dists) - 1)) ** 0.5
    print(
        f"    float32 {seeds}-seed means over {len(dists)} runs: final distance {mean(dists):.2f} ± {sd_d:.2f} "
        f"(sd); a difference of two runs by chance has sd {sd_d * 2**0.5:.2f}"
    )
    return sd_d


def _report_per_seed_sd(agent: str, controls: list[str], runs: dict) -> float:
    """Prints every control's per-seed final distance less float32's and returns the sd of a seed mean's chance
    difference they give."""
    f32 = runs[agent, "float32"]
    seeds = len(f32["final_distance"])
    # Per seed: each member trains on its own seed, so every seed of a control is one draw of a member's chance
    # difference; their RMS over all controls, ÷ √seeds, is the sd of a seed mean's chance difference.
    per_seed = [
        c - f for t in controls for c, f in zip(runs[agent, t]["final_distance"], f32["final_distance"], strict=True)
    ]
    sd_seed = (sum(d * d for d in per_seed) / len(per_seed)) ** 0.5 / seeds**0.5
    print(
        f"    per seed, control − float32 final distance: {' '.join(f'{d:+.2f}' for d in per_seed)}; RMS "
        f"{sd_seed * seeds**0.5:.2f} over {len(per_seed)} member draws → a {seeds}-seed mean's chance difference has "
        f"sd ≈ {sd_seed:.2f}"
    )
    return sd_seed


def _report_placement(
    agent: str,
    tag: str,
    runs: dict,
    width: int,
    spread: tuple[list[float], list[float]],
    sds: tuple[float, float],
) -> None:
    """Where the run ``tag`` falls in the chance ``spread`` (the controls' |Δ| of success and of final distance) and in
    ``sds`` (the sd of the run means, the per-seed sd); its per-seed differences from float32; for a perturbed run,
    its distance from the unperturbed run of its variant."""
    f32, run = runs[agent, "float32"], runs[agent, tag]
    (spread_s, spread_d), (sd_d, sd_seed) = spread, sds
    ds, dd = _deltas(run, f32)
    units = [f"{abs(dd) / (sd_d * 2**0.5):.1f} sd of the run means" if sd_d > 0 else ""]
    units.append(f"{abs(dd) / sd_seed:.1f} per-seed sd" if sd_seed > 0 else "")
    print(
        f"    {tag:{width}}: |Δ mean success| {abs(ds):.3f} ({_rank(abs(ds), spread_s)}), |Δ mean final distance| "
        f"{abs(dd):.2f} ({', '.join([_rank(abs(dd), spread_d), *(u for u in units if u)])})"
    )
    diffs = [b - f for b, f in zip(run["final_distance"], f32["final_distance"], strict=True)]
    print(f"    {'':{width}}  per seed − float32 final distance: {' '.join(f'{d:+.2f}' for d in diffs)}")
    base = tag.split("-perturbed")[0]
    if base != tag and (agent, base) in runs:  # a perturbed bfloat16 run: chance within that variant
        other = runs[agent, base]
        print(
            f"    {'':{width}}  vs {base}: |Δ mean success| "
            f"{abs(mean(run['success']) - mean(other['success'])):.3f}, |Δ mean final distance| "
            f"{abs(mean(run['final_distance']) - mean(other['final_distance'])):.2f} (chance "
            "within the variant)"
        )
