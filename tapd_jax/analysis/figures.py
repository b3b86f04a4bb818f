"""The reports' figures: learning curves, forward transfer, the task-agnostic phase and the
first-visit curves over seeds; PNG files through matplotlib's Agg backend."""

from __future__ import annotations

import warnings
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from tapd_jax.analysis.metrics import CURVE_BINS, bin_means
from tapd_jax.analysis.runs import Run, phase_starts, to_float
from tapd_jax.analysis.stats import ci95
from tapd_jax.experiment import methods as methods_lib

CURVE_POINTS = 100
LOG_SPAN = 100  # a variance panel whose bars span more than this factor is drawn on a log scale


def pyplot():
    import matplotlib  # heavy (about 1 s): imported by the reports that draw, on first figure

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    return plt


def save_figure(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def colour_map(names: list[str]) -> dict[str, Any]:
    import matplotlib  # heavy: as in pyplot()

    cmap = matplotlib.colormaps["tab10"]
    return {n: cmap(i % 10) for i, n in enumerate(names)}


def learning_curves(
    runs: list[Run], tasks: list[str], out: Path, problems: list[str]
) -> Path | None:
    """Raw score and policy entropy over each task's progress env steps (every visit end to end,
    visits dashed), one line per method: the mean over seeds with a band of one SD."""
    plt = pyplot()
    have = [r for r in runs if r.tables["episodes"] or r.tables["train_progress"]]
    if not have:
        problems.append("no episodes.csv / train_progress.csv in any run: no learning curves")
        return None
    fig, axes = plt.subplots(len(tasks), 2, figsize=(12, 2.6 * len(tasks)), squeeze=False)
    colours = colour_map(sorted({r.method for r in runs}))
    panels = (("episodes", "score", "raw score"), ("train_progress", "entropy", "policy entropy"))
    for row, task in enumerate(tasks):
        per_visit, visits = curve_axis(have, task)
        length = per_visit * visits
        centre = (np.linspace(0, length, CURVE_POINTS + 1)[:-1] + length / CURVE_POINTS / 2) / 1e6
        for col, (table, key, label) in enumerate(panels):
            ax = axes[row][col]
            by_method: dict[str, list[np.ndarray]] = defaultdict(list)
            for run in have:
                curve = task_curve(run, table, key, task, (per_visit, visits), problems, label)
                if curve is not None:
                    by_method[run.method].append(curve)
            for method, curves in sorted(by_method.items()):
                _mean_and_sd(ax, centre, np.array(curves), colours[method], method)
            for v in range(1, visits):
                ax.axvline(v * per_visit / 1e6, color="grey", lw=0.8, ls="--")
            ax.set_title(f"{task}: {label}", fontsize=10)
            ax.set_xlabel("progress env steps on this task (M); dashed: next visit", fontsize=8)
            ax.grid(alpha=0.3)
            if row == 0 and col == 0:
                ax.legend(fontsize=8)
    return save_figure(plt, fig, out / "learning_curves.png")


def curve_axis(runs: list[Run], task: str) -> tuple[int, int]:
    """The learning curves' axis on `task`, one for every run: (the largest progress budget of a
    visit, the most visits). A run of fewer visits (a one-visit reference) covers its own only."""
    return (
        max(methods_lib.progress_steps(r.cfg, task) for r in runs),
        max(r.cfg.num_visits for r in runs),
    )


def task_curve(
    run: Run,
    table: str,
    key: str,
    task: str,
    axis: tuple[int, int],
    problems: list[str],
    label: str = "",
) -> np.ndarray | None:
    """One run's `key` over its progress env steps on `task`, on the figure's axis (per_visit,
    visits: `curve_axis`): visit v's steps from v * per_visit on, in CURVE_POINTS bins; nan past
    the run's own visits and its own budget of a visit (None: no rows, or an older run without
    phase indices)."""
    per_visit, visits = axis
    rows = [
        r
        for r in run.tables[table]
        if r.get("task") == task and r.get("phase", "progress") == "progress"
    ]
    if not rows:
        return None
    if "phase_index" not in rows[0]:
        problems.append(
            f"`{run.path}/{table}.csv`: no phase_index column (an older run): no {label} curve"
        )
        return None
    starts = phase_starts(run)
    xs = np.array(
        [
            int(r["visit"]) * per_visit + int(r["env_step"]) - starts.get(int(r["phase_index"]), 0)
            for r in rows
        ]
    )
    ys = np.array([to_float(r[key]) for r in rows])
    grid = np.linspace(0, per_visit * visits, CURVE_POINTS + 1)
    curve = bin_means(xs, ys, grid)
    # nan where the run has no steps: visits it never had, and past its own budget of a visit
    own = methods_lib.progress_steps(run.cfg, task)
    curve[(grid[:-1] >= per_visit * run.cfg.num_visits) | (grid[:-1] % per_visit >= own)] = np.nan
    return curve


def _mean_and_sd(ax, x: np.ndarray, curves: np.ndarray, colour, method: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean, sd = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
    n = len(curves)
    ax.plot(x, mean, color=colour, label=f"{method} ({n} seed{'s' if n > 1 else ''})")
    if n > 1:
        ax.fill_between(x, mean - sd, mean + sd, color=colour, alpha=0.2)


def transfer_figure(norm: dict[str, np.ndarray], tasks: list[str], out: Path) -> Path | None:
    plt = pyplot()

    if not norm:
        return None
    methods = sorted(norm)
    colours = colour_map(methods)
    fig, axes = plt.subplots(3, 1, figsize=(9, 10))
    width = 0.8 / len(methods)
    x = np.arange(len(tasks))
    with warnings.catch_warnings():  # tasks or visits without scores are gaps, not warnings
        warnings.simplefilter("ignore", RuntimeWarning)
        across_visits = {m: np.nanvar(norm[m], axis=0) for m in methods}
        across_tasks = {m: np.nanvar(norm[m], axis=1) for m in methods}
        means = {m: np.nanmean(norm[m], axis=0) for m in methods}
    logs = [wide_span(across_visits), wide_span(across_tasks)]
    for k, m in enumerate(methods):
        bars = dict(width=width, color=colours[m], label=m)
        axes[0].bar(x + k * width, across_visits[m], log=logs[0], **bars)
        axes[1].bar(
            np.arange(len(across_tasks[m])) + k * width, across_tasks[m], log=logs[1], **bars
        )
        axes[2].plot(x, means[m], "o-", color=colours[m], label=m)
    axes[0].set_title("variance across visits (normalised score), per task")
    axes[0].set_xticks(x + 0.4 - width / 2, tasks)
    axes[1].set_title("variance across tasks (normalised score), per visit")
    axes[1].set_xticks(
        np.arange(next(iter(norm.values())).shape[0]) + 0.4 - width / 2,
        [f"visit {v + 1}" for v in range(next(iter(norm.values())).shape[0])],
    )
    axes[2].set_title("average normalised score per task (over visits)")
    axes[2].set_xticks(x, tasks)
    for ax, log in zip(axes[:2], logs, strict=True):
        if log:
            ax.set_title(ax.get_title() + " (log scale)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(plt, fig, out / "forward_transfer.png")


def wide_span(values: dict[str, np.ndarray]) -> bool:
    """The positive values span more than LOG_SPAN: a panel drawn on a log scale (one method's
    variance, finetune's over its revisits, can dwarf every other bar)."""
    every = np.concatenate([np.ravel(v) for v in values.values()]) if values else np.array([])
    positive = every[np.isfinite(every) & (every > 0)]
    return bool(positive.size) and positive.max() > LOG_SPAN * positive.min()


def agnostic_figure(runs: list[Run], out: Path) -> Path | None:
    plt = pyplot()

    tapd = [r for r in runs if r.tables["train_agnostic_explore"]]
    if not tapd:
        return None
    fig, ax = plt.subplots(figsize=(10, 4))
    colours = colour_map([str(r.path.name) for r in tapd])
    for run in tapd:
        rows = run.tables["train_agnostic_explore"]
        ax.plot(
            [int(r["env_step"]) / 1e6 for r in rows],
            [to_float(r["intrinsic_reward"]) for r in rows],
            color=colours[run.path.name],
            label=f"{run.path.name} ({run.method})",
        )
        for p in run.tables["phases"]:
            if p["label"] == "agnostic_compress":
                start = (int(p["env_step"]) - int(p["env_steps"])) / 1e6
                ax.axvline(start, color="grey", lw=0.8, ls="--")
                if len(tapd) == 1:  # several runs draw other games at the same steps
                    game = p["task"].split("/")[-1]
                    ax.text(start, ax.get_ylim()[1], game, fontsize=7, rotation=90, va="top")
    named = " (the game of the draw)" if len(tapd) == 1 else ""
    ax.set_xlabel(f"run env steps (M); dashed: a distillation into the KB begins{named}")
    ax.set_ylabel("mean intrinsic reward log(L_forward + eps)")
    ax.set_title("task-agnostic phase")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(plt, fig, out / "agnostic_phase.png")


def first_visit_figure(by_method: dict[str, list[Run]], tasks: list[str], out: Path) -> Path | None:
    if not tasks or not any(r.tables["episodes"] for rs in by_method.values() for r in rs):
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.2), squeeze=False)
    colours = colour_map(sorted(by_method))
    for ax, task in zip(axes[0], tasks, strict=True):
        for m, runs in sorted(by_method.items()):
            curves = []
            for run in runs:
                length = methods_lib.progress_steps(run.cfg, task)
                rows = [
                    r
                    for r in run.tables["episodes"]
                    if r["phase"] == "progress" and r["task"] == task and int(r["visit"]) == 0
                ]
                if rows:
                    starts = phase_starts(run)
                    xs = np.array(
                        [int(r["env_step"]) - starts[int(r["phase_index"])] for r in rows]
                    )
                    curves.append(
                        bin_means(
                            xs,
                            np.array([to_float(r["score"]) for r in rows]),
                            np.linspace(0, length, CURVE_BINS + 1) + 0.5,
                        )
                    )
            if not curves:
                continue
            a = np.array(curves)
            stats = [ci95(a[:, b]) for b in range(a.shape[1])]
            mean, half = (
                np.array([s[0] for s in stats]),
                np.nan_to_num(np.array([s[1] for s in stats])),
            )
            x = (np.arange(CURVE_BINS) + 0.5) * length / CURVE_BINS / 1e3
            ax.plot(x, mean, color=colours[m], label=f"{m} ({len(curves)})")
            ax.fill_between(x, mean - half, mean + half, color=colours[m], alpha=0.15)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("env steps of the first visit (k)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("raw score")
    axes[0][0].legend(fontsize=7)
    return save_figure(plt, fig, out / "first_visit_curves.png")
