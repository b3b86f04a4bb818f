"""The comparison's numbers, per run: first-visit scores, the keeper network's evaluations,
retention, forgetting, the first-visit AUC and forward transfer; and over runs, the mean with its
95% interval. A number that cannot be computed is nan."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from tapd_jax.analysis.runs import Run, phase_starts, to_float
from tapd_jax.experiment.methods import method_of

CURVE_BINS = 20

# t_{0.975, n-1} for n = 2..30 seeds (a 95% interval of the mean); beyond, the normal 1.96
# fmt: off
_T975 = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045,
]
# fmt: on


def ci95(xs) -> tuple[float, float]:
    """(mean, half-width of the 95% t interval) of the finite values; half-width nan for fewer
    than 2."""
    a = np.array([x for x in xs if x is not None and math.isfinite(x)], float)
    if a.size == 0:
        return float("nan"), float("nan")
    if a.size == 1:
        return float(a[0]), float("nan")
    t = _T975[a.size - 2] if a.size - 2 < len(_T975) else 1.96
    return float(a.mean()), float(t * a.std(ddof=1) / math.sqrt(a.size))


def learner_network(run: Run) -> str:
    """The results.csv network that learned the task just visited (its method declares it)."""
    return method_of(run.cfg).learner


def keeper_network(run: Run) -> str:
    """The results.csv network that keeps every task (its method declares it: the KB, or
    Progressive Nets' columns as `active` rows; "" for none)."""
    return method_of(run.cfg).keeper


def first_visit_scores(run: Run) -> dict[str, float]:
    net = learner_network(run)
    return {
        r["eval_task"]: to_float(r["score"])
        for r in run.tables["results"]
        if r["network"] == net and r["after_task"] == r["eval_task"] and int(r["visit"]) == 0
    }


def evaluations(run: Run, network: str) -> list[tuple[str, int, dict[str, float]]]:
    """[(after_task, visit, {eval_task: score})] of one network, in the order the run evaluated."""
    out: dict[int, tuple[str, int, dict[str, float]]] = {}
    for r in run.tables["results"]:
        if r["network"] == network:
            key = int(r["phase_index"])
            out.setdefault(key, (r["after_task"], int(r["visit"]), {}))[2][r["eval_task"]] = (
                to_float(r["score"])
            )
    return [out[k] for k in sorted(out)]


def retention_matrix(
    run: Run, tasks: list[str], random: dict[str, float]
) -> tuple[list[str], np.ndarray]:
    """(column labels "task vN", [tasks, evaluations]) of the keeper's normalised scores; nan where
    the task was not evaluated, or its first visit was no better than random."""
    first = first_visit_scores(run)
    evals = evaluations(run, keeper_network(run))
    labels = [f"{t.split('/')[-1]} v{v + 1}" for t, v, _ in evals]
    m = np.full((len(tasks), len(evals)), np.nan)
    for j, (_, _, scores) in enumerate(evals):
        for i, task in enumerate(tasks):
            low, high = random.get(task, 0.0), first.get(task, float("nan"))
            if task in scores and math.isfinite(high) and high - low > 1e-9:
                m[i, j] = (scores[task] - low) / (high - low)
    return labels, m


def forgetting(run: Run, tasks: list[str]) -> dict[str, float]:
    """task -> best keeper score from the end of the task's first visit on, minus the final one."""
    evals = evaluations(run, keeper_network(run))
    out = {}
    for task in tasks:
        start = next((j for j, (t, v, _) in enumerate(evals) if t == task and v == 0), None)
        seen = (
            [s[task] for _, _, s in evals[start:] if task in s and math.isfinite(s[task])]
            if start is not None
            else []
        )
        if seen and task in evals[-1][2] and math.isfinite(evals[-1][2][task]):
            out[task] = max(seen) - evals[-1][2][task]
    return out


def first_visit_auc(run: Run, task: str, bins: int = CURVE_BINS) -> float:
    """Mean over `bins` equal bins of the first-visit progress phase of the mean score of the
    episodes ending in each bin (empty bins carry the previous one forward; nan before the first
    episode)."""
    starts = phase_starts(run)
    length = run.cfg.num_env_steps_progress
    rows = [
        r
        for r in run.tables["episodes"]
        if r["phase"] == "progress" and r["task"] == task and int(r["visit"]) == 0
    ]
    if not rows:
        return float("nan")
    xs = np.array([int(r["env_step"]) - starts[int(r["phase_index"])] for r in rows])
    ys = np.array([to_float(r["score"]) for r in rows])
    # an episode ending at step k*length/bins is in bin k
    curve = bin_means(xs, ys, np.linspace(0, length, bins + 1) + 0.5)
    return float(np.nanmean(curve)) if np.isfinite(curve).any() else float("nan")


def forward_transfer(auc: float, auc_scratch: float, random: float) -> float:
    """(AUC - random) / (AUC_scratch - random) - 1; nan when from-scratch A2C was no better than
    random."""
    if not (math.isfinite(auc) and math.isfinite(auc_scratch)) or auc_scratch - random <= 1e-9:
        return float("nan")
    return (auc - random) / (auc_scratch - random) - 1.0


def active_scores(runs: list[Run]) -> dict[str, dict[tuple[int, str], list[float]]]:
    """method label -> (visit, task) -> per-seed score of the network that learned the task, on it
    (the active column; Online EWC's and finetune's one network, evaluated as the KB)."""
    out: dict[str, dict[tuple[int, str], list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        learner = learner_network(run)
        for r in run.tables["results"]:
            if r["network"] == learner and r["after_task"] == r["eval_task"]:
                out[run.method][(int(r["visit"]), r["eval_task"])].append(to_float(r["score"]))
    return out


def mean_finite(xs: list[float]) -> float:
    xs = [x for x in xs if not math.isnan(x)]
    return float(np.mean(xs)) if xs else float("nan")


def normalised(
    scores, tasks: list[str], visits: int, random: dict[str, float]
) -> dict[str, np.ndarray]:
    """method -> [visits, tasks] of (score - random) / (best compared score - random)."""
    means = {
        m: np.array(
            [[mean_finite(scores[m].get((v, t), [])) for t in tasks] for v in range(visits)]
        )
        for m in scores
    }
    out = {}
    for m, a in means.items():
        norm = np.full_like(a, np.nan)
        for j, t in enumerate(tasks):
            column = np.concatenate([b[:, j] for b in means.values()])
            best = float(np.nanmax(column)) if not np.all(np.isnan(column)) else float("nan")
            low = random.get(t, 0.0)
            if not math.isnan(best) and best != low:
                norm[:, j] = (a[:, j] - low) / (best - low)
        out[m] = norm
    return out


def bin_means(xs: np.ndarray, ys: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean of ys in each grid bin, carried forward over empty bins."""
    out = np.full(len(grid) - 1, np.nan)
    idx = np.digitize(xs, grid) - 1
    for b in range(len(grid) - 1):
        sel = ys[idx == b]
        if sel.size:
            out[b] = sel.mean()
        elif b > 0:
            out[b] = out[b - 1]
    return out
