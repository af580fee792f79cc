"""Trial statistics of the benchmark tables: Wilson intervals and Fisher's exact test."""

from __future__ import annotations

from math import comb

import pytest

from dexemg_cli.sim.bench import BenchConfig, BenchResult, TrialResult
from dexemg_cli.sim.bench_report import markdown
from dexemg_cli.sim.stats import (
    fisher_p,
    interval_text,
    reference_pairs,
    sign_test_p,
    wilson_interval,
)


def test_wilson_interval_known_values() -> None:
    # textbook values (Newcombe 1998, method 3): 8/20 → 0.2188–0.6134; 20/20 → 0.8389–1
    assert wilson_interval(8, 20) == pytest.approx((0.2188, 0.6134), abs=1e-4)
    lo, hi = wilson_interval(20, 20)
    assert lo == pytest.approx(0.8389, abs=1e-4) and hi == 1.0
    assert wilson_interval(0, 20)[0] == 0.0
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert interval_text(8, 20) == "40% [22–61]"


def test_fisher_exact_test() -> None:
    # 20/20 against 8/20: the perfect-decoder gap is significant, 1/1 against 0/1 not
    # by hand: equal row sums make the table symmetric, p = 2·P(a = 20) (hypergeometric)
    assert fisher_p(20, 20, 8, 20) == pytest.approx(2 * comb(28, 20) / comb(40, 20), rel=1e-9)
    assert fisher_p(8, 20, 20, 20) == pytest.approx(fisher_p(20, 20, 8, 20))
    assert fisher_p(1, 1, 0, 1) == pytest.approx(1.0)
    assert fisher_p(5, 10, 5, 10) == pytest.approx(1.0)


def test_rows_are_compared_with_their_references() -> None:
    pairs = reference_pairs(["oracle", "emg", "glove", "emg-open", "emg-closed"])
    assert ("glove", "oracle") in pairs and ("emg-closed", "glove") in pairs
    assert ("emg", "glove") in pairs and ("oracle", "glove") not in pairs
    assert ("glove", "glove") not in pairs


def _trial(controller: str, k: int, success: bool) -> TrialResult:
    return TrialResult(controller, "trained", "tiny", "cube_20mm", k, success, False, success,
                       "success" if success else "miss", 0.0, 0.05, 6.0, 1.0)


def test_the_table_marks_rows_that_differ() -> None:
    config = BenchConfig(trials=20, conditions=("trained",), categories=("tiny",))
    result = BenchResult(config, [_trial("oracle", k, True) for k in range(20)]
                         + [_trial("glove", k, k < 8) for k in range(20)]
                         + [_trial("emg-closed", k, k < 6) for k in range(20)])
    glove = next(c for c in result.comparisons()
                 if (c.a, c.b, c.category) == ("glove", "oracle", "overall"))
    assert glove.differs and glove.p_value < 1e-4
    emg = next(c for c in result.comparisons()
               if (c.a, c.b, c.category) == ("emg-closed", "glove", "overall"))
    assert not emg.differs  # 6/20 against 8/20: the intervals say nothing either way
    text = markdown(result)
    assert "40% [22–61]†" in text and "30% [15–52]†" in text and "‡" not in text.split("\n")[2]
    payload = result.to_json()
    assert payload["table"]["glove"]["trained"]["tiny"]["sr_ci95"] == pytest.approx(
        [0.2188, 0.6134], abs=1e-4)
    assert "Fisher" in payload["statistics"]


def test_sign_test_is_the_exact_binomial_on_the_discordant_pairs() -> None:
    for only_a, only_b in [(8, 16), (19, 11), (0, 5), (1, 7)]:
        n, k = only_a + only_b, min(only_a, only_b)
        exact = min(1.0, 2 * sum(comb(n, i) for i in range(k + 1)) / 2**n)
        assert abs(sign_test_p(only_a, only_b) - exact) < 1e-12
    assert sign_test_p(0, 0) == 1.0 and sign_test_p(3, 3) == 1.0
