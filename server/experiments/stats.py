"""The statistics every results table carries: intervals and paired tests.

- success: the Wilson score 95 % interval (good at rates near 0 or 100 %, where the normal
  approximation gives intervals past the ends);
- mean error and mean repetitions: percentile bootstrap 95 % intervals (scipy);
- a method against a baseline on the same trials: McNemar's exact test for success (the
  discordant pairs alone carry information) and the Wilcoxon signed-rank test for error and
  repetitions (paired, no normality assumed).

Pure functions; the random generator for the bootstrap is the caller's, so a table is a
function of its trials and its seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile."""


@dataclass(frozen=True)
class Interval:
    value: float
    """The point estimate (a rate in 0..1, or a mean)."""
    low: float
    """Lower end of the 95 % interval."""
    high: float
    """Upper end of the 95 % interval."""

    def as_list(self) -> list[float]:
        return [self.value, self.low, self.high]


def _finite(v: float | None) -> bool:
    return v is not None and math.isfinite(v)


def wilson(successes: int, n: int, z: float = Z95) -> Interval:
    """The success rate with its Wilson score interval; NaN for no trials."""
    if n <= 0:
        return Interval(math.nan, math.nan, math.nan)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # The interval always holds p; at 0 and n, rounding must not move its end past it.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(p, low, high)


def bootstrap_mean(
    values: Sequence[float], rng: np.random.Generator, resamples: int = 2000
) -> Interval:
    """The mean with a percentile bootstrap 95 % interval (NaN values left out)."""
    data = np.asarray([v for v in values if _finite(v)], float)
    if data.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    mean = float(data.mean())
    if data.size == 1 or float(np.ptp(data)) == 0.0:
        return Interval(mean, mean, mean)
    res = stats.bootstrap(
        (data,), np.mean, n_resamples=resamples, confidence_level=0.95,
        method="percentile", random_state=rng,
    )  # fmt: skip
    ci = res.confidence_interval
    return Interval(mean, float(ci.low), float(ci.high))


def mcnemar(ours: Sequence[bool], theirs: Sequence[bool]) -> float:
    """Two-sided exact McNemar p-value for paired successes (1.0 when no pair differs)."""
    if len(ours) != len(theirs):
        raise ValueError("paired tests need the same trials for both methods")
    b = sum(1 for a, c in zip(ours, theirs, strict=True) if a and not c)
    c = sum(1 for a, d in zip(ours, theirs, strict=True) if d and not a)
    if b + c == 0:
        return 1.0
    return float(stats.binomtest(b, b + c, 0.5).pvalue)


def wilcoxon(ours: Sequence[float], theirs: Sequence[float]) -> float:
    """Two-sided Wilcoxon signed-rank p-value on paired values (pairs with a missing value
    left out; 1.0 when every pair is equal or none is left)."""
    if len(ours) != len(theirs):
        raise ValueError("paired tests need the same trials for both methods")
    diffs = [a - b for a, b in zip(ours, theirs, strict=True) if _finite(a) and _finite(b)]
    if not diffs or all(d == 0 for d in diffs):
        return 1.0
    return float(stats.wilcoxon(diffs, zero_method="wilcox").pvalue)
