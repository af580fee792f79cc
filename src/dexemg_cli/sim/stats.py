"""Trial statistics for the benchmark tables: an interval on every success rate, and whether
two rows differ.

Interval: the Wilson score interval at 95 %. Why Wilson: with 20 trials per cell and rates
near 0 or 1 (the oracle's 20/20) the normal-approximation interval collapses to zero width or
leaves [0, 1]; Wilson's stays inside and keeps close to its nominal coverage.

Difference: Fisher's exact test, two-sided, at the 5 % level, on the two rows' successes and
trials. Why not overlap of the intervals: two 95 % intervals can overlap while the rates differ
at the 5 % level (overlap is a much stricter test, about 0.5 %); why not the pooled z-test: its
normal approximation is poor at these counts. A pair is reported as differing when p < 0.05.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Z95 = 1.959963984540054  # two-sided 95 % normal quantile
ALPHA = 0.05


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """(low, high) of the Wilson score interval of successes/trials; (0, 1) for no trials."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def fisher_p(successes_a: int, trials_a: int, successes_b: int, trials_b: int) -> float:
    """Two-sided p-value of Fisher's exact test on the 2×2 table of the two rows."""
    from scipy.stats import fisher_exact

    table = [[successes_a, trials_a - successes_a], [successes_b, trials_b - successes_b]]
    return float(fisher_exact(table, alternative="two-sided").pvalue)


def sign_test_p(only_a: int, only_b: int) -> float:
    """Two-sided exact sign test (McNemar's exact test) on paired trials: `only_a` succeeded
    under row a alone, `only_b` under row b alone (ties carry no information)."""
    from scipy.stats import binomtest

    n = only_a + only_b
    return 1.0 if n == 0 else float(binomtest(min(only_a, only_b), n, 0.5).pvalue)


@dataclass(frozen=True)
class Comparison:
    """Row `a` against row `b` on one cell (condition, category): their SRs and the test."""

    a: str
    b: str
    condition: str
    category: str
    successes_a: int
    trials_a: int
    successes_b: int
    trials_b: int
    p_value: float

    @property
    def differs(self) -> bool:
        return self.p_value < ALPHA

    def as_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "condition": self.condition,
                "category": self.category, "sr_a": f"{self.successes_a}/{self.trials_a}",
                "sr_b": f"{self.successes_b}/{self.trials_b}",
                "p_value": self.p_value, "differs": self.differs}


def compare(a: str, b: str, condition: str, category: str, successes_a: int, trials_a: int,
            successes_b: int, trials_b: int) -> Comparison:
    """Fisher's exact test of row `a` against row `b` on one cell."""
    return Comparison(a, b, condition, category, successes_a, trials_a, successes_b, trials_b,
                      fisher_p(successes_a, trials_a, successes_b, trials_b))


def reference_pairs(rows: list[str]) -> list[tuple[str, str]]:
    """Which rows a table compares: every row against the oracle, and every EMG row against
    the glove (its ceiling)."""
    pairs: list[tuple[str, str]] = []
    for ref in ("oracle", "glove"):
        if ref not in rows:
            continue
        for row in rows:
            if row == ref or row == "oracle" or (ref == "glove" and not row.startswith("emg")):
                continue
            pairs.append((row, ref))
    return pairs


def interval_text(successes: int, trials: int) -> str:
    """'45% [26–66]': SR with its 95 % Wilson interval, in percent."""
    lo, hi = wilson_interval(successes, trials)
    rate = successes / trials if trials else 0.0
    return f"{rate:.0%} [{lo * 100:.0f}–{hi * 100:.0f}]"
