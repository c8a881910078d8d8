"""The statistics of ``bench/bench_precision.py --report`` (the seed-aware view of the learning check)."""

from __future__ import annotations

import itertools
import json
import re

import pytest


@pytest.fixture(scope="module")
def bench(load_bench):
    return load_bench("bench_precision")


def test_permutation_p_counts_the_relabellings_as_extreme_as_the_observed_split(bench):
    # Pooled [0, 0, 1, 1] into two pairs: 6 relabellings, of which {0, 0 | 1, 1} and {1, 1 | 0, 0} reach |Δ| = 1.
    assert bench.permutation_p([0.0, 0.0], [1.0, 1.0]) == pytest.approx(2 / 6)
    # Identical groups: every relabelling is at least as extreme as Δ = 0.
    assert bench.permutation_p([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]) == 1.0
    # Four against four, fully separated: only the 2 of C(8, 4) = 70 labellings that separate them reach it.
    assert bench.permutation_p([0.0, 0.1, 0.2, 0.3], [5.0, 5.1, 5.2, 5.3]) == pytest.approx(2 / 70)


def test_within_split_spread_takes_every_unordered_pair_of_disjoint_groups_once(bench):
    # 8 seeds, four 0s and four 1s: a group with j ones leaves 4 − j to the other, |Δ| = |2j − 4| / 4. Unordered
    # splits: j ∈ {0, 4}: 1 (|Δ| 1); j ∈ {1, 3}: 16 (|Δ| 0.5); j = 2: 18 (|Δ| 0) — 35 = C(8, 4) / 2 in all.
    spread = sorted(bench.within_split_spread([0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]))
    assert spread == [0.0] * 18 + [0.5] * 16 + [1.0]
    # Distinct values: the same as brute force over every ordered pair of disjoint groups, halved.
    values = [0.3, 1.7, 2.2, 0.9, 4.1, 3.3, 0.0, 2.8]
    brute = sorted(
        abs(sum(values[i] for i in a) / 4 - sum(values[i] for i in b) / 4)
        for a in itertools.combinations(range(8), 4)
        for b in [tuple(i for i in range(8) if i not in a)]
        if a < b
    )
    assert sorted(bench.within_split_spread(values)) == pytest.approx(brute)


def test_report_applies_the_four_seed_check_per_block_and_reads_emulated_runs(bench, tmp_path, capsys):
    def run(tag: str, success: list[float], distance: list[float], critic: str | None = "bfloat16") -> None:
        seeds = len(success)
        diagnostics = {name: [0.5] * seeds for name in (*bench.TABLE2, *bench.TABLE3)}
        record = {
            "agent": "gciql", "precision": tag, "steps": 10, "train_seconds": 1.0, "diverged_at": [-1] * seeds,
            "success": success, "final_distance": distance, "diagnostics": diagnostics, "perturb": 0.0,
        }  # fmt: skip
        if critic:
            record["gciql_critic"] = critic
        (tmp_path / f"gciql-{tag}.json").write_text(json.dumps(record))

    run("float32", [0.1] * 8, [15.0, 15.0, 15.0, 15.0, 16.0, 16.0, 16.0, 16.0], critic="float32")
    # A real bfloat16 run of the float32 critic shipped before 2026-12-18 (no gciql_critic recorded): listed, not
    # the one checked, though real runs are otherwise preferred to emulated ones.
    run("bfloat16", [0.5] * 8, [30.0] * 8, critic=None)
    # seeds 0–3: Δ distance +1.5 (fails the 1.0); seeds 4–7: +0.25 (passes); all 8: +0.875
    run("bfloat16-emulated", [0.1] * 8, [16.5, 16.5, 16.5, 16.5, 16.25, 16.25, 16.25, 16.25])
    bench.report(tmp_path)
    out = capsys.readouterr().out
    assert "the issue's checks, float32 vs bfloat16-emulated" in out and "float32 vs bfloat16:" not in out
    assert re.search(r"^bfloat16 +mean +0\.500 +30\.000", out, re.MULTILINE)
    assert "PASS  |Δ mean final distance| 0.88 ≤ 1.0" in out
    # se: sample variances 2/7 (float32: ±0.5 around 15.5) and 0.125/7 (±0.125 around 16.375), √((v₁ + v₂)/8) =
    # 0.195; the per-seed correlation is −1 (float32's high seeds are bfloat16's low ones).
    assert "seeds 0–3 +1.500 (FAIL); seeds 4–7 +0.250 (pass); all 8: Δ +0.875 ± 0.195 (se)" in out
    assert "per-seed correlation with float32 -1.00" in out
    # float32's own 35 splits: a group with j of the four 16s gives |Δ| = |2j − 4| / 4, at most exactly 1.0 (j = 0, 4)
    assert "|Δ mean final_distance| median 0.000, max 1.000; > 1 in 0% of splits" in out
