"""A comparison's statistics as rliable reports them (Agarwal et al., "Deep RL at the edge of the
statistical precipice"): the mean and the interquartile mean over runs and tasks with stratified
bootstrap intervals, paired differences and ratios over seeds, the probability of improvement
and the run-score performance profile. Plain numpy, pure functions.

Scores are arrays [runs, tasks] (or [n], one task). A NaN entry is a value not available: it is
dropped from its task's column, so the columns (strata) may have different sizes; a column with
no finite value is left out. An interval that cannot be computed (fewer than 2 values in a
stratum) is nan, its point still computed where there is a value."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

RESAMPLES = 10_000
SEED = 0
_PCT = (2.5, 97.5)
NAN = float("nan")


@dataclasses.dataclass(frozen=True)
class Interval:
    """A statistic with its 95% interval, the number of runs (or pairs) it is over and how the
    interval was made."""

    point: float
    low: float
    high: float
    n: int
    method: str

    def half(self) -> float:
        """(high - low) / 2, nan when the interval is."""
        return (self.high - self.low) / 2

    def excludes(self, value: float) -> bool:
        """value lies outside [low, high]; False when the interval is nan."""
        if math.isnan(self.low) or math.isnan(self.high):
            return False
        return bool(value < self.low or value > self.high)


def _method(kind: str, resamples: int) -> str:
    return f"{kind}, 95% percentile interval, {resamples:,} resamples"


def _matrix(scores) -> np.ndarray:
    a = np.asarray(scores, float)
    a = a[:, None] if a.ndim == 1 else a
    if a.ndim != 2:
        raise ValueError(f"scores must be [runs, tasks] or [n], got shape {a.shape}")
    return a


def _columns(scores) -> tuple[list[np.ndarray], int]:
    """The finite values of each non-empty task column, and the runs with a finite value."""
    a = _matrix(scores)
    ok = np.isfinite(a)
    cols = [a[ok[:, t], t] for t in range(a.shape[1]) if ok[:, t].any()]
    return cols, int(ok.any(axis=1).sum())


def _pairs(x, y) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"paired values need the same length, got {x.size} and {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok]


def _trim_mean(v: np.ndarray) -> np.ndarray:
    """scipy.stats.trim_mean(v, 0.25) along the last axis: sort, cut floor(N / 4) each end."""
    n = v.shape[-1]
    k = int(0.25 * n)
    return np.sort(v, axis=-1)[..., k : n - k].mean(axis=-1)


def _percentile(stats: np.ndarray) -> tuple[float, float]:
    low, high = np.percentile(stats, _PCT, axis=0)
    return float(low), float(high)


def _resample(cols: list[np.ndarray], resamples: int, rng) -> list[np.ndarray]:
    """Each column's runs drawn with replacement, independently per column: [resamples, n_t]."""
    return [c[rng.integers(0, c.size, size=(resamples, c.size))] for c in cols]


def _counts(n: int, resamples: int, rng) -> np.ndarray:
    """How often each of n values is drawn in each resample of n with replacement: [R, n]."""
    idx = rng.integers(0, n, size=(resamples, n)) + n * np.arange(resamples)[:, None]
    return np.bincount(idx.ravel(), minlength=resamples * n).reshape(resamples, n)


def mean(scores) -> float:
    """The mean over tasks of each task's mean over its runs (NaNs dropped per task)."""
    cols, _ = _columns(scores)
    return float(np.mean([c.mean() for c in cols])) if cols else NAN


def iqm(scores) -> float:
    """The interquartile mean of all (run, task) values pooled: sort the N values, cut
    floor(N / 4) from each end, mean of the rest (scipy.stats.trim_mean(flat, 0.25))."""
    cols, _ = _columns(scores)
    return float(_trim_mean(np.concatenate(cols))) if cols else NAN


def aggregate(
    scores, statistic: str = "mean", resamples: int = RESAMPLES, seed: int = SEED
) -> Interval:
    """mean() or iqm() of scores [runs, tasks] with a stratified bootstrap 95% percentile
    interval: each resample draws every task's runs with replacement, that task's own."""
    funcs = {"mean": mean, "iqm": iqm}
    if statistic not in funcs:
        raise ValueError(f"statistic must be 'mean' or 'iqm', got {statistic!r}")
    cols, n = _columns(scores)
    point = funcs[statistic](scores)
    method = _method("stratified bootstrap", resamples)
    if not cols or min(c.size for c in cols) < 2:
        return Interval(point, NAN, NAN, n, method)
    draws = _resample(cols, resamples, np.random.default_rng(seed))
    if statistic == "mean":
        stats = np.mean([d.mean(axis=1) for d in draws], axis=0)
    else:
        stats = _trim_mean(np.concatenate(draws, axis=1))
    return Interval(point, *_percentile(stats), n, method)


def paired_difference(x, y, resamples: int = RESAMPLES, seed: int = SEED) -> Interval:
    """mean(x - y) over the seeds where both are finite, with a percentile bootstrap over the
    pairs."""
    x, y = _pairs(x, y)
    d = x - y
    point = float(d.mean()) if d.size else NAN
    method = _method("paired bootstrap over seeds", resamples)
    if d.size < 2:
        return Interval(point, NAN, NAN, d.size, method)
    rng = np.random.default_rng(seed)
    stats = d[rng.integers(0, d.size, size=(resamples, d.size))].mean(axis=1)
    return Interval(point, *_percentile(stats), d.size, method)


def ratio_of_means(
    numerator, denominator, resamples: int = RESAMPLES, seed: int = SEED
) -> Interval:
    """mean(numerator) / mean(denominator) over the seeds where both are finite, with a
    percentile bootstrap over the pairs; resamples whose denominator mean is 0 are dropped (a
    nan interval when more than half are)."""
    num, den = _pairs(numerator, denominator)
    n = num.size
    point = float(num.mean() / den.mean()) if n and den.mean() != 0 else NAN
    method = _method("paired bootstrap over seeds", resamples)
    if n < 2:
        return Interval(point, NAN, NAN, n, method)
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    top, bottom = num[idx].mean(axis=1), den[idx].mean(axis=1)
    keep = bottom != 0
    if keep.sum() * 2 < resamples:
        return Interval(point, NAN, NAN, n, method)
    return Interval(point, *_percentile(top[keep] / bottom[keep]), n, method)


def _wins(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """S(x_i, y_j): 1 where x_i > y_j, 0.5 where equal, 0 else; [n, m]."""
    return (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])


def probability_of_improvement(x, y, resamples: int = RESAMPLES, seed: int = SEED) -> Interval:
    """P(X > Y): the mean over tasks of (1 / nm) sum_ij S(x_i, y_j), S = 1 if x_i > y_j, 1/2 if
    equal, 0 else (Mann-Whitney U / nm); interval by resampling x's and y's runs independently
    per task. n is the smaller of the two methods' run counts."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y need the same tasks, got shapes {x.shape} and {y.shape}")
    both = np.isfinite(x).any(axis=0) & np.isfinite(y).any(axis=0)
    xs, ys = _columns(x[:, both])[0], _columns(y[:, both])[0]
    wins = [_wins(a, b) for a, b in zip(xs, ys, strict=True)]
    point = float(np.mean([w.mean() for w in wins])) if wins else NAN
    method = _method("stratified independent bootstrap", resamples)
    n = min(_columns(x)[1], _columns(y)[1])
    if not wins or min(min(a.size, b.size) for a, b in zip(xs, ys, strict=True)) < 2:
        return Interval(point, NAN, NAN, n, method)
    rng = np.random.default_rng(seed)
    per_task = []
    for w in wins:
        cx, cy = _counts(w.shape[0], resamples, rng), _counts(w.shape[1], resamples, rng)
        per_task.append(((cx @ w) * cy).sum(axis=1) / w.size)
    return Interval(point, *_percentile(np.mean(per_task, axis=0)), n, method)


def performance_profile(
    scores, taus, resamples: int = RESAMPLES, seed: int = SEED
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each tau, the fraction of all (run, task) values > tau (rliable's run-score
    distribution), with its stratified bootstrap 95% band: (fraction, low, high), each
    [len(taus)]."""
    taus = np.asarray(taus, float).ravel()
    cols, _ = _columns(scores)
    nan = np.full(taus.size, NAN)
    if not cols:
        return nan, nan.copy(), nan.copy()
    above = [(c[:, None] > taus[None, :]).astype(float) for c in cols]  # [n_t, taus]
    total = sum(c.size for c in cols)
    point = sum(a.sum(axis=0) for a in above) / total
    if min(c.size for c in cols) < 2:
        return point, nan, nan.copy()
    rng = np.random.default_rng(seed)
    stats = sum(_counts(a.shape[0], resamples, rng) @ a for a in above) / total  # [R, taus]
    low, high = np.percentile(stats, _PCT, axis=0)
    return point, low, high


# t_{0.975, n-1} for n = 2..30 (a 95% interval of the mean); beyond, the normal 1.96
# fmt: off
_T975 = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045,
]
# fmt: on


def ci95(xs) -> tuple[float, float]:
    """(mean, half-width of the 95% Student t interval) of the finite values; half-width nan for
    fewer than 2 (the figures' bands, the scale study's table)."""
    a = np.array([x for x in xs if x is not None and math.isfinite(x)], float)
    if a.size == 0:
        return NAN, NAN
    if a.size == 1:
        return float(a[0]), NAN
    t = _T975[a.size - 2] if a.size - 2 < len(_T975) else 1.96
    return float(a.mean()), float(t * a.std(ddof=1) / math.sqrt(a.size))
