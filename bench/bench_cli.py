"""How fast do the read-only commands answer? Wall time and peak memory of ``gcrl-hpo`` beside a bare interpreter.

Run as ``.venv/bin/python bench/bench_cli.py``. It builds (untimed) a stored quickstart-shaped landscape in a temporary
SQLite storage (16 configurations × 2 phases × 2 seeds of GCIVL on pointmaze-medium-navigate-v0, with per-seed
diagnostics: :func:`gcrl_hpo.analysis.synthetic.build_synthetic_landscape`), then runs each command ``--repeats``
times as a fresh process, in turns, and prints the median wall time, the peak resident memory of that process
(``wait4``'s ``ru_maxrss``; this script's own ~10 MiB is its floor), and both as differences from ``python -c pass``
measured in the same run:

* ``gcrl-hpo --help``;
* ``gcrl-hpo status`` on a missing storage (a SQLite URL whose file does not exist);
* ``gcrl-hpo status quickstart`` and ``gcrl-hpo list`` on the stored quickstart;
* ``gcrl-hpo export quickstart --out results.csv``.

Goals: ``status`` within 1.0 s of the bare interpreter on a missing storage, within 1.5 s on the quickstart.

``--baseline DIR`` also runs every command with another checkout's CLI (``DIR/.venv/bin/gcrl-hpo``, e.g. a clone at an
older commit, set up with ``make install``), in turns with this one, and prints both and their ratio: the machine's
speed drifts, so a before/after comparison comes from one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Built in its own process: Linux keeps a process's peak memory across exec, so a parent that had imported the library
# would lend every measured child its own peak.
BUILD = """
import sys
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
build_synthetic_landscape(
    sys.argv[1], "quickstart", dataset="pointmaze-medium-navigate-v0", n_configs=16, n_phases=2, n_seeds=2
)
"""
GOALS = {"status (missing storage)": 1.0, "status quickstart": 1.5}


def measure(command: list[str], cwd: Path) -> tuple[float, float, int]:
    """(wall seconds, peak resident MiB, exit code) of one run of ``command`` as its own process."""
    env = {**os.environ, "COLUMNS": "120"}
    start = time.perf_counter()
    process = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_maxrss / 1024, process.returncode


def commands(root: Path, url: str, missing: str, cli: str) -> dict[str, list[str]]:
    return {
        "--help": [cli, "--help"],
        "status (missing storage)": [cli, "status", "--storage", missing],
        "status quickstart": [cli, "status", "quickstart", "--storage", url],
        "list": [cli, "list", "--storage", url],
        "export quickstart": [cli, "export", "quickstart", "--storage", url, "--out", str(root / "results.csv")],
    }


def _parse_args() -> tuple[argparse.Namespace, dict[str, str]]:
    """The options, and the CLIs to measure (``{"this": …, "baseline": …}``; an error when ``--baseline`` has none)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command (the median is printed)")
    parser.add_argument("--baseline", type=Path, help="another checkout whose .venv/bin/gcrl-hpo to measure beside")
    args = parser.parse_args()
    clis = {"this": str(Path(sys.executable).with_name("gcrl-hpo"))}
    if args.baseline is not None:
        baseline = args.baseline / ".venv" / "bin" / "gcrl-hpo"
        if not baseline.exists():
            parser.error(f"--baseline {args.baseline}: no {baseline} (run `make install` there first)")
        clis["baseline"] = str(baseline)
    return args, clis


def _runs(root: Path, url: str, missing: str, clis: dict[str, str]) -> dict[tuple[str, str], list[str]]:
    """The bare interpreter, then each command with every CLI in turn, keyed by (CLI, command name)."""
    runs = {("bare", "python -c pass"): [sys.executable, "-c", "pass"]}
    listed = {who: commands(root, url, missing, cli) for who, cli in clis.items()}
    for name in listed["this"]:  # each command with every CLI in turn
        runs.update({(who, name): listed[who][name] for who in clis})
    return runs


def _measure_all(clis: dict[str, str], repeats: int) -> tuple[dict, dict, dict]:
    """(wall seconds, peak MiB, exit codes) of every run, ``repeats`` times in turns, on a freshly built quickstart."""
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as folder:
        root = Path(folder)
        url = f"sqlite:///{root / 'gcrl_hpo.db'}"
        subprocess.run([sys.executable, "-c", BUILD, url], check=True)
        missing = f"sqlite:///{root / 'missing' / 'gcrl_hpo.db'}"
        runs = _runs(root, url, missing, clis)
        walls: dict[tuple[str, str], list[float]] = {key: [] for key in runs}
        peaks: dict[tuple[str, str], list[float]] = {key: [] for key in runs}
        codes: dict[tuple[str, str], set[int]] = {key: set() for key in runs}
        for _ in range(repeats):
            for key, command in runs.items():
                wall, peak, code = measure(command, root)
                walls[key].append(wall)
                peaks[key].append(peak)
                codes[key].add(code)
    return walls, peaks, codes


def _print_table(clis: dict[str, str], walls: dict, peaks: dict, codes: dict) -> None:
    """Each command's median excess over the bare interpreter (and the baseline's, with their ratio), exit codes and
    goal."""
    wall = {key: statistics.median(values) for key, values in walls.items()}
    peak = {key: statistics.median(values) for key, values in peaks.items()}
    base_wall, base_peak = wall[("bare", "python -c pass")], peak[("bare", "python -c pass")]
    print(f"python -c pass: {base_wall:.2f} s, {base_peak:.0f} MiB; below, each command's excess over it")
    header = f"{'command':<26} {'+s':>6} {'+MiB':>6}  exit  goal"
    if "baseline" in clis:
        header = f"{'command':<26} {'+s':>6} {'+MiB':>6} {'base +s':>8} {'base +MiB':>9} {'s ratio':>7}  exit  goal"
    print(header)
    for name in commands(Path("."), "", "", "").keys():
        this = ("this", name)
        extra_s, extra_mib = wall[this] - base_wall, peak[this] - base_peak
        goal = GOALS.get(name)
        verdict = "" if goal is None else f"≤ +{goal:.1f} s: {'met' if extra_s <= goal else 'NOT met'}"
        exits = ",".join(str(code) for code in sorted(codes[this]))
        line = f"{name:<26} {extra_s:>+6.2f} {extra_mib:>+6.0f}"
        if "baseline" in clis:
            base = ("baseline", name)
            base_s, base_mib = wall[base] - base_wall, peak[base] - base_peak
            line += f" {base_s:>+8.2f} {base_mib:>+9.0f} {wall[this] / wall[base]:>7.2f}"
        print(f"{line}  {exits:>4}  {verdict}")


def main() -> None:
    args, clis = _parse_args()
    walls, peaks, codes = _measure_all(clis, args.repeats)
    _print_table(clis, walls, peaks, codes)
    print(f"median of {args.repeats} runs each, in turns; machine: {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
