"""The exact paired sign-flip test of a mean difference, and what inverting it gives: an interval
that covers at any number of pairs, and an equivalence test against a margin (docs/metrics.md,
"The questions").

Under the null that the paired differences d_1..d_n are symmetric about mu0, every one of the 2^n
sign patterns of (d - mu0) is equally likely. Flipping the signs of a subset T moves the sum by
-2 * sum_T (d - mu0), so the flipped mean reaches the observed one exactly when the mean of d over
T is at most mu0. The one-sided p-values are therefore counts of subset means (Hartigan 1969):

    p_above(mu0) = (1 + #{T nonempty: mean_T(d) <= mu0}) / 2^n     (H1: mu > mu0)
    p_below(mu0) = (1 + #{T nonempty: mean_T(d) >= mu0}) / 2^n     (H1: mu < mu0)

and the values of mu0 neither test rejects at alpha / 2 lie between the k-th smallest and the k-th
largest of the 2^n - 1 subset means, k = floor(2^n alpha / 2): an equal-tailed interval whose
coverage is 1 - 2k / 2^n >= 1 - alpha (95.1% at n = 10) for any symmetric distribution. Beyond
EXACT_PAIRS pairs, RESAMPLES random subsets stand in for all of them (Hartigan's random subgroups:
the same formulas with 2^n replaced by their number plus one).

Equivalence within +-m (two one-sided tests): max(p_above(-m), p_below(m)) < alpha, which is the
(1 - 2 alpha) interval lying inside (-m, m)."""

from __future__ import annotations

import math

import numpy as np

from tapd_jax.analysis.stats import Interval

EXACT_PAIRS = 16  # up to 2^16 sign patterns are enumerated
RESAMPLES = 2**16
SEED = 0
NAN = float("nan")


def _finite(differences) -> np.ndarray:
    d = np.asarray(differences, float).ravel()
    return d[np.isfinite(d)]


def _subsets(n: int) -> np.ndarray:
    """[2^n, n] of 0/1: row i holds the bits of i (row 0 the empty subset)."""
    return (np.arange(2**n)[:, None] >> np.arange(n)) & 1


def patterns(n: int) -> np.ndarray:
    """[2^n, n] of +-1: every sign pattern of n pairs (the first one all +1)."""
    return 1 - 2 * _subsets(n)


def _subset_means(d: np.ndarray, resamples: int, seed: int) -> tuple[np.ndarray, int]:
    """The means of d over its nonempty subsets, sorted, and the number of sign patterns they stand
    for (2^n when enumerated; the number of random subsets plus one otherwise)."""
    n = d.size
    if n <= EXACT_PAIRS:
        members = _subsets(n)[1:]  # every nonempty subset
    else:
        members = np.random.default_rng(seed).integers(0, 2, size=(resamples, n))
        members = members[members.any(axis=1)]
    return np.sort(members @ d / members.sum(axis=1)), members.shape[0] + 1


def p_value(differences, resamples: int = 10_000, seed: int = SEED) -> float:
    """Two-sided p-value that the mean difference is 0: the share of the 2^n sign patterns of the
    finite differences whose |mean| is at least the observed one; exact up to 2^16 patterns, else
    `resamples` random ones. Nan for no pair."""
    d = _finite(differences)
    if d.size == 0:
        return NAN
    if d.size <= EXACT_PAIRS:
        signs = patterns(d.size)
    else:
        signs = np.random.default_rng(seed).choice([-1, 1], size=(resamples, d.size))
    observed = abs(d.mean())
    return float(np.mean(np.abs((signs * d).mean(axis=1)) >= observed - 1e-12 * (1 + observed)))


def interval(
    differences, confidence: float = 0.95, resamples: int = RESAMPLES, seed: int = SEED
) -> Interval:
    """The mean of the finite differences with the equal-tailed interval of every mu0 that neither
    one-sided sign-flip test rejects at (1 - confidence) / 2. Too few pairs for that level (2^n
    (1 - confidence) / 2 < 1): the interval is (-inf, inf), since no value can be rejected; nan
    for no pair."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    d = _finite(differences)
    level = f"{confidence:.0%} equal-tailed"
    exact = "exact" if d.size <= EXACT_PAIRS else f"{resamples:,} random subsets"
    method = f"inverted sign-flip test ({exact}), {level} interval"
    if d.size == 0:
        return Interval(NAN, NAN, NAN, 0, method)
    means, total = _subset_means(d, resamples, seed)
    k = math.floor(total * (1 - confidence) / 2 + 1e-9)
    if k == 0:
        return Interval(float(d.mean()), -math.inf, math.inf, d.size, method)
    return Interval(float(d.mean()), float(means[k - 1]), float(means[-k]), d.size, method)


def equivalence_p(
    differences, margin: float, resamples: int = RESAMPLES, seed: int = SEED
) -> float:
    """Two one-sided sign-flip tests of H0: mean <= -margin and H0: mean >= margin: the larger of
    their p-values (equivalence within +-margin is claimed where it is below alpha). Nan for no
    pair."""
    if not margin > 0:
        raise ValueError(f"an equivalence margin must be positive, got {margin}")
    d = _finite(differences)
    if d.size == 0:
        return NAN
    means, total = _subset_means(d, resamples, seed)
    above_low = (1 + np.count_nonzero(means <= -margin)) / total
    below_high = (1 + np.count_nonzero(means >= margin)) / total
    return float(max(above_low, below_high))
