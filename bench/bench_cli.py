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


def commands(root: Path, url: str, missing: str) -> dict[str, list[str]]:
    cli = str(Path(sys.executable).with_name("gcrl-hpo"))
    return {
        "python -c pass": [sys.executable, "-c", "pass"],
        "--help": [cli, "--help"],
        "status (missing storage)": [cli, "status", "--storage", missing],
        "status quickstart": [cli, "status", "quickstart", "--storage", url],
        "list": [cli, "list", "--storage", url],
        "export quickstart": [cli, "export", "quickstart", "--storage", url, "--out", str(root / "results.csv")],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command (the median is printed)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as folder:
        root = Path(folder)
        url = f"sqlite:///{root / 'gcrl_hpo.db'}"
        subprocess.run([sys.executable, "-c", BUILD, url], check=True)
        runs = commands(root, url, f"sqlite:///{root / 'missing' / 'gcrl_hpo.db'}")
        walls: dict[str, list[float]] = {name: [] for name in runs}
        peaks: dict[str, list[float]] = {name: [] for name in runs}
        codes: dict[str, set[int]] = {name: set() for name in runs}
        for _ in range(args.repeats):
            for name, command in runs.items():
                wall, peak, code = measure(command, root)
                walls[name].append(wall)
                peaks[name].append(peak)
                codes[name].add(code)
    base_wall = statistics.median(walls["python -c pass"])
    base_peak = statistics.median(peaks["python -c pass"])
    print(f"{'command':<26} {'wall s':>7} {'+bare s':>8} {'peak MiB':>9} {'+bare MiB':>10}  exit  goal")
    for name in runs:
        wall, peak = statistics.median(walls[name]), statistics.median(peaks[name])
        goal = GOALS.get(name)
        verdict = "" if goal is None else f"≤ +{goal:.1f} s: {'met' if wall - base_wall <= goal else 'NOT met'}"
        exits = ",".join(str(code) for code in sorted(codes[name]))
        print(
            f"{name:<26} {wall:>7.2f} {wall - base_wall:>+8.2f} {peak:>9.0f} {peak - base_peak:>+10.0f}  {exits:>4}  "
            f"{verdict}"
        )
    print(f"median of {args.repeats} runs each, in turns; machine: {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
