"""The report over a sweep (`bin/sweep`, or `bin/report SWEEP_DIR`): the comparison's numbers over
seeds.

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
from tapd_jax.analysis.report import build_report, problems_section
from tapd_jax.analysis.runs import Run, is_finished, load_random, load_runs, run_wall_s
from tapd_jax.analysis.tables import cell
from tapd_jax.envs.games import RANDOM_SCORES
from tapd_jax.experiment.methods import method_of


def build_sweep_report(sweep_dir: Path, random_json: Path | None = None) -> Path:
    """Writes <sweep_dir>/report/sweep.md (and bin/report's report.md over the same runs)."""
    sweep_dir = Path(sweep_dir)
    out = sweep_dir / "report"
    runs_dir = sweep_dir / "runs"
    run_dirs = sorted(p for p in runs_dir.iterdir() if p.is_dir()) if runs_dir.is_dir() else []
    random_path = random_json or (RANDOM_SCORES if RANDOM_SCORES.exists() else None)
    build_report(run_dirs, out, random_path)
    problems: list[str] = []
    runs = load_runs(run_dirs, problems)
    random = {**load_random(random_path)} if random_path else {}
    for run in runs:
        random.update(run.random)
    sweep = _Sweep(runs, random)
    md = [f"# Sweep `{sweep_dir}`", "", *sweep.summary()]
    md += sweep.first_visits() + sweep.retention() + sweep.forgetting() + sweep.transfer()
    figure = first_visit_figure(sweep.by_method, sweep.tasks, out)
    if figure is not None:
        md += ["", "## First-visit learning curves", "",
               "Mean raw score of the episodes ending in each bin, "
               "mean over seeds with a 95% band.",
               "", f"![first-visit curves]({figure.name})"]  # fmt: skip
    md += sweep.wall_time() + [""] + problems_section(problems)
    path = out / "sweep.md"
    path.write_text("\n".join(md).rstrip("\n") + "\n")
    return path


class _Sweep:
    """A sweep's runs grouped by method label, and the report's sections over them."""

    def __init__(self, runs: list[Run], random: dict[str, float]):
        self.runs, self.random = runs, random
        self.finished = {r.path for r in runs if is_finished(r)}
        self.tasks = list(dict.fromkeys(t for r in runs for t in r.cfg.tasks))
        self.by_method: dict[str, list[Run]] = defaultdict(list)
        for run in runs:
            self.by_method[run.method].append(run)
        self.methods = sorted(self.by_method)
        self.evaluated = [
            m for m in self.methods if any(r.tables["results"] for r in self.by_method[m])
        ]

    def done(self, method: str) -> list[Run]:
        return [r for r in self.by_method[method] if r.path in self.finished]

    def header(self) -> list[str]:
        return ["| method | " + " | ".join(self.tasks) + " |", "|---|" + "---|" * len(self.tasks)]

    def row(self, method: str, per_run: list[dict[str, float]]) -> str:
        cells = (cell(*ci95([x.get(t, float("nan")) for x in per_run])) for t in self.tasks)
        return f"| {method} | " + " | ".join(cells) + " |"

    def summary(self) -> list[str]:
        counts = ", ".join(
            f"{m} ({len(self.by_method[m])} seeds, {len(self.done(m))} finished)"
            for m in self.methods
        )
        known = ", ".join(f"{t} {self.random[t]:.2f}" for t in self.tasks if t in self.random)
        return [
            f"{len(self.runs)} runs ({len(self.finished)} finished): {counts}",
            "",
            "First visits count every run that has one; retention, forgetting, transfer and wall "
            "time only finished runs. Means over seeds ± the half-width of their 95% confidence "
            "interval (Student's t); the per-run tables and figures are in [report.md](report.md). "
            f"Random-policy scores: {known or 'none (normalised with 0)'}",
            "",
        ]

    def first_visits(self) -> list[str]:
        md = ["## First visit", "",
              "Score on each task at the end of its first visit (the network that learned it).", "",
              *self.header()]  # fmt: skip
        return md + [
            self.row(m, [first_visit_scores(r) for r in self.by_method[m]]) for m in self.evaluated
        ]

    def retention(self) -> list[str]:
        md = ["", "## Retention", "",
              "The keeper network (KB; Progressive Nets' columns) on each task (rows) after "
              "each task visit (columns), (score - random) / (first-visit score - random): "
              "1 keeps the first visit's score.", ""]  # fmt: skip
        for m in self.evaluated:
            mats = [retention_matrix(r, self.tasks, self.random) for r in self.done(m)]
            width = min((mat.shape[1] for _, mat in mats), default=0)
            if width == 0:
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(np.stack([mat[:, :width] for _, mat in mats]), axis=0)
            md += [f"**{m}**", "", "| task | " + " | ".join(mats[0][0][:width]) + " |",
                   "|---|" + "---|" * width]  # fmt: skip
            md += [
                f"| {t} | " + " | ".join(cell(x) for x in mean[i]) + " |"
                for i, t in enumerate(self.tasks)
            ]
            md += [""]
        return md

    def forgetting(self) -> list[str]:
        md = ["## Forgetting", "",
              "Best keeper score from the task's first visit on minus its final score (raw; 0: "
              "nothing lost).", "", *self.header()]  # fmt: skip
        return md + [
            self.row(m, [forgetting(r, self.tasks) for r in self.done(m)]) for m in self.evaluated
        ]

    def transfer(self) -> list[str]:
        md = ["", "## Forward transfer", ""]
        scratch = [
            r for r in self.runs if r.path in self.finished and method_of(r.cfg).transfer_reference
        ]
        if not scratch:
            return md + ["(no a2c runs in the sweep: no from-scratch reference)"]
        ref = {t: ci95([first_visit_auc(r, t) for r in scratch])[0] for t in self.tasks}
        md += [f"(AUC - random) / (AUC of from-scratch A2C - random) - 1 over the first visit "
               f"({CURVE_BINS} bins); 0: as fast as from scratch. From-scratch AUC: "
               + ", ".join(f"{t} {cell(ref[t])}" for t in self.tasks),
               "", *self.header()]  # fmt: skip
        for m in self.methods:
            if all(method_of(r.cfg).transfer_reference for r in self.by_method[m]):
                continue
            per_run = [
                {
                    t: forward_transfer(first_visit_auc(r, t), ref[t], self.random.get(t, 0.0))
                    for t in self.tasks
                }
                for r in self.done(m)
            ]
            md.append(self.row(m, per_run))
        return md

    def wall_time(self) -> list[str]:
        md = ["", "## Wall time", "",
              "Sum of the run's phase wall times (a resumed run: its last attempt's phases and the "
              "earlier ones it kept).", "", "| method | wall time per run (min) | finished runs |",
              "|---|---|---|"]  # fmt: skip
        for m in self.methods:
            walls = [run_wall_s(r) / 60 for r in self.done(m)]
            md.append(f"| {m} | {cell(*ci95(walls), digits=1)} | {len(walls)} |")
        return md
