"""The inverted sign-flip interval, the equivalence test, their coverage, and the four readings of
a question."""

import math

import numpy as np
import pytest

from tapd_jax.analysis import power, sign_flip
from tapd_jax.analysis.comparison import primary_interval, read
from tapd_jax.analysis.questions import QUESTIONS


def test_the_interval_is_the_kth_subset_means_by_hand():
    # [0, 1, 2, 6]: the 15 subset means sorted are 0, .5, 1, 1, 1, 1.5, 2, 2.25, 7/3, 8/3, 3, 3,
    # 3.5, 4, 6; at 75% k = floor(16 * 0.125) = 2: the second smallest and the second largest
    iv = sign_flip.interval([0.0, 1.0, 2.0, 6.0], confidence=0.75)
    assert (iv.point, iv.low, iv.high, iv.n) == (2.25, 0.5, 4.0, 4)
    # [1, 2, 3] at 75%: k = 1, the smallest and the largest subset mean (min and max)
    iv = sign_flip.interval([1.0, 2.0, 3.0, math.nan], confidence=0.75)
    assert (iv.low, iv.high, iv.n) == (1.0, 3.0, 3)
    # 3 pairs at 95%: 8 patterns, none rare enough to reject anything
    assert sign_flip.interval([1.0, 2.0, 3.0]).low == -math.inf
    assert math.isnan(sign_flip.interval([]).point)
    with pytest.raises(ValueError, match="confidence"):
        sign_flip.interval([1.0, 2.0], confidence=95)


def _p_above(d: np.ndarray, mu0: float) -> float:
    """One-sided sign-flip p of H1: mean > mu0, over every sign pattern of d - mu0 directly."""
    centred = d - mu0
    flipped = (sign_flip.patterns(d.size) * centred).sum(axis=1)
    return float(np.mean(flipped >= centred.sum() - 1e-12))


def test_the_interval_is_where_the_one_sided_tests_stop_rejecting():
    d = np.random.default_rng(3).normal(0.2, 1.0, 9)
    iv = sign_flip.interval(d)
    eps = 1e-9
    assert _p_above(d, iv.low - eps) <= 0.025 < _p_above(d, iv.low + eps)
    assert _p_above(-d, -iv.high - eps) <= 0.025 < _p_above(-d, -iv.high + eps)


def test_the_equivalence_p_counts_subset_means_beyond_the_margins_by_hand():
    # [0, 1, 2, 6], m = 5: no subset mean <= -5 (p = 1/16), one >= 5 ({6}: p = 2/16)
    assert sign_flip.equivalence_p([0.0, 1.0, 2.0, 6.0], 5.0) == 2 / 16
    # ten differences inside +-0.1: both one-sided tests at their smallest p, 1/1024
    assert sign_flip.equivalence_p(np.linspace(-0.05, 0.05, 10), 0.1) == 1 / 1024
    with pytest.raises(ValueError, match="positive"):
        sign_flip.equivalence_p([1.0], 0.0)


def test_the_primary_interval_covers_at_ten_pairs():
    # exact under symmetry: 1 - 2 * 25 / 1024 = 0.951; 2,000 sets give an SD of 0.005, so
    # [0.935, 0.97] holds it; the percentile bootstrap covers about 0.90 here and fails
    for shape in ("normal", "Student t, 3 df (heavy tails)"):
        covered = power.coverage(primary_interval, power.SHAPES[shape], 10, simulations=2000)
        assert 0.935 <= covered <= 0.97, shape


def _answer(differences):
    return read(QUESTIONS[0], "progress-compress", "finetune", list(differences))


def test_each_of_the_four_readings_from_pairs_built_by_hand():
    jitter = np.linspace(-0.02, 0.02, 10)
    assert _answer(0.4 + jitter).kind == "higher"  # all ten positive: p = 2/1024
    assert _answer(-0.4 + jitter).verdict == (
        "lower: progress-compress below finetune (p = 0.00195)"
    )
    equivalent = _answer(jitter)  # every difference inside +-0.1
    assert equivalent.kind == "equivalent"
    assert equivalent.verdict == "equivalent within ±0.1 (two one-sided tests: p = 0.000977)"
    wide = _answer([-0.4, 0.5, -0.3, 0.45, 0.2, -0.25, 0.1, -0.1, 0.35, -0.3])
    assert wide.kind == "inconclusive" and wide.verdict.startswith("inconclusive (p = ")
    # a difference the test resolves is higher even when it is also inside the margin
    assert _answer(0.05 + jitter / 10).kind == "higher"
    assert _answer([]).kind == "not asked"
