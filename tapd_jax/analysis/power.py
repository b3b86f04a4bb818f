"""The design of a pre-registered comparison: the power of the paired sign-flip test the reports
decide by, Holm's step-down correction over the primary questions, the smallest difference a
number of seeds can detect, and how often an interval of n paired differences covers their true
mean (docs/metrics.md, "Power" and "Coverage").

Power is simulated for the test itself (exact sign-flip p over 2^n patterns) on normal paired
differences of the pilot's standard deviation; the test is scale-free, so everything is computed
in units of that SD (d = difference / SD). A Student-t approximation sits beside it as a check."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import numpy as np
from scipy.stats import chi2, t  # scipy comes with jax

from tapd_jax.analysis import sign_flip, stats

SIMULATIONS = 4000
SEED = 0


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (nan stays nan and does not count): sort the m finite
    p ascending, p'_(i) = max_{j <= i} min(1, (m - j + 1) p_(j))."""
    p = np.asarray(pvalues, float)
    out = np.full(p.shape, math.nan)
    idx = [i for i in np.argsort(p, kind="stable") if math.isfinite(p[i])]
    m, running = len(idx), 0.0
    for rank, i in enumerate(idx):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def sign_flip_power(
    d: float, n: int, alpha: float, simulations: int = SIMULATIONS, seed: int = SEED
) -> float:
    """P(two-sided exact sign-flip p < alpha) for n paired differences ~ N(d, 1)."""
    if n > 16:
        raise ValueError(f"exact sign-flip power is enumerated up to 16 pairs, got {n}")
    z = np.random.default_rng(seed).standard_normal((simulations, n)) + d
    means = np.abs(z @ sign_flip.patterns(n).T) / n  # [sims, 2^n]
    observed = np.abs(z.mean(axis=1))[:, None]
    p = np.mean(means >= observed - 1e-12 * (1 + observed), axis=1)
    return float(np.mean(p < alpha))


def detectable(n: int, alpha: float, power: float = 0.8, tol: float = 0.01) -> float:
    """The smallest d (difference / SD of the paired differences) the sign-flip test at level
    alpha detects with the given power from n pairs; inf where no difference can (2 / 2^n >=
    alpha: no sign pattern is rare enough)."""
    if 2.0 / 2**n >= alpha:
        return math.inf
    low, high = 0.0, 1.0
    while sign_flip_power(high, n, alpha) < power:
        low, high = high, high * 2
    while high - low > tol:  # the same draws at every d: power rises with d
        mid = (low + high) / 2
        low, high = (mid, high) if sign_flip_power(mid, n, alpha) < power else (low, mid)
    return high


def t_detectable(n: int, alpha: float, power: float = 0.8) -> float:
    """The paired t-test's (normal-theory) detectable d: t_{1-alpha/2, n-1} + t_{power, n-1},
    over sqrt(n)."""
    return float((t.ppf(1 - alpha / 2, n - 1) + t.ppf(power, n - 1)) / math.sqrt(n))


def seeds_needed(d: float, alpha: float, power: float = 0.8, most: int = 16) -> int | None:
    """The fewest pairs at which the sign-flip test detects d with the power; None beyond
    `most`."""
    for n in range(2, most + 1):
        if 2.0 / 2**n < alpha and sign_flip_power(d, n, alpha) >= power:
            return n
    return None


def paired_sd(x, y) -> stats.Interval:
    """The sample SD of the paired differences x - y over the seeds where both are finite, with
    its normal-theory 95% interval s * sqrt((n - 1) / chi2_{0.975 or 0.025, n - 1}), so a design
    can state how loosely a pilot of a few seeds pins it (at n = 3 the upper end is 6.3 s)."""
    a, b = np.asarray(x, float), np.asarray(y, float)
    d = (a - b)[np.isfinite(a) & np.isfinite(b)]
    point = float(d.std(ddof=1)) if d.size > 1 else math.nan
    method = "normal-theory (chi-square) 95% interval"
    if d.size < 2:
        return stats.Interval(point, math.nan, math.nan, d.size, method)
    k = d.size - 1
    low = point * math.sqrt(k / chi2.ppf(0.975, k))
    high = point * math.sqrt(k / chi2.ppf(0.025, k))
    return stats.Interval(point, float(low), float(high), d.size, method)


def design(comp, pairs: int, alpha: float = 0.05, power: float = 0.8) -> list[dict]:
    """Per asked question of a pilot's Comparison: the pilot's paired differences (n, mean, SD_d
    with its interval) and what `pairs` seeds per arm detect at 80% power under Holm's correction
    over the m asked questions of its family (level alpha / m): the difference in SD_d units and in
    the metric's units, and the seeds the pilot's own mean difference would need."""
    # comp.answers(): an Answer, or (question, why not asked)
    asked = [a for a in comp.answers() if not isinstance(a, tuple) and a.difference.n > 0]
    family = Counter(a.question.family for a in asked)
    rows = []
    for a in asked:
        level = alpha / family[a.question.family]
        d_min = detectable(pairs, level, power)
        diffs = np.array(list(comp.differences(a.question, a.method, a.baseline).values()))
        sd = paired_sd(diffs, np.zeros(diffs.size))
        effect = abs(diffs.mean()) / sd.point if sd.point > 0 else math.nan
        rows.append(
            dict(
                answer=a,
                sd=sd,
                level=level,
                d_min=d_min,
                detectable=d_min * sd.point,
                detectable_high=d_min * sd.high,
                needed=seeds_needed(effect, level, power) if math.isfinite(effect) else None,
            )
        )
    return rows


# shapes of paired differences with true mean 0, each drawn as draw(rng, n)
SHAPES: dict[str, Callable[[np.random.Generator, int], np.ndarray]] = {
    "normal": lambda rng, n: rng.standard_normal(n),
    "Student t, 3 df (heavy tails)": lambda rng, n: rng.standard_t(3, n),
    "lognormal, sigma 1, centred (skewed)": lambda rng, n: (
        rng.lognormal(0.0, 1.0, n) - math.exp(0.5)
    ),
}


def empirical_shape(differences) -> Callable[[np.random.Generator, int], np.ndarray]:
    """Paired differences resampled with replacement from observed ones, centred on their mean
    (true mean 0): the shape a comparison's own data give."""
    d = np.asarray(differences, float)
    d = d[np.isfinite(d)]
    centred = d - d.mean()
    return lambda rng, n: rng.choice(centred, n)


def coverage(
    interval: Callable[[np.ndarray], stats.Interval],
    draw: Callable[[np.random.Generator, int], np.ndarray],
    n: int,
    simulations: int = SIMULATIONS,
    seed: int = SEED,
) -> float:
    """The share of `simulations` sets of n differences from draw (true mean 0) whose
    interval(differences) contains 0."""
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(simulations):
        iv = interval(draw(rng, n))
        hits += bool(iv.low <= 0.0 <= iv.high)
    return hits / simulations
