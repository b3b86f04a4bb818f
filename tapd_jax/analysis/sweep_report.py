"""The report over a sweep (`bin/sweep`, or `bin/report SWEEP_DIR`): the comparison's numbers over seeds.

Writes <sweep>/report/sweep.md (and, beside it, `bin/report`'s report.md over the same runs) with:
- first visit: each method's score on each task at the end of its first visit (the network that
  learned it: the active column, Online EWC's and finetune's one network, Progressive Nets' column),
  mean and 95% confidence interval over seeds (Student's t);
- retention: the keeper network (the KB; Progressive Nets' columns) on task i after each task
  visit j, normalised per run as (score - random_i) / (first-visit score_i - random_i): 1 keeps
  what the first visit reached, 0 is the random policy; mean over seeds;
- forgetting: per task, the best score of the keeper network at any evaluation from the task's
  first visit on, minus its score at the final evaluation (raw; mean and 95% CI over seeds);
- forward transfer: the area under the first-visit learning curve (the mean over CURVE_BINS equal
  bins of the phase's env steps of the mean raw score of the episodes ending there) normalised as
  (AUC - random) / (AUC of from-scratch A2C - random), minus 1: 0 learns as fast as from scratch,
  > 0 faster; needs the sweep's a2c runs (mean over their seeds);
- first-visit learning curves with 95% bands over seeds, and each method's wall time.
A number that cannot be computed (no episode ended, a first visit no better than random) is "-".
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from tapd_jax.analysis.figures import first_visit_figure
from tapd_jax.analysis.metrics import (
    CURVE_BINS,
    ci95,
    first_visit_auc,
    first_visit_scores,
    forgetting,
    forward_transfer,
    retention_matrix,
)
from tapd_jax.analysis.report import build_report
from tapd_jax.analysis.runs import Run, is_finished, load_random, load_run, run_wall_s
from tapd_jax.analysis.tables import cell
from tapd_jax.envs.games import RANDOM_SCORES


def build_sweep_report(sweep_dir: Path, random_json: Path | None = None) -> Path:
    """Writes <sweep_dir>/report/sweep.md (and bin/report's report.md over the same runs) -> its path."""
    sweep_dir = Path(sweep_dir)
    out = sweep_dir / "report"
    run_dirs = (
        sorted(p for p in (sweep_dir / "runs").iterdir() if p.is_dir())
        if (sweep_dir / "runs").is_dir()
        else []
    )
    random_path = random_json or (RANDOM_SCORES if RANDOM_SCORES.exists() else None)
    build_report(run_dirs, out, random_path)
    problems: list[str] = []
    runs = [r for r in (load_run(p, problems) for p in run_dirs) if r is not None]
    finished = {r.path for r in runs if is_finished(r)}
    random = {**load_random(random_path)} if random_path else {}
    for run in runs:
        random.update(run.random)
    tasks = list(dict.fromkeys(t for r in runs for t in r.config.get("tasks", [])))
    by_method: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        by_method[run.method].append(run)
    methods = sorted(by_method)
    md = [
        f"# Sweep `{sweep_dir}`",
        "",
        f"{len(runs)} runs ({len(finished)} finished): "
        + ", ".join(
            f"{m} ({len(by_method[m])} seeds, {sum(r.path in finished for r in by_method[m])} finished)"
            for m in methods
        ),
        "",
        "First visits count every run that has one; retention, forgetting, transfer and wall time only finished runs. "
        "Means over seeds ± the half-width of their 95% confidence interval (Student's t); the per-run "
        "tables and figures are in [report.md](report.md). Random-policy scores: "
        + (
            ", ".join(f"{t} {random[t]:.2f}" for t in tasks if t in random)
            or "none (normalised with 0)"
        ),
        "",
    ]

    evaluated = [m for m in methods if any(r.tables["results"] for r in by_method[m])]
    md += [
        "## First visit",
        "",
        "Score on each task at the end of its first visit (the network that learned it).",
        "",
        "| method | " + " | ".join(tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for m in evaluated:
        scores = [first_visit_scores(r) for r in by_method[m]]
        md.append(
            f"| {m} | "
            + " | ".join(cell(*ci95([s.get(t, float("nan")) for s in scores])) for t in tasks)
            + " |"
        )

    md += [
        "",
        "## Retention",
        "",
        "The keeper network (KB; Progressive Nets' columns) on each task (rows) after each "
        "task visit (columns), (score - random) / (first-visit score - random): 1 keeps the first visit's score.",
        "",
    ]
    for m in evaluated:
        mats = [retention_matrix(r, tasks, random) for r in by_method[m] if r.path in finished]
        width = min((mat.shape[1] for _, mat in mats), default=0)
        if width == 0:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(np.stack([mat[:, :width] for _, mat in mats]), axis=0)
        md += [
            f"**{m}**",
            "",
            "| task | " + " | ".join(mats[0][0][:width]) + " |",
            "|---|" + "---|" * width,
        ]
        md += [
            f"| {t} | " + " | ".join(cell(x) for x in mean[i]) + " |" for i, t in enumerate(tasks)
        ] + [""]

    md += [
        "## Forgetting",
        "",
        "Best keeper score from the task's first visit on minus its final score (raw; 0: nothing "
        "lost).",
        "",
        "| method | " + " | ".join(tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for m in evaluated:
        f = [forgetting(r, tasks) for r in by_method[m] if r.path in finished]
        md.append(
            f"| {m} | "
            + " | ".join(cell(*ci95([x.get(t, float("nan")) for x in f])) for t in tasks)
            + " |"
        )

    md += ["", "## Forward transfer", ""]
    scratch = by_method.get("a2c", [])
    if not scratch:
        md += ["(no a2c runs in the sweep: no from-scratch reference)"]
    else:
        ref = {
            t: ci95([first_visit_auc(r, t) for r in scratch if r.path in finished])[0]
            for t in tasks
        }
        md += [
            f"(AUC - random) / (AUC of from-scratch A2C - random) - 1 over the first visit ({CURVE_BINS} bins); "
            "0: as fast as from scratch. From-scratch AUC: "
            + ", ".join(f"{t} {cell(ref[t])}" for t in tasks),
            "",
            "| method | " + " | ".join(tasks) + " |",
            "|---|" + "---|" * len(tasks),
        ]
        for m in methods:
            if m == "a2c":
                continue
            cells = [
                cell(
                    *ci95(
                        [
                            forward_transfer(first_visit_auc(r, t), ref[t], random.get(t, 0.0))
                            for r in by_method[m]
                            if r.path in finished
                        ]
                    )
                )
                for t in tasks
            ]
            md.append(f"| {m} | " + " | ".join(cells) + " |")
    figure = first_visit_figure(by_method, tasks, out)
    if figure is not None:
        md += [
            "",
            "## First-visit learning curves",
            "",
            "Mean raw score of the episodes ending in each bin, mean over seeds with a 95% band.",
            "",
            f"![first-visit curves]({figure.name})",
        ]
    md += [
        "",
        "## Wall time",
        "",
        "Sum of the run's phase wall times (a resumed run: its last attempt's phases and the "
        "earlier ones it kept).",
        "",
        "| method | wall time per run (min) | finished runs |",
        "|---|---|---|",
    ]
    for m in methods:
        walls = [run_wall_s(r) / 60 for r in by_method[m] if r.path in finished]
        md.append(f"| {m} | {cell(*ci95(walls), digits=1)} | {len(walls)} |")
    if problems:
        md += ["", "## Missing or damaged inputs", ""] + [f"- {p}" for p in dict.fromkeys(problems)]
    path = out / "sweep.md"
    path.write_text("\n".join(md) + "\n")
    return path


