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

import json
from pathlib import Path

import numpy as np

from tapd_jax.analysis.figures import agnostic_figure, learning_curves, transfer_figure
from tapd_jax.analysis.metrics import active_scores, normalised
from tapd_jax.analysis.runs import load_run
from tapd_jax.analysis.tables import cell, compute_table, kb_table, transfer_table


def build_report(run_dirs: list[Path], out: Path, random_json: Path | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    problems: list[str] = [f"`{p}`: no such directory" for p in run_dirs if not Path(p).is_dir()]
    run_dirs = [p for p in run_dirs if Path(p).is_dir()]
    runs = [r for r in (load_run(Path(p), problems) for p in run_dirs) if r is not None]
    random: dict[str, float] = {}
    for run in runs:
        random.update(run.random)
    if random_json is not None:
        try:
            random.update(
                {r["game"]: r["mean"] for r in json.loads(Path(random_json).read_text())["results"]}
            )
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            problems.append(
                f"`{random_json}`: unreadable random-policy scores ({type(e).__name__})"
            )
    tasks = list(dict.fromkeys(t for r in runs for t in r.config.get("tasks", [])))
    visits = max((int(r.config.get("num_visits", 1)) for r in runs), default=1)
    scores = active_scores(runs)
    missing_random = [t for t in tasks if t not in random]
    if missing_random and scores:
        problems.append(
            "no random-policy score for "
            + ", ".join(missing_random)
            + " (`bin/evaluate --checkpoint RUN --random`): normalised with random = 0 there"
        )
    norm = normalised(scores, tasks, visits, random) if scores else {}

    md = ["# tapd_jax report", "", "Runs:", ""]
    for r in runs:
        md.append(
            f"- `{r.path}`: {r.method}, seed {r.config.get('seed')}, tasks {', '.join(r.config.get('tasks', []))}, "
            f"{r.config.get('num_visits')} visits"
        )
    md += ["", "## Active column on each task after each visit (forward transfer)", ""]
    if scores:
        md += [
            "Raw score of the active column on the task it has just learned, at the end of the visit (greedy, "
            "eval_steps agent steps); mean over seeds (± std where several); ↑/↓ against the previous visit; "
            "best per task in bold; - where no episode completed or the run has no such visit.",
            "",
            transfer_table(scores, tasks, visits),
            "",
        ]
    else:
        md += ["(no results.csv rows in any run)", ""]
    for name, path in (
        ("Learning curves", learning_curves(runs, tasks, out, problems)),
        ("Forward transfer", transfer_figure(norm, tasks, out)),
        ("Task-agnostic phase", agnostic_figure(runs, out)),
    ):
        if path is not None:
            md += [f"## {name}", "", f"![{name}]({path.name})", ""]
    if norm:
        md += [
            "## Normalised scores",
            "",
            "(score - random) / (best compared score - random), mean over visits:",
            "",
            "| method | " + " | ".join(tasks) + " | mean |",
            "|---|" + "---|" * (len(tasks) + 1),
        ]
        for m, a in sorted(norm.items()):
            with np.errstate(all="ignore"):
                per_task = np.array(
                    [np.nanmean(c) if not np.all(np.isnan(c)) else np.nan for c in a.T]
                )
            overall = (
                float(np.nanmean(per_task)) if not np.all(np.isnan(per_task)) else float("nan")
            )
            md.append(
                f"| {m} | " + " | ".join(cell(x) for x in per_task) + f" | {cell(overall)} |"
            )
        md.append("")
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
    if problems:
        md += (
            ["## Missing or damaged inputs", ""]
            + [f"- {p}" for p in dict.fromkeys(problems)]
            + [""]
        )
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path


