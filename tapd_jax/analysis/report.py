"""The report over run directories (`bin/report RUN_DIR ...`): the paper's tables and figures.

Writes <out>/report.md and PNG figures: learning curves (raw score and policy entropy over each
task's progress steps, visits marked, one line per method, mean and a band over seeds), the
forward-transfer table (active column after each visit, arrows against the previous visit, best
per task in bold), the forward-transfer figure (variance across visits, across tasks, average
normalised score per task), the task-agnostic intrinsic reward with its distillation points, the
KB's scores after every task visit (forgetting), and a compute table. Runs are recognised from
their own config.yaml and CSV files; whatever is missing is listed in the report, never fatal.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from tapd_jax.analysis.design import LEGACY, AnyDesign
from tapd_jax.analysis.figures import agnostic_figure, learning_curves, transfer_figure
from tapd_jax.analysis.metrics import active_scores, normalised_means, normaliser
from tapd_jax.analysis.runs import (
    config_mismatches,
    is_finished,
    load_runs,
    machine_mismatches,
    one_order,
)
from tapd_jax.analysis.tables import cell, compute_table, kb_table, transfer_table


def build_report(
    run_dirs: list[Path],
    out: Path,
    random_json: Path | None = None,
    axes: set[str] = frozenset(),
    design: AnyDesign = LEGACY,
    finished_only: bool = False,
) -> Path:
    """Writes <out>/report.md and its figures over the runs -> the report's path. `axes`: the
    config keys the runs may differ in besides the method and the seed (a sweep's axes);
    `design`: where the reference scores come from (analysis.design); `finished_only`: leave
    out the runs that have not finished every phase (a sweep's report, whose numbers count
    finished runs only), else mark them in the list of runs."""
    problems: list[str] = []
    runs = load_runs(run_dirs, problems)
    unfinished = [r.path for r in runs if not is_finished(r)]
    if finished_only:
        runs = [r for r in runs if r.path not in unfinished]
    out.mkdir(parents=True, exist_ok=True)
    problems += config_mismatches(runs, set(axes)) + machine_mismatches(runs)
    norm = normaliser(runs, random_json, problems, design)
    tasks = list(dict.fromkeys(t for r in runs for t in r.cfg.tasks))
    visits = max((r.cfg.num_visits for r in runs), default=1)
    scores = active_scores(runs)
    norm_means = normalised_means(scores, tasks, visits, norm) if scores else {}
    md = ["# tapd_jax report", "", "Runs:", ""]
    md += [
        f"- `{r.path}`: {r.method}, seed {r.cfg.seed}, tasks {', '.join(r.cfg.tasks)}, "
        f"{r.cfg.num_visits} visits" + (" (unfinished)" if r.path in unfinished else "")
        for r in runs
    ]
    if finished_only and unfinished:
        md += ["", "Left out, unfinished: " + ", ".join(f"`{p}`" for p in unfinished) + "."]
    empty = (
        "(no finished run yet)" if not runs and unfinished else "(no results.csv rows in any run)"
    )
    md += _transfer_section(scores, tasks, visits, one_order(runs), empty)
    if getattr(design, "questions", None) == "revisits" and scores:
        md += _normalised_transfer_section(scores, tasks, visits, norm)
    figures = (
        ("Learning curves", learning_curves(runs, tasks, out, problems)),
        ("Forward transfer", transfer_figure(norm_means, tasks, out)),
        ("Task-agnostic phase", agnostic_figure(runs, out)),
    )
    for name, path in figures:
        if path is not None:
            md += [f"## {name}", "", f"![{name}]({path.name})", ""]
    md += _normalised_section(norm_means, tasks, design.whose)
    for run in runs:
        table = kb_table(run, tasks)
        if table:
            md += [
                f"## KB after each task visit: `{run.path.name}` ({run.method})",
                "",
                "The KB's raw score on every task (forgetting shows as a drop on earlier tasks).",
                "",
                table,
                "",
            ]
    md += ["## Compute", "", compute_table(runs), ""]
    md += problems_section(problems)
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path


def _normalised_transfer_section(scores, tasks: list[str], visits: int, norm) -> list[str]:
    """The same table in normalised units, each seed's score normalised (the revisits' Table 3
    analogue asks for both)."""
    normalised = {
        m: {key: [norm(key[1], s) for s in values] for key, values in cells.items()}
        for m, cells in scores.items()
    }
    return [
        "## Active column on each task after each visit, normalised",
        "",
        "The table above in normalised units, n = (score - random) / (reference - random) of "
        "each seed's score; mean over seeds (± their SD), ↑/↓ against the previous visit.",
        "",
        transfer_table(normalised, tasks, visits, numbered=False),
        "",
    ]


def problems_section(problems: list[str]) -> list[str]:
    """The report's list of missing or damaged inputs (none: no section)."""
    if not problems:
        return []
    return ["## Missing or damaged inputs", ""] + [f"- {p}" for p in dict.fromkeys(problems)] + [""]


def _transfer_section(
    scores, tasks: list[str], visits: int, numbered: bool, empty: str
) -> list[str]:
    md = ["", "## Active column on each task after each visit (forward transfer)", ""]
    if not scores:
        return md + [empty, ""]
    return md + [
        "Raw score of the active column on the task it has just learned, at the end of the visit "
        "(greedy, eval_steps agent steps); mean over seeds (± the sample standard deviation "
        "over seeds, n - 1 in its denominator, where several); "
        "↑/↓ against the previous visit; best per task in bold; "
        "- where no episode completed or the run has no such visit.",
        "",
        transfer_table(scores, tasks, visits, numbered),
        "",
    ]


def _normalised_section(norm: dict[str, np.ndarray], tasks: list[str], whose: str) -> list[str]:
    if not norm:
        return []
    md = [
        "## Normalised scores",
        "",
        f"(score - random) / (reference - random), {whose} reference_scores (from-scratch "
        "A2C at the task's budget), mean over visits:",
        "",
        "| method | " + " | ".join(tasks) + " | mean |",
        "|---|" + "---|" * (len(tasks) + 1),
    ]
    for m, a in sorted(norm.items()):
        with np.errstate(all="ignore"):
            per_task = np.array([np.nanmean(c) if not np.all(np.isnan(c)) else np.nan for c in a.T])
        overall = float(np.nanmean(per_task)) if not np.all(np.isnan(per_task)) else float("nan")
        md.append(f"| {m} | " + " | ".join(cell(x) for x in per_task) + f" | {cell(overall)} |")
    return md + [""] + _variance_table(norm)


def _variance_table(norm: dict[str, np.ndarray]) -> list[str]:
    """The forward-transfer figure's variance panels in numbers: each method's variance of its
    normalised means across visits (the mean over the tasks it visited twice or more: "-" for a
    one-visit reference) and across tasks (the mean over visits); no table for runs of one visit."""
    if max(a.shape[0] for a in norm.values()) < 2:
        return []
    md = [
        "The forward-transfer figure's variances, of each method's normalised mean over seeds "
        "at each task and visit (population variance), averaged:",
        "",
        "| method | across visits, mean over tasks | across tasks, mean over visits |",
        "|---|---|---|",
    ]
    for m, a in sorted(norm.items()):
        revisited = np.isfinite(a).sum(axis=0) >= 2  # the tasks with two visits or more
        with np.errstate(all="ignore"), warnings.catch_warnings(action="ignore"):
            visits = np.nanmean(np.nanvar(a[:, revisited], axis=0)) if revisited.any() else np.nan
            tasks = np.nanmean(np.nanvar(a, axis=1))
        md.append(f"| {m} | {_three(visits)} | {_three(tasks)} |")
    return md + [""]


def _three(x: float) -> str:
    return f"{x:.3f}" if np.isfinite(x) else "-"
