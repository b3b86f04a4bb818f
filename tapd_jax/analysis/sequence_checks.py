"""The checks a sequence's pre-registration set on the benchmark itself, not on a method
(docs/results.md, "Four games in sequence"): that the sequence makes the drop questions'
baseline (finetune) forget, and that the KB holds what the active column learned at its first
compress; and how many of the questions' per-task values are missing (an evaluation that finished
no episode scores nan, and the per-seed means go over the tasks that have a value)."""

from __future__ import annotations

import math

from tapd_jax.analysis import metrics, sign_flip, stats
from tapd_jax.analysis.comparison import Comparison, base_name
from tapd_jax.analysis.tables import interval_cell

FIDELITY_BAR = 0.9  # the KB's share of the active column's normalised score at the first compress


def drop_metric(comp: Comparison) -> str:
    """The drop the benchmark's check reads: the sequence's, or (three cycles) the first cycle's,
    which is the one-pass sequence's drop."""
    return "cycle_drop_1" if comp.question_set == "revisits" else "drop"


def drop_baseline(comp: Comparison) -> str | None:
    """The label of the drop questions' baseline (finetune: the method that forgets), if it ran."""
    baselines = {q.baseline for q in comp.questions if q.metric == drop_metric(comp)}
    return next((m for m in comp.methods if base_name(m) in baselines), None)


def baseline_drop(comp: Comparison) -> stats.Interval:
    """The drop baseline's drop (mean over tasks a seed) over the questions' seeds, with the
    inverted sign-flip test's 95% interval: it excludes 0 where the sequence makes it forget."""
    label = drop_baseline(comp)
    if label is None:
        return sign_flip.interval([])
    per_seed = comp.per_seed(label, drop_metric(comp))
    return sign_flip.interval([v for s, v in sorted(per_seed.items()) if s in comp.question_seeds])


def first_compress_fidelity(comp: Comparison, method: str) -> stats.Interval:
    """n(KB) / n(active) on the first task of each seed's order, at the end of its visit (after
    the first compress): the ratio of the means over the finished runs."""
    pairs = []
    for run in comp.done(method):
        rows = metrics.kb_fidelity(run, comp.norm)
        if rows and rows[0][1] == 0 and rows[0][0] == run.cfg.tasks[0]:
            pairs.append(rows[0][2:])
    return stats.ratio_of_means([p[0] for p in pairs], [p[1] for p in pairs])


def missing(comp: Comparison, method: str, metric: str) -> tuple[int, int]:
    """(values missing, values expected) of a per-task metric over the questions' seeds."""
    values = [
        v
        for s, cells in comp.per_task(method, metric).items()
        if s in comp.question_seeds
        for v in cells.values()
    ]
    return sum(not math.isfinite(v) for v in values), len(values)


def missing_evaluations(comp: Comparison, method: str) -> tuple[int, int]:
    """(scores missing, scores expected) of every evaluation of the keeper over the questions'
    seeds: the cells of the continual plot and the retention matrix."""
    scores = [
        v
        for run in comp.done(method)
        if run.cfg.seed in comp.question_seeds
        for e in metrics.evaluations(run, metrics.keeper_network(run))
        for v in e.scores.values()
    ]
    return sum(not math.isfinite(v) for v in scores), len(scores)


def section(comp: Comparison) -> list[str]:
    """The markdown section of the checks, for the sweep report of sequence runs."""
    n = len(comp.question_seeds)
    drop, baseline = baseline_drop(comp), drop_baseline(comp) or "the drop questions' baseline"
    excludes = drop.n > 0 and (drop.low > 0 or drop.high < 0)
    met = "yes" if excludes else "no"
    which = "drop" if drop_metric(comp) == "drop" else "drop within the first cycle"
    md = [
        "## Checks of the benchmark",
        "",
        "Bars the pre-registration set on the benchmark, not tests of a method (over the "
        f"{n} seeds at which every method of the questions finished).",
        "",
        "| check | value | bar | met |",
        "|---|---|---|---|",
        f"| {baseline} forgets: its {which}, mean over seeds [sign-flip 95%] | "
        f"{interval_cell(drop)} | the interval excludes 0 | {met} |",
    ]
    for m in comp.methods:
        iv = first_compress_fidelity(comp, m)
        if iv.n:
            met = "yes" if iv.point >= FIDELITY_BAR else "no"
            md.append(
                f"| {m}'s KB at its first compress: n(KB) / n(active) on the first task, "
                f"ratio of means [bootstrap 95%] | {interval_cell(iv, digits=3)} | >= "
                f"{FIDELITY_BAR:g} | {met} |"
            )
    md += [
        "",
        "Values missing from the questions' metrics (an evaluation that finished no "
        "episode in its agent steps scores nan; a seed's mean goes over the tasks with a "
        "value, and a paired difference over the tasks both methods have):",
        "",
        "| method | metric | missing / expected |",
        "|---|---|---|",
    ]
    asked = {(base_name(q.method), q.metric) for q in comp.questions}
    asked |= {(base_name(q.baseline), q.metric) for q in comp.questions}
    for m in comp.methods:
        for metric in sorted({k for b, k in asked if b == base_name(m)}):
            lost, cells = missing(comp, m, metric)
            md.append(f"| {m} | {metric} | {lost} / {cells} |")
        if comp.done(m) and metrics.keeper_network(comp.done(m)[0]):
            lost, cells = missing_evaluations(comp, m)
            md.append(f"| {m} | the keeper's every evaluation | {lost} / {cells} |")
    return md + [""]
