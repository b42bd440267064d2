"""The results tables' statistics, against values worked by hand and known properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.experiments.stats import bootstrap_mean, mcnemar, wilcoxon, wilson


def test_wilson_against_worked_values() -> None:
    # 95 of 100: the textbook interval is 0.888-0.978.
    ci = wilson(95, 100)
    assert ci.value == 0.95
    assert ci.low == pytest.approx(0.8883, abs=1e-4) and ci.high == pytest.approx(0.9785, abs=1e-4)
    # All successes: the interval stays inside [0, 1] and does not collapse onto 1.
    ci = wilson(20, 20)
    assert ci.high == 1.0 and ci.low == pytest.approx(0.8389, abs=1e-4)
    assert math.isnan(wilson(0, 0).value)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_contains_the_rate_and_stays_in_range(kn) -> None:
    k, n = kn
    ci = wilson(k, n)
    assert 0.0 <= ci.low <= ci.value <= ci.high <= 1.0


def test_the_bootstrap_interval_brackets_the_mean_and_narrows_with_n() -> None:
    rng = np.random.default_rng(1)
    small = rng.normal(2.0, 0.5, 20)
    large = rng.normal(2.0, 0.5, 400)
    a = bootstrap_mean(small.tolist(), np.random.default_rng(2))
    b = bootstrap_mean(large.tolist(), np.random.default_rng(2))
    assert a.low < a.value < a.high and b.low < b.value < b.high
    assert (b.high - b.low) < (a.high - a.low)
    # About the normal theory's width, 2 x 1.96 sd / sqrt(n), for a sample this large.
    width = 2 * 1.96 * float(large.std(ddof=1)) / math.sqrt(large.size)
    assert b.high - b.low == pytest.approx(width, rel=0.15)
    # The same trials and seed give the same interval.
    assert bootstrap_mean(small.tolist(), np.random.default_rng(2)) == a
    assert bootstrap_mean([3.0, 3.0], np.random.default_rng(0)).as_list() == [3.0, 3.0, 3.0]


def test_mcnemar_counts_only_the_discordant_pairs() -> None:
    # 10 pairs where only ours succeeded, none the other way: p = 2 * 0.5^10.
    ours = [True] * 30 + [False] * 2
    theirs = [True] * 20 + [False] * 10 + [False] * 2
    assert mcnemar(ours, theirs) == pytest.approx(2 * 0.5**10)
    assert mcnemar([True, False], [True, False]) == 1.0
    with pytest.raises(ValueError, match="same trials"):
        mcnemar([True], [True, False])


def test_wilcoxon_sees_a_consistent_paired_difference() -> None:
    rng = np.random.default_rng(3)
    theirs = rng.uniform(4, 8, 60)
    ours = theirs - rng.uniform(0.5, 1.5, 60)  # always fewer repetitions
    assert wilcoxon(ours.tolist(), theirs.tolist()) < 1e-6
    noise = theirs + rng.normal(0, 0.5, 60)
    assert wilcoxon(noise.tolist(), theirs.tolist()) > 0.01
    assert wilcoxon([1.0, 2.0], [1.0, 2.0]) == 1.0
    # A pair with a missing value is left out, not counted as a difference.
    assert wilcoxon([1.0, math.nan, 3.0], [2.0, 1.0, 4.0]) == wilcoxon([1.0, 3.0], [2.0, 4.0])


def test_the_summary_pairs_each_method_with_the_papers_on_the_same_trials() -> None:
    from server.experiments.report import intervals_table, summarise
    from server.experiments.trial import TrialResult

    def trial(seed: int, method: str, reps: int, success: bool = True) -> TrialResult:
        return TrialResult(
            index=seed, seed=seed, delta_range=(0.0, 5.0), delta_deg=2.0, method=method,
            disturbance=None, outcome="succeeded" if success else "lost_target", reason="",
            success=success, error_mm=reps / 4, error_xyz_mm=None, repetitions=reps, wall_s=0.1,
        )  # fmt: skip

    paper = [trial(s, "paper", 6 + s % 3, success=s % 5 != 0) for s in range(30)]
    # Ours ran one trial fewer (seed 29 missing): pairs are matched by seed, not position.
    ours = [trial(s, "lsq", 3 + s % 2) for s in range(29)]
    summary = summarise(list(reversed(paper)) + ours)
    row = next(r for r in summary["rows"] if r["method"] == "lsq")
    vs = row["vs_baseline"]
    assert vs["pairs"] == 29
    assert vs["p_repetitions"] < 1e-4 and vs["p_error"] < 1e-4
    assert vs["p_success"] == pytest.approx(2 * 0.5**6)  # 6 trials only ours held
    assert row["success_ci95"][0] > 0.85 and row["outcomes"] == {"succeeded": 29}
    paper_row = next(r for r in summary["rows"] if r["method"] == "paper")
    assert paper_row["vs_baseline"] is None and paper_row["outcomes"]["lost_target"] == 6
    text = intervals_table(summary)
    assert "lost_target 6" in text and "lsq" in text
