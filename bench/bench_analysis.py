"""Time from a stored landscape to the full report: ``analyze`` (the 11 tables) + ``write_report`` (files, figures).

Run as ``.venv/bin/python bench/bench_analysis.py``. It first builds (untimed) a synthetic 64-configuration ×
4-phase × 5-seed landscape in a temporary SQLite file with per-seed diagnostics stored on every trial
(:func:`gcrl_hpo.analysis.synthetic.build_synthetic_landscape`) and, by default, a raw-array artifact per trial in a
temporary artifact folder (so the raw-array tables 4, 8, 9 are timed too; ``--no-raw`` leaves them out). Then it runs
the analysis as ``gcrl-hpo report`` does, with the paper's settings (2000 R² bootstraps, 500-tree forests, 1000
subsamples), prints every step's time and names the slowest. Goal: the whole report ≤ 60 s on a 2-core CPU.
``--suite N`` analyses N landscapes of different agents on one dataset together instead (subsampling then has pairs).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from gcrl_hpo.analysis.report import write_report
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import open_storage

GOAL_SECONDS = 60.0
AGENTS = ("gciql", "gcivl", "qrl", "crl")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", type=int, default=1, help="landscapes analysed together (1–4)")
    parser.add_argument("--no-raw", action="store_true", help="no raw-array artifacts (tables 4, 8, 9 missing)")
    parser.add_argument("--configs", type=int, default=64)
    parser.add_argument("--phases", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-analysis-") as folder:
        root = Path(folder)
        url = f"sqlite:///{root / 'gcrl_hpo.db'}"
        store = None if args.no_raw else open_artifact_store(str(root / "artifacts"))
        names = []
        start = time.perf_counter()
        for agent in AGENTS[: max(1, min(args.suite, len(AGENTS)))]:
            name = f"bench-{agent}"
            build_synthetic_landscape(
                url,
                name,
                agent=agent,
                n_configs=args.configs,
                n_phases=args.phases,
                n_seeds=args.seeds,
                artifact_store=store,
            )
            names.append(name)
        size = f"{len(names)} × ({args.configs} configs × {args.phases} phases × {args.seeds} seeds)"
        print(f"built {size} in {time.perf_counter() - start:.1f} s (not timed), raw arrays: {store is not None}")

        total = time.perf_counter()
        analysis = analyze(open_storage(url), names, AnalysisOptions(), artifact_store=store)
        analysis_seconds = time.perf_counter() - total
        report = write_report(analysis, root / "report")
        total_seconds = time.perf_counter() - total

        steps = {**analysis.timings, **report.timings}
        width = max(len(step) for step in steps)
        for step, seconds in steps.items():
            print(f"  {step:<{width}}  {seconds:7.2f} s")
        slowest = max(steps, key=steps.get)
        print(f"analysis {analysis_seconds:.1f} s, report files and figures {total_seconds - analysis_seconds:.1f} s")
        print(f"slowest step: {slowest} ({steps[slowest]:.2f} s, {100 * steps[slowest] / total_seconds:.0f} %)")
        empty = [t.key for t in analysis.tables.values() if t.empty]
        print(f"tables with no rows: {', '.join(empty) if empty else 'none'}; {len(report.files)} files written")
        verdict = "meets" if total_seconds <= GOAL_SECONDS else "MISSES"
        print(f"total {total_seconds:.1f} s: {verdict} the goal of ≤ {GOAL_SECONDS:.0f} s")


if __name__ == "__main__":
    main()
