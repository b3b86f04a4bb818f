"""The comparison's figures: per-switch retention with intervals, the keeper's retention matrix as
a heatmap (by game, or, over a sequence in an order a seed, by position), the keeper's scores
across a sequence, the probability of improvement of each question's pair, and the performance
profiles of the first-visit scores (three tasks or more); PNG files through matplotlib's Agg
backend."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from tapd_jax.analysis import metrics, stats
from tapd_jax.analysis.comparison import Answer, Comparison
from tapd_jax.analysis.figures import colour_map, first_visit_figure, pyplot, save_figure
from tapd_jax.analysis.questions import OVER_A_SEQUENCE

SHARE_SPAN = 3  # a continual-plot panel whose top is over this times the median's: its own y scale


def short(task: str) -> str:
    return task.split("/")[-1]


def retention_figure(comp: Comparison, out: Path) -> Path | None:
    """One panel a task: the keeper's retention (difference) at each switch away from it, mean
    over seeds with its 95% bootstrap interval, one marker series per method."""
    data = {m: comp.switches(m) for m in comp.methods}
    tasks = [t for t in comp.tasks if any(k[0] == t for d in data.values() for k in d)]
    if not tasks:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 3.6), squeeze=False)
    colours = colour_map(comp.methods)
    shift = np.linspace(-0.25, 0.25, max(len(comp.methods), 2))
    for ax, task in zip(axes[0], tasks, strict=True):
        labels: dict[int, str] = {}
        for k, m in enumerate(comp.methods):
            points = sorted((i, v) for (t, i), v in data[m].items() if t == task)
            for i, pairs in points:
                iv = stats.aggregate([s.difference for _, s in pairs])
                s = pairs[0][1]
                # an order a seed: the k-th switch away from a game follows other games
                labels[i] = (
                    f"after {short(s.visited)} v{s.visit + 1}"
                    if comp.one_order
                    else _ordinal(i + 1)
                )
                err = (
                    [[iv.point - iv.low], [iv.high - iv.point]] if not math.isnan(iv.low) else None
                )
                ax.errorbar(
                    i + shift[k],
                    iv.point,
                    yerr=err,
                    fmt="o",
                    color=colours[m],
                    capsize=3,
                    label=m if i == points[0][0] else None,
                )
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_xticks(sorted(labels), [labels[i] for i in sorted(labels)], fontsize=8)
        if not comp.one_order:
            ax.set_xlabel("the k-th switch away from the task", fontsize=8)
        ax.set_title(f"{short(task)}: keeper's n after - before", fontsize=10)
        ax.set_ylabel("retention (difference of normalised scores)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    return save_figure(plt, fig, out / "retention.png")


def retention_heatmap(comp: Comparison, out: Path) -> Path | None:
    """One panel a method with a keeper: its normalised score on each task (rows) after each
    visit (columns), mean over seeds."""
    panels = []
    for m in comp.methods:
        runs = [r for r in comp.done(m) if metrics.keeper_network(r)]
        mats = []
        for run in runs:
            evals = metrics.evaluations(run, metrics.keeper_network(run))
            scores = metrics.normalised(evals, comp.norm)
            mats.append([[s.get(t, np.nan) for s in scores] for t in comp.tasks])
        width = min((len(x[0]) for x in mats), default=0)
        if width:
            labels = [f"{short(e.after_task)} v{e.visit + 1}" for e in evals[:width]]
            with warnings.catch_warnings(action="ignore", category=RuntimeWarning):
                # a task not yet visited is nan at every seed: a blank cell, not a warning
                mean = np.nanmean(np.array([np.array(x)[:, :width] for x in mats]), axis=0)
            panels.append((m, labels, mean, len(mats)))
    if not panels:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 2.8), squeeze=False)
    for ax, (m, labels, mean, n) in zip(axes[0], panels, strict=True):
        ax.imshow(mean, vmin=0, vmax=1.2, cmap="viridis", aspect="auto")
        for (i, j), v in np.ndenumerate(mean):
            if math.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(comp.tasks)), [short(t) for t in comp.tasks], fontsize=7)
        ax.set_title(f"{m} (n = {n})", fontsize=8)
    return save_figure(plt, fig, out / "retention_matrix.png")


def positions(comp: Comparison, method: str) -> np.ndarray | None:
    """[seeds, k, j]: the keeper's normalised score on the task its run visited k-th (first
    visits), at its j-th evaluation (the end of the j-th visit), over `method`'s finished runs
    with a keeper (the evaluations their common prefix); None without one."""
    mats = []
    for run in comp.done(method):
        keeper = metrics.keeper_network(run)
        if not keeper:
            continue
        evals = metrics.evaluations(run, keeper)
        scores = metrics.normalised(evals, comp.norm)
        order = list(dict.fromkeys(e.after_task for e in evals))
        mats.append(np.array([[s.get(t, np.nan) for s in scores] for t in order], float))
    if not mats:
        return None
    tasks, width = min(m.shape[0] for m in mats), min(m.shape[1] for m in mats)
    return np.stack([m[:tasks, :width] for m in mats])


def _widening(panels: list[tuple[str, np.ndarray]]) -> float:
    """How much wider than a one-pass sequence's a panel is drawn: its evaluations past 6 (the
    sequence visited three times has 12)."""
    return max(1.0, max(p.shape[2] for _, p in panels) / 6)


def _panel_grid(plt, panels: list[tuple[str, np.ndarray]], size: tuple[float, float]):
    """A figure of one panel a method -> (fig, axes 2-D): in one row, or, for the revisits'
    twelve evaluations a panel, two panels a row (unused places hidden)."""
    cols = 2 if _widening(panels) > 1 and len(panels) > 2 else len(panels)
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    return fig, axes


def _ordinal(k: int) -> str:
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


def sequence_figure(comp: Comparison, out: Path) -> Path | None:
    """The continual plot, one panel a method with a keeper: its normalised score on the task it
    visited k-th (a line each), after each task of the sequence, mean over seeds with a 95%
    bootstrap band; a star where the line's own task ends its training, dashed lines at the task
    boundaries."""
    panels = [(m, p) for m in comp.methods if (p := positions(comp, m)) is not None]
    if not panels:
        return None
    plt = pyplot()
    wide = _widening(panels)
    own = _own_scales(panels)
    fig, axes = _panel_grid(plt, panels, (3.4 * wide, 3.3))
    for ax, (m, pos) in zip(axes.flat, panels, strict=False):
        seeds, tasks, evals = pos.shape
        x = np.arange(1, evals + 1)
        colours = colour_map([_ordinal(k + 1) for k in range(tasks)])
        for k in range(tasks):
            ivs = [stats.aggregate(pos[:, k, j]) for j in range(evals)]
            c = colours[_ordinal(k + 1)]
            ax.plot(
                x,
                [iv.point for iv in ivs],
                marker="o",
                ms=3,
                color=c,
                label=f"{_ordinal(k + 1)} task",
            )
            ax.fill_between(
                x, [iv.low for iv in ivs], [iv.high for iv in ivs], color=c, alpha=0.15, lw=0
            )
            for j in range(k, evals, tasks):  # the end of each of its visits
                ax.plot(j + 1, ivs[j].point, marker="*", ms=10, color=c)
        for b in x[:-1]:
            ax.axvline(b + 0.5, color="grey", ls="--", lw=0.7)
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_xticks(x, [_ordinal(j) for j in x], fontsize=7)
        ax.set_xlabel("after the k-th task visit", fontsize=7)
        ax.set_title(f"{m} (n = {seeds}{'; its own y scale' if m in own else ''})", fontsize=9)
        ax.grid(alpha=0.3)
    common = [ax for ax, (m, _) in zip(axes.flat, panels, strict=False) if m not in own]
    if common:  # one y scale for every panel but the outliers
        low = min(ax.get_ylim()[0] for ax in common)
        high = max(ax.get_ylim()[1] for ax in common)
        for k, ax in enumerate(axes.flat[: len(panels)]):
            if ax in common:
                ax.set_ylim(low, high)
                # its scale is its left neighbour's: no second column of the same ticks
                left = axes.flat[k - 1] if k % axes.shape[1] else None
                ax.tick_params(labelleft=left is None or left not in common)
    for row in axes:
        row[0].set_ylabel("keeper's normalised score", fontsize=8)
    axes[0][0].legend(fontsize=7)
    return save_figure(plt, fig, out / "sequence.png")


def _own_scales(panels: list[tuple[str, np.ndarray]]) -> set[str]:
    """The methods whose panel gets a y scale of its own: a highest mean over SHARE_SPAN times
    the median panel's (finetune's last-visited task, trained three times over, flattened every
    other panel); the rest share one. Against the median, one low panel makes no other an
    outlier."""
    with warnings.catch_warnings(action="ignore", category=RuntimeWarning):
        tops = {m: float(np.nanmax(np.nanmean(pos, axis=0))) for m, pos in panels}
    positive = [t for t in tops.values() if math.isfinite(t) and t > 0]
    if not positive:
        return set()
    median = float(np.median(positive))
    return {m for m, t in tops.items() if math.isfinite(t) and t > SHARE_SPAN * median}


def position_heatmap(comp: Comparison, out: Path) -> Path | None:
    """The retention matrix by position, one panel a method with a keeper: its normalised score
    on the task it visited k-th (rows) after the j-th task (columns), mean over seeds."""
    panels = [(m, p) for m in comp.methods if (p := positions(comp, m)) is not None]
    if not panels:
        return None
    plt = pyplot()
    wide = _widening(panels)
    fig, axes = _panel_grid(plt, panels, (3.2 * wide, 2.8))
    for ax, (m, pos) in zip(axes.flat, panels, strict=False):
        with warnings.catch_warnings(action="ignore", category=RuntimeWarning):
            mean = np.nanmean(pos, axis=0)  # a cell nan at every seed: blank, not a warning
        ax.imshow(mean, vmin=0, vmax=1.2, cmap="viridis", aspect="auto")
        for (i, j), v in np.ndenumerate(mean):
            if math.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(mean.shape[1]), [_ordinal(j + 1) for j in range(mean.shape[1])])
        ax.tick_params(axis="x", labelsize=7)
        ax.set_xlabel("after the k-th task visit", fontsize=7)
        ax.set_yticks(
            range(mean.shape[0]),
            [f"{_ordinal(k + 1)} task" for k in range(mean.shape[0])],
            fontsize=7,
        )
        ax.set_title(f"{m} (n = {pos.shape[0]})", fontsize=8)
    return save_figure(plt, fig, out / "retention_matrix.png")


def difference_figure(answers: list[Answer], out: Path) -> Path | None:
    """One row per question and pair: the paired difference with its inverted sign-flip 95%
    interval (thick) and its percentile bootstrap interval (thin), over the band +-margin."""
    rows = [a for a in answers if isinstance(a, Answer) and math.isfinite(a.difference.point)]
    if not rows:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 0.6 + 0.5 * len(rows)))
    for y, a in enumerate(rows):
        m = a.question.margin
        ax.fill_between([-m, m], y - 0.35, y + 0.35, color="grey", alpha=0.15, lw=0)
        exact, boot = a.difference, a.bootstrap
        if math.isfinite(exact.low) and math.isfinite(exact.high):
            ax.plot([exact.low, exact.high], [y, y], color="C0", lw=4, alpha=0.6)
        if math.isfinite(boot.low):
            ax.plot([boot.low, boot.high], [y + 0.18, y + 0.18], color="C1", lw=1.2)
        ax.plot(exact.point, y, "o", color="C0")
    ax.axvline(0, color="grey", ls="--", lw=0.8)
    ax.set_yticks(
        range(len(rows)),
        [f"{a.method} - {a.baseline} ({a.question.metric}): {a.kind}" for a in rows],
        fontsize=7,
    )
    ax.set_xlabel("paired difference (normalised scale)", fontsize=8)
    ax.set_title("thick: sign-flip 95% interval; thin: bootstrap 95%; grey: the margin", fontsize=8)
    return save_figure(plt, fig, out / "differences.png")


def improvement_figure(answers: list[Answer], out: Path) -> Path | None:
    """One row per question and pair: P(method > baseline) with its 95% interval."""
    rows = [a for a in answers if isinstance(a, Answer) and math.isfinite(a.improvement.point)]
    if not rows:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 0.5 + 0.45 * len(rows)))
    for y, a in enumerate(rows):
        iv = a.improvement
        if not math.isnan(iv.low):
            ax.plot([iv.low, iv.high], [y, y], color="C0", lw=3, alpha=0.6)
        ax.plot(iv.point, y, "o", color="C0")
    ax.axvline(0.5, color="grey", ls="--", lw=0.8)
    ax.set_yticks(
        range(len(rows)),
        [f"{a.method} > {a.baseline} ({a.question.metric})" for a in rows],
        fontsize=7,
    )
    ax.set_xlim(0, 1)
    ax.set_xlabel("probability of improvement (95% stratified bootstrap interval)", fontsize=8)
    return save_figure(plt, fig, out / "improvement.png")


def profile_figure(comp: Comparison, out: Path) -> Path | None:
    """Performance profiles of the normalised first-visit scores (the fraction of runs x tasks
    above tau, with a 95% band), one line per method; three tasks or more only."""
    if len(comp.tasks) < 3:
        return None
    taus = np.linspace(-0.25, 1.5, 71)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    colours = colour_map(comp.methods)
    for m in comp.methods:
        scores = comp.matrix(m, "first_visit")
        if scores.size == 0 or not np.isfinite(scores).any():
            continue
        profile, low, high = stats.performance_profile(scores, taus)
        ax.plot(taus, profile, color=colours[m], label=m)
        ax.fill_between(taus, low, high, color=colours[m], alpha=0.2)
    ax.set_xlabel("normalised first-visit score tau", fontsize=8)
    ax.set_ylabel("fraction of runs x tasks > tau", fontsize=8)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return save_figure(plt, fig, out / "profiles.png")


def section(comp: Comparison, answers: list[Answer], out: Path) -> list[str]:
    """The figures of sweep.md, each its own section with its caption: those the comparison
    can draw (over a sequence, the tasks by position)."""
    # over a sequence the tasks come in an order a seed: the continual plot and the matrix
    # by position (the k-th task), not by game
    sequence = comp.question_set in OVER_A_SEQUENCE
    figures = (
        (
            "Scores across the sequence",
            sequence_figure(comp, out) if sequence else None,
            "The keeper's normalised score on the task visited k-th (a line each) after each "
            "task of the sequence, mean over seeds with a 95% bootstrap band; a star where the "
            "line's task ends its training; dashed: task boundaries.",
        ),
        (
            "Per-switch retention",
            retention_figure(comp, out),
            "The keeper's normalised score on a task after a visit to another, minus before "
            "it; mean over seeds with its 95% bootstrap interval.",
        ),
        (
            "Retention matrix",
            position_heatmap(comp, out) if sequence else retention_heatmap(comp, out),
            "The keeper's normalised score on each task (rows"
            + ("; the task visited k-th" if sequence else "")
            + ") after each visit (columns), mean over seeds.",
        ),
        (
            "Paired differences",
            difference_figure(answers, out),
            "Each question's paired difference (method - baseline) with its inverted sign-flip "
            "95% interval (thick) and its percentile bootstrap interval (thin); grey: the "
            "question's equivalence margin; the label gives the reading.",
        ),
        (
            "Probability of improvement",
            improvement_figure(answers, out),
            "P(method > baseline) on each question's metric, 95% stratified bootstrap interval.",
        ),
        (
            "First-visit learning curves",
            first_visit_figure({m: comp.done(m) for m in comp.methods}, comp.tasks, out),
            "Mean raw score of the episodes ending in each bin, mean over seeds with a 95% t band.",
        ),
        (
            "Performance profiles",
            profile_figure(comp, out),
            "Fraction of runs x tasks whose normalised first-visit score exceeds tau.",
        ),
    )
    md = []
    for name, path, caption in figures:
        if path is not None:
            md += [f"## {name}", "", caption, "", f"![{name}]({path.name})", ""]
    return md
