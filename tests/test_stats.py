"""tapd_jax.analysis.stats: hand-computed values, the bootstrap's properties (stratification,
reproducibility, coverage) and the cases with too few values."""

import math

import numpy as np
import pytest

from tapd_jax.analysis import sign_flip, stats

NAN = float("nan")


# hand-computed values


def test_iqm_cuts_floor_of_a_quarter_from_each_end():
    # N = 8: cut 2 each end of 1 2 3 4 5 6 7 100 -> mean(3, 4, 5, 6)
    assert stats.iqm([1, 2, 3, 4, 100, 5, 6, 7]) == 4.5
    # N = 10: floor(2.5) = 2 cut -> mean(1, 2, 3, 4, 10, 20); cutting 3 would give 4.75
    v = [0, 0, 1, 2, 3, 4, 10, 20, 30, 100]
    assert stats.iqm(v) == pytest.approx(40 / 6)
    # [runs, tasks]: all values pooled, whatever the column
    assert stats.iqm(np.array(v[::-1]).reshape(5, 2)) == pytest.approx(40 / 6)
    assert stats.iqm([[1.0, NAN], [NAN, 3.0]]) == 2.0


def test_mean_is_the_mean_over_tasks_of_each_tasks_mean_with_nans_dropped():
    scores = [[1, 10], [3, NAN], [5, 20]]
    assert stats.mean(scores) == pytest.approx((3 + 15) / 2)  # pooled would be 7.8
    assert stats.aggregate(scores).point == pytest.approx(9.0)
    assert stats.aggregate(scores).n == 3
    assert stats.mean([[1, NAN], [3, NAN]]) == 2.0  # a column with no value is left out
    assert math.isnan(stats.mean([[NAN, NAN]]))


def test_probability_of_improvement_by_hand_with_a_tie():
    # S(3,2) + S(3,1) + S(1,2) + S(1,1) = 1 + 1 + 0 + 0.5
    assert stats.probability_of_improvement([3, 1], [2, 1]).point == 0.625
    x = [[3, 0], [1, 0]]
    y = [[2, 1], [1, 1]]
    assert stats.probability_of_improvement(x, y).point == pytest.approx((0.625 + 0.0) / 2)
    # runs need not be paired: 3 runs against 2, and a NaN dropped from its task only
    x = [[3, 2], [1, NAN], [2, 2]]
    y = [[2, 1], [NAN, 3]]
    # task 0: x {3,1,2} vs y {2}: (1 + 0 + 0.5) / 3; task 1: x {2,2} vs y {1,3}: (1+0+1+0) / 4
    poi = stats.probability_of_improvement(x, y)
    assert poi.point == pytest.approx((0.5 + 0.5) / 2)
    assert poi.n == 2 and math.isnan(poi.low)  # y has one value in task 0


def test_paired_difference_point_and_pairs():
    d = stats.paired_difference([1, 2, 3, NAN], [0, 0, 1, 5])
    assert d.point == pytest.approx(5 / 3)
    assert d.n == 3
    assert "paired bootstrap" in d.method


def test_ratio_of_means_is_not_the_mean_of_ratios():
    r = stats.ratio_of_means([2, 4, NAN], [1, 4, 7])
    assert r.point == pytest.approx(3 / 2.5)  # the mean of ratios would be 1.5
    assert r.n == 2
    zero = stats.ratio_of_means([1, 2], [0, 0])
    assert math.isnan(zero.point) and math.isnan(zero.low) and math.isnan(zero.high)


def test_ratio_of_means_drops_resamples_with_a_zero_denominator():
    # 10 seeds, one denominator non-zero: 0.9^10 = 35% of resamples have mean 0, dropped
    num = np.arange(1.0, 11.0)
    den = np.zeros(10)
    den[3] = 1.0
    r = stats.ratio_of_means(num, den)
    assert np.isfinite(r.low) and np.isfinite(r.high) and r.low <= r.high
    # 3 seeds, two non-zero: (1/3)^3 of resamples dropped; all ratios finite
    r = stats.ratio_of_means([1, 2, 3], [0, 1, 1])
    assert np.isfinite(r.low) and r.point == 3.0


def test_performance_profile_by_hand():
    scores = [[0, 5], [1, 6], [2, NAN]]  # values 0 1 2 5 6
    taus = [-1, 0, 1.5, 5, 10]
    frac, low, high = stats.performance_profile(scores, taus)
    np.testing.assert_allclose(frac, [1.0, 0.8, 0.6, 0.2, 0.0])  # strictly greater than tau
    assert low.shape == high.shape == (5,)
    assert (low <= frac).all() and (frac <= high).all()
    assert low[0] == high[0] == 1.0 and low[-1] == high[-1] == 0.0
    # task 1's (5 6) are both above 1.5 in every resample, so at least 2 of the 5 values are
    assert low[2] >= 0.4 and high[2] <= 1.0
    # the same runs in two tasks, resampled independently per task: a band about 1 / sqrt(2) as
    # wide as one task's
    v = np.random.default_rng(8).normal(size=(20, 1))
    _, lo1, hi1 = stats.performance_profile(v, [0.0])
    _, lo2, hi2 = stats.performance_profile(np.tile(v, 2), [0.0])
    assert 0.55 < (hi2[0] - lo2[0]) / (hi1[0] - lo1[0]) < 0.85


# properties


def test_the_interval_is_the_bootstraps_2_5_and_97_5_percentiles():
    # 20 zeros and 20 ones: a resample's mean is Binomial(40, 1/2) / 40, whose 2.5% quantile is
    # 14 (P(X <= 13) = 0.019, P(X <= 14) = 0.040) and 97.5% quantile 26; the 5% one would be 15
    # and the 0.5% one 12, far beyond what 10,000 resamples blur
    v = np.array([0.0, 1.0] * 20)
    for a in (stats.paired_difference(v, np.zeros(40)), stats.aggregate(v)):
        assert (a.low, a.high) == (14 / 40, 26 / 40), a
    _, low, high = stats.performance_profile(v, [0.5])  # the fraction above 0.5: the same
    assert (low[0], high[0]) == (14 / 40, 26 / 40)
    two = stats.aggregate(np.stack([v, v + 10], axis=1))  # 2 tasks: mean of two such means
    assert 0.35 + 5 < two.low < 0.5 + 5 < two.high < 0.65 + 5


def test_a_constant_gives_a_zero_width_interval_at_the_constant():
    c = np.full((10, 2), 2.5)
    for statistic in ("mean", "iqm"):
        a = stats.aggregate(c, statistic)
        assert a.point == a.low == a.high == 2.5 and a.half() == 0.0
    d = stats.paired_difference(np.full(8, 3.0), np.full(8, 1.0))
    assert d.point == d.low == d.high == 2.0
    r = stats.ratio_of_means(np.full(8, 3.0), np.full(8, 1.5))
    assert r.point == r.low == r.high == 2.0
    p = stats.probability_of_improvement(np.full((5, 2), 1.0), np.full((4, 2), 0.0))
    assert p.point == p.low == p.high == 1.0


def test_the_interval_contains_the_point():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(10, 2)), rng.normal(0.5, 1, size=(8, 2))
    got = [
        stats.aggregate(x),
        stats.aggregate(x, "iqm"),
        stats.paired_difference(x[:, 0], x[:, 1]),
        stats.ratio_of_means(x[:, 0] + 5, x[:, 1] + 5),
        stats.probability_of_improvement(x, y),
    ]
    for a in got:
        assert a.low < a.point < a.high, a
        assert not a.excludes(a.point) and a.excludes(a.high + 1) and a.excludes(a.low - 1)
        assert a.half() == pytest.approx((a.high - a.low) / 2)


def test_intervals_are_reproducible_with_the_seed_and_differ_with_another():
    x = np.random.default_rng(2).normal(size=(10, 2))
    calls = [
        lambda **k: stats.aggregate(x, **k),
        lambda **k: stats.aggregate(x, "iqm", **k),
        lambda **k: stats.paired_difference(x[:, 0], x[:, 1], **k),
        lambda **k: stats.ratio_of_means(x[:, 0] + 5, x[:, 1] + 5, **k),
        lambda **k: stats.probability_of_improvement(x, x[::-1] + 0.2, **k),
    ]
    for call in calls:
        assert call() == call(seed=stats.SEED)
        other = call(seed=1)
        assert (other.low, other.high) != (call().low, call().high)
    taus = np.linspace(-1, 1, 9)
    band = np.concatenate(stats.performance_profile(x, taus)[1:])
    np.testing.assert_array_equal(band, np.concatenate(stats.performance_profile(x, taus)[1:]))
    # a band of fractions k / 20 sits on a plateau at 10,000 resamples: at 100, seeds move it
    bands = [np.concatenate(stats.performance_profile(x, taus, 100, s)[1:]) for s in (0, 1, 2)]
    assert any(not np.array_equal(bands[0], b) for b in bands[1:])


def test_stratification_keeps_each_tasks_values_in_its_own_column():
    # task 1 constant at 100, task 0 in [0, 2]: every resample's mean is in [50, 51]
    scores = np.stack([np.arange(10) % 3, np.full(10, 100.0)], axis=1)
    a = stats.aggregate(scores)
    assert 50 <= a.low < a.high <= 51
    # iqm over 10 values in [0, 1] and 10 in [1000, 1001]: always the top 5 of the first and
    # the bottom 5 of the second when each resample keeps 10 runs per task
    rng = np.random.default_rng(3)
    scales = np.stack([rng.random(10), 1000 + rng.random(10)], axis=1)
    q = stats.aggregate(scales, "iqm")
    assert 500 <= q.low < q.high <= 501
    # a NaN leaves its task with fewer runs, still resampled from that task only
    scales[:4, 1] = NAN
    q = stats.aggregate(scales, "iqm")  # 16 values: cut 4 each end
    assert 0 < q.low < q.high < 1001


def test_tasks_are_resampled_independently():
    # the rows' means are all 0.5: resampling whole rows would give a zero-width interval
    scores = np.array([[0.0, 1.0], [1.0, 0.0]] * 5)
    a = stats.aggregate(scores)
    assert a.point == 0.5 and a.low < 0.45 and a.high > 0.55


def test_probability_of_improvement_symmetry():
    rng = np.random.default_rng(4)
    x = rng.integers(0, 4, size=(6, 3)).astype(float)  # ties
    assert stats.probability_of_improvement(x, x).point == 0.5
    y = rng.integers(0, 4, size=(5, 3)).astype(float)
    xy, yx = stats.probability_of_improvement(x, y), stats.probability_of_improvement(y, x)
    assert xy.point + yx.point == pytest.approx(1.0)
    assert xy.n == 5 and "independent" in xy.method
    # identical distributions, different samples: near 0.5 and the interval covers it
    a, b = rng.normal(size=(20, 2)), rng.normal(size=(20, 2))
    p = stats.probability_of_improvement(a, b)
    assert abs(p.point - 0.5) < 0.15 and not p.excludes(0.5)


def test_probability_of_improvement_interval_is_a_stratified_independent_bootstrap():
    # x beats y in task 0 always and loses in task 1 always: every resample gives exactly 0.5
    x = [[10, 0], [11, 1], [12, 2]]
    y = [[0, 10], [1, 11]]
    p = stats.probability_of_improvement(x, y)
    assert p.point == p.low == p.high == 0.5
    # the same data in two tasks: drawn independently per task, the average of the two tasks'
    # probabilities varies about 1 / sqrt(2) as much as one task's does
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(10, 1)), rng.normal(size=(8, 1))
    one = stats.probability_of_improvement(a, b)
    two = stats.probability_of_improvement(np.tile(a, 2), np.tile(b, 2))
    assert two.point == one.point and 0.6 < two.half() / one.half() < 0.8


# too few values


def test_fewer_than_two_values_gives_a_nan_interval_and_the_point():
    a = stats.aggregate([[1, 2], [3, NAN]])  # task 1 has one value
    assert a.point == 2.0 and a.n == 2
    assert math.isnan(a.low) and math.isnan(a.high) and math.isnan(a.half())
    assert not a.excludes(1e9)
    one = stats.aggregate([[5, 6]], "iqm")
    assert one.point == 5.5 and one.n == 1 and math.isnan(one.low)
    assert stats.aggregate([[NAN, NAN], [1, 2], [3, NAN]]).n == 2
    d = stats.paired_difference([1, NAN, 4], [0, 1, NAN])
    assert d.point == 1.0 and d.n == 1 and math.isnan(d.high)
    r = stats.ratio_of_means([3], [2])
    assert r.point == 1.5 and r.n == 1 and math.isnan(r.low)
    p = stats.probability_of_improvement([[3], [1]], [[2]])
    assert p.point == 0.5 and p.n == 1 and math.isnan(p.low)
    frac, low, high = stats.performance_profile([[1.0, 2.0]], [1.5])
    assert frac[0] == 0.5 and math.isnan(low[0]) and math.isnan(high[0])
    empty = stats.aggregate([[NAN], [NAN]])
    assert math.isnan(empty.point) and empty.n == 0


def test_bad_arguments():
    with pytest.raises(ValueError):
        stats.aggregate([[1, 2]], "median")
    with pytest.raises(ValueError):
        stats.paired_difference([1, 2], [1, 2, 3])
    with pytest.raises(ValueError):
        stats.probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3)))


def test_method_names_the_interval():
    a = stats.aggregate(np.arange(6.0).reshape(3, 2))
    assert a.method == "stratified bootstrap, 95% percentile interval, 10,000 resamples"
    assert "1,000 resamples" in stats.aggregate([1, 2, 3], resamples=1000).method


# coverage


def test_the_percentile_interval_of_the_mean_covers_about_95_percent():
    # n = 10 normal samples: the percentile interval is about mean +- 1.96 * sd * sqrt(0.9 / n),
    # which covers with P(|t_9| < 1.86), about 0.90; 300 datasets give a standard error near
    # 0.017, so 0.85 to 0.98 holds it (an 80% interval would not)
    rng = np.random.default_rng(5)
    covered = [
        not stats.aggregate(rng.normal(3.0, 2.0, 10), resamples=1000, seed=i).excludes(3.0)
        for i in range(300)
    ]
    assert 0.85 <= np.mean(covered) <= 0.98


def test_sign_flip_p_counts_the_sign_patterns_by_hand():
    # [1, 2, 3]: of the 8 sign patterns only +++ and --- reach |mean| 2
    assert sign_flip.p_value([1.0, 2.0, 3.0]) == 0.25
    # [1, -1, 2]: |mean| 2/3; patterns (+-+ , -+-) give 2/3, (+++, ---) 4/3, (++-, --+) 0,
    # (-++, +--) 2/3: 6 of 8
    assert sign_flip.p_value([1.0, -1.0, 2.0]) == 0.75
    assert sign_flip.p_value([0.5] * 10) == 2 / 2**10
    assert sign_flip.p_value([float("nan"), 1.0]) == 1.0  # one pair: both patterns reach it
    assert math.isnan(sign_flip.p_value([]))
    # beyond 16 pairs, random patterns: close to the normal approximation's p of a clear effect
    assert sign_flip.p_value(np.r_[np.ones(15), -np.ones(5)]) == pytest.approx(0.04, abs=0.02)
