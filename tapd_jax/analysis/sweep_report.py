"""The report over a sweep (`bin/sweep`, or `bin/report SWEEP_DIR`): the comparison over seeds.

Writes <out>/sweep.md (out: <sweep>/report unless given; beside it `bin/report`'s report.md over
the same runs). It answers first: each question of the runs' set (`questions.QUESTION_SETS`) as a
paired difference over shared seeds with its interval and n, and the probability of improvement;
then the figures (the paired differences, per-switch retention, the retention matrix, the
probabilities of improvement, the first-visit curves, performance profiles from three tasks on),
then the tables of every metric of docs/metrics.md. A question's primary interval is the inverted
sign-flip test's; every other interval is a 95% bootstrap percentile interval (`analysis.stats`,
seeded: a rebuild from the same CSVs gives the same digits). Only finished runs count. `borrowed`
adds one method's runs of another sweep (a baseline that common random numbers make reusable at the
same seeds).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from tapd_jax.analysis import absorption, metrics, sequence_checks, stats
from tapd_jax.analysis import comparison_figures as cf
from tapd_jax.analysis import design as design_lib
from tapd_jax.analysis.comparison import Answer, Comparison
from tapd_jax.analysis.design import LEGACY, AnyDesign
from tapd_jax.analysis.questions import OVER_A_SEQUENCE
from tapd_jax.analysis.report import build_report, problems_section
from tapd_jax.analysis.runs import (
    NAMING_KEYS,
    NoUsableRuns,
    Run,
    config_mismatches,
    load_runs,
    machine_mismatches,
    run_wall_s,
)
from tapd_jax.analysis.tables import direction, interval_cell

STATS = (
    "mean over seeds [95% interval: percentile bootstrap over seeds (stratified by task where "
    f"there are several), {stats.RESAMPLES:,} resamples, seed {stats.SEED}]"
)


def build_sweep_report(
    sweep_dir: Path,
    random_json: Path | None = None,
    out: Path | None = None,
    borrowed: list[tuple[Path, str]] = (),
    design_file: Path | None = None,
) -> Path:
    """Writes <out>/sweep.md (and bin/report's report.md over the same runs) -> its path.
    borrowed: (another sweep, a method of it) whose runs join the comparison; design_file: the
    report's design (default: the sweep's design.yaml, else its runs' configs)."""
    sweep_dir = Path(sweep_dir)
    out = sweep_dir / "report" if out is None else Path(out)
    design = design_lib.find(design_file, sweep_dir)
    problems: list[str] = []
    run_dirs, axes, lent = sweep_runs(sweep_dir, borrowed, problems)
    build_report(run_dirs, out, random_json, axes, design, finished_only=True)
    comp = comparison_of(run_dirs, axes, random_json, problems, design)
    report = _Report(comp, problems)
    md = [f"# Sweep `{sweep_dir.name}`", ""]
    md += [f"Borrowed from other sweeps: {'; '.join(lent)}.", ""] if lent else []
    md += [*report.summary(), *report.questions()]
    if comp.question_set in OVER_A_SEQUENCE:
        md += sequence_checks.section(comp) + absorption.section(comp)
    md += cf.section(comp, report.answers, out) + report.tables()
    md += problems_section(problems)
    path = out / "sweep.md"
    path.write_text("\n".join(md).rstrip("\n") + "\n")
    return path


def sweep_runs(
    sweep_dir: Path, borrowed: list[tuple[Path, str]], problems: list[str]
) -> tuple[list[Path], set[str], list[str]]:
    """A sweep's run directories with those borrowed from others, the axes of their grids, and
    what was borrowed (for the report's line) -> (run dirs, axes, lent)."""
    runs_dir = Path(sweep_dir) / "runs"
    run_dirs = sorted(p for p in runs_dir.iterdir() if p.is_dir()) if runs_dir.is_dir() else []
    if not run_dirs:
        raise NoUsableRuns(f"{runs_dir} holds no run directory")
    axes = sweep_axes(Path(sweep_dir), problems)
    lent = []
    for other, method in borrowed:
        dirs = borrowed_runs(Path(other), method)
        lent.append(f"{method}: {len(dirs)} runs of `{other}`")
        run_dirs += dirs
        axes |= sweep_axes(Path(other), problems)
    return run_dirs, axes, lent


def comparison_of(
    run_dirs: list[Path],
    axes: set[str],
    random_json: Path | None,
    problems: list[str],
    design: AnyDesign = LEGACY,
) -> Comparison:
    """The runs loaded, labelled by the grid's axes, normalised and grouped; what does not fit
    (configs or machines that differ where they should not) goes to `problems`."""
    runs = labelled_by_axes(load_runs(run_dirs, problems), axes, problems)
    norm = metrics.normaliser(runs, random_json, problems, design)
    problems += config_mismatches(runs, axes) + machine_mismatches(runs)
    return Comparison(runs, norm, design)


def questions_table(answers: list) -> list[str]:
    """The questions section: each Answer (or (question, why not asked)) a row."""
    md = [
        "## The questions",
        "",
        "Each as the paired difference (method - baseline) over the seeds both ran, with the "
        "number of pairs n and two intervals: the inverted sign-flip test's (95%, equal-tailed; "
        "it covers at any n) and the percentile bootstrap's (it under-covers at a few pairs: 90% "
        "at n = 10); and the probability that a run of the method scores above one of the "
        "baseline (0.5: no difference), over the tasks. *Registered*: the exact two-sided "
        "sign-flip test at alpha 0.05, Holm's step-down correction over the questions asked "
        "here (yes / no / not resolved). *Reading*: higher or lower where that test rejects; "
        "else equivalent where two one-sided sign-flip tests against the question's margin ±m "
        'both reject (Holm over the questions); else inconclusive (docs/metrics.md, "The '
        'questions").',
        "",
        "*method / baseline*: the two means whose difference the row is, each seed's mean over "
        "the tasks that have a value for both methods (the one pairing rule, docs/metrics.md).",
        "",
        "| question | metric | n | method / baseline | method - baseline [sign-flip 95%] | "
        "[bootstrap 95%] | P(method > baseline) | registered answer | reading (margin ±m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a in answers:
        if not isinstance(a, Answer):
            q, why = a
            md.append(f"| {q.text} | {q.metric} | 0 | - | - | - | - | not asked: {why} | - |")
            continue
        boot = a.bootstrap
        boot_cell = f"[{boot.low:.2f}, {boot.high:.2f}]" if math.isfinite(boot.low) else "-"
        md.append(
            f"| {a.question.text} ({a.method} vs {a.baseline}) | {a.question.metric} | "
            f"{a.difference.n} | {a.means[0]:.2f} / {a.means[1]:.2f} | "
            f"{interval_cell(a.difference)} | {boot_cell} | "
            f"{interval_cell(a.improvement)} | {a.registered} | {a.verdict} |"
        )
    families = Counter(
        q.family for q in (a.question if isinstance(a, Answer) else a[0] for a in answers)
    )
    if len(families) > 1:  # a set of several families: Holm within each (analysis/questions.py)
        listed = ", ".join(
            f"{name} ({n} question{'s' if n > 1 else ''})" for name, n in families.items()
        )
        md += ["", f"Holm's correction goes over each family of questions apart: {listed}."]
    return md + [""]


def borrowed_runs(sweep_dir: Path, method: str) -> list[Path]:
    """The run directories of `method`'s points in a sweep's sweep.json; raises NoUsableRuns for
    a directory that is not a sweep or a method with no run there."""
    try:
        points = json.loads((sweep_dir / "sweep.json").read_text())["points"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        raise NoUsableRuns(f"{sweep_dir}: not a sweep directory (no readable sweep.json)") from None
    dirs = [sweep_dir / "runs" / p["name"] for p in points if _point_method(p) == method]
    dirs = [d for d in dirs if d.is_dir()]
    if not dirs:
        raise NoUsableRuns(f"{sweep_dir} holds no run of {method!r}")
    return sorted(dirs)


def _point_method(point: dict) -> str | None:
    """A sweep.json point's sweep method (tapd-v1, ...), else its config's method."""
    return point.get("method", point.get("overrides", {}).get("method"))


def sweep_axes(sweep_dir: Path, problems: list[str]) -> set[str]:
    """The config keys the sweep's points set (methods, seeds, --set axes)."""
    try:
        points = json.loads((sweep_dir / "sweep.json").read_text())["points"]
        return {k for p in points for k in p.get("overrides", {})}
    except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError):
        problems.append(f"`{sweep_dir}/sweep.json`: unreadable, the sweep's axes unknown")
        return set()


def labelled_by_axes(runs: list[Run], axes: set[str], problems: list[str]) -> list[Run]:
    """The runs with the values of the sweep's axes other than method and seed added to their
    label where a method has several (two learning rates of one method are two arms; a value set
    for one method only, `--set METHOD:KEY=VALUE`, is not); a second run of one label and seed is
    left out, with a line in `problems`."""
    cells = {(r.method, r.cfg.seed) for r in runs}
    keys = sorted(  # the axes with several values within one method at one seed (not one a
        # method sets, nor one that changes with the seed only: `--orders latin`'s tasks)
        k
        for k in axes - NAMING_KEYS
        if any(
            len({repr(r.cfg.to_dict()[k]) for r in runs if (r.method, r.cfg.seed) == c}) > 1
            for c in cells
        )
    )
    seen: dict[tuple[str, int], Run] = {}
    for run in runs:
        if keys:
            values = ", ".join(f"{k}={run.cfg.to_dict()[k]}" for k in keys)
            run = dataclasses.replace(run, method=f"{run.method} [{values}]")
        key = (run.method, run.cfg.seed)
        if key in seen:
            problems.append(
                f"`{run.path}`: a second run of {run.method} at seed {run.cfg.seed} (after "
                f"`{seen[key].path}`): left out of the comparison"
            )
            continue
        seen[key] = run
    return list(seen.values())


class _Report:
    """The sections of sweep.md over one Comparison."""

    def __init__(self, comp: Comparison, problems: list[str]):
        self.comp = comp
        self.answers = comp.answers()
        for m in comp.methods:
            if len(comp.done(m)) < 2:
                problems.append(
                    f"{m}: {len(comp.done(m))} finished run(s), fewer than 2: no interval"
                )

    def header(self, first: str = "method") -> list[str]:
        return [
            f"| {first} | " + " | ".join(cf.short(t) for t in self.comp.tasks) + " | n |",
            "|---|" + "---|" * (len(self.comp.tasks) + 1),
        ]

    def task_rows(self, metric: str, skip_scratch: bool = False) -> list[str]:
        lines = []
        scratch = {r.method for r in self.comp.scratch.values()} if skip_scratch else set()
        for m in self.comp.methods:
            if m in scratch:
                continue
            mat = self.comp.matrix(m, metric)
            if mat.size == 0 or not np.isfinite(mat).any():
                continue
            cells = [interval_cell(stats.aggregate(mat[:, j])) for j in range(mat.shape[1])]
            lines.append(f"| {m} | " + " | ".join(cells) + f" | {stats.aggregate(mat).n} |")
        return lines

    def summary(self) -> list[str]:
        comp = self.comp
        counts = ", ".join(
            f"{m} ({len(comp.by_method[m])} runs, {len(comp.done(m))} finished)"
            for m in comp.methods
        )
        ends = ", ".join(
            f"{cf.short(t)} {comp.norm.random.get(t, math.nan):.2f} / "
            f"{comp.norm.reference.get(t, math.nan):.2f}"
            for t in comp.tasks
        )
        return [
            f"{len(comp.runs)} runs ({len(comp.finished)} finished): {counts}.",
            "",
            "Scores are normalised per game, n = (score - random) / (reference - random): 0 is "
            f"the random policy, 1 from-scratch A2C at the task's budget ({comp.design.whose} "
            f"reference_scores). Random / reference: {ends}. Formulas: docs/metrics.md. "
            f"Every number: {STATS}; n = finished runs (seeds), or pairs of runs at one seed. "
            "Only finished runs count. Per-run tables and figures: [report.md](report.md).",
            "",
        ]

    def questions(self) -> list[str]:
        return questions_table(self.answers)

    def tables(self) -> list[str]:
        return (
            ["## Tables", ""]
            + self.first_visit_tables()
            + self.switch_table()
            + self.acc_table()
            + self.forgetting_table()
            + (self.sequence_tables() if self.comp.question_set in OVER_A_SEQUENCE else [])
            + self.fidelity_table()
            + self.transfer_table()
            + wall_time_table(self.comp)
        )

    def first_visit_tables(self) -> list[str]:
        md = [
            "### First visit",
            "",
            "The normalised score of the network that learned the task (active column; Online "
            "EWC's and finetune's one network; Progressive Nets' column) at the end of its "
            "first visit.",
            "",
            *self.header(),
            *self.task_rows("first_visit"),
            "",
            "The same, raw scores:",
            "",
            *self.header(),
            *self.task_rows("raw_first_visit"),
            "",
            "Over runs and tasks together (stratified by task):",
            "",
            "| method | mean | IQM | n |",
            "|---|---|---|---|",
        ]
        for m in self.comp.methods:
            mat = self.comp.matrix(m, "first_visit")
            if mat.size and np.isfinite(mat).any():
                mean, iqm = stats.aggregate(mat), stats.aggregate(mat, "iqm")
                md.append(f"| {m} | {interval_cell(mean)} | {interval_cell(iqm)} | {mean.n} |")
        return md + [""]

    def switch_table(self) -> list[str]:
        md = [
            "### Per-switch retention",
            "",
            "The keeper on task A after a visit to another task against before it (normalised "
            "scores): the difference after - before (led with: it is defined whatever the "
            "score before, and adds over seeds), and the ratio of the means over seeds "
            "(mean after / mean before: the share kept).",
            "",
            "| method | task | switch | difference | ratio of means | n |",
            "|---|---|---|---|---|---|",
        ]
        for m in self.comp.methods:
            for (task, index), pairs in sorted(self.comp.switches(m).items()):
                s = pairs[0][1]
                # an order a seed: the k-th switch away from a game follows other games
                after = (
                    f"after {cf.short(s.visited)} v{s.visit + 1}" if self.comp.one_order else "away"
                )
                diff = stats.aggregate([p.difference for _, p in pairs])
                ratio = stats.ratio_of_means(
                    [p.after for _, p in pairs], [p.before for _, p in pairs]
                )
                md.append(
                    f"| {m} | {cf.short(task)} | {index + 1}: {after} | "
                    f"{interval_cell(diff)} | {interval_cell(ratio)} | "
                    f"{diff.n} |"
                )
        return md + [""]

    def acc_table(self) -> list[str]:
        md = [
            "### Average performance (ACC)",
            "",
            "After each visit, the mean normalised score over the tasks visited so far (the "
            "last column: every task, the run's end), of the keeper (KB; Progressive Nets' "
            "columns) and of the learner (active column; the one network).",
            "",
        ]
        for role in ("keeper", "learner"):
            rows = {m: self.comp.acc(m, role) for m in self.comp.methods}
            rows = {m: r for m, r in rows.items() if r}
            if not rows:
                continue
            width = max(len(r) for r in rows.values())
            first = max(rows.values(), key=len)
            # an order a seed (--orders): the j-th column is the j-th visit, whichever game
            heads = [
                f"{cf.short(t)} v{v + 1}" if self.comp.one_order else f"after visit {j + 1}"
                for j, (t, v, _) in enumerate(first)
            ]
            md += [
                f"**{role}**",
                "",
                "| method | " + " | ".join(heads) + " | n |",
                "|---|" + "---|" * (width + 1),
            ]
            for m, r in rows.items():
                cells = [interval_cell(stats.aggregate(x)) for _, _, x in r]
                cells += ["-"] * (width - len(cells))
                md.append(f"| {m} | " + " | ".join(cells) + f" | {len(r[0][2])} |")
            md.append("")
        return md

    def forgetting_table(self) -> list[str]:
        return [
            "### Forgetting",
            "",
            "Per task but the last one visited: the keeper's best normalised score from the "
            "task's first visit up to the evaluation before the last, minus its last (0: "
            "nothing lost). Read it with per-switch retention.",
            "",
            *self.header(),
            *self.task_rows("forgetting"),
            "",
        ]

    def sequence_tables(self) -> list[str]:
        if self.comp.question_set == "revisits":
            title = "### Drop by cycle and final score by game"
            intro = (
                "The questions' metrics by game: the keeper's drop within cycle c (n after the "
                "task's visit in cycle c minus n at that cycle's last evaluation; every task but "
                "the cycle's last) and its final n after the three cycles."
            )
            metrics_ = [f"cycle_drop_{c}" for c in (1, 2, 3)] + ["final"]
        else:
            title = "### Drop and final score by game"
            intro = (
                "The questions' metrics by game: the keeper's drop (n after the task's visit minus "
                "n at the sequence's end; every task but the seed's last) and its final n."
            )
            metrics_ = ["drop", "final"]
        md = [title, "", intro, ""]
        for metric in metrics_:
            md += [f"**{metric}**", "", *self.header(), *self.task_rows(metric), ""]
        return md + (visit_auc_table(self.comp) if self.comp.question_set == "revisits" else [])

    def fidelity_table(self) -> list[str]:
        md = ["### KB fidelity", ""]
        rows = [
            f"| {m} | {cf.short(task)} v{visit + 1} | {interval_cell(iv)} | {iv.n} |"
            for m in self.comp.methods
            for task, visit, iv in self.comp.fidelity(m)
        ]
        if not rows:
            return md + ["(no method here has a KB)", ""]
        md += [
            "At each visit's end, the KB's normalised score on the task just visited over the "
            "active column's: the ratio of the means over seeds (1: the KB keeps what the "
            "column learned).",
            "",
            "| method | after | n(KB) / n(active) | n |",
            "|---|---|---|---|",
        ]
        return md + rows + [""]

    def transfer_table(self) -> list[str]:
        md = ["### Forward transfer", ""]
        if not self.comp.scratch:
            return md + ["(no finished a2c runs: no from-scratch reference)", ""]
        md += [
            f"n(first-visit AUC) - n(first-visit AUC of from-scratch A2C at the same seed), "
            f"the AUC the mean over {metrics.CURVE_BINS} equal bins of the visit of the mean "
            "raw score of the episodes ending there; 0: as fast as from scratch.",
            "",
            *self.header(),
            *self.task_rows("transfer", skip_scratch=True),
            "",
        ]
        return md


def visit_auc_table(comp: Comparison) -> list[str]:
    """The paper's Table 3 at this scale: each method's learning-curve area (the learner's
    normalised AUC, metrics.visit_aucs) on each task at each visit, mean over finished seeds,
    with its direction against the task's previous visit."""
    visits = max((r.cfg.num_visits for r in comp.runs), default=1)
    cols = [(t, v) for t in comp.tasks for v in range(visits)]
    md = [
        "### Learning-curve area by visit",
        "",
        "The learner's normalised AUC on each task at each visit (metrics.visit_aucs: the mean "
        f"over {metrics.CURVE_BINS} bins of its progress phase), mean over finished seeds; ↑/↓ "
        "against the task's previous visit. The paper's Table 3 in kind.",
        "",
        "| method | " + " | ".join(f"{cf.short(t)} v{v + 1}" for t, v in cols) + " | n |",
        "|---|" + "---|" * (len(cols) + 1),
    ]
    for m in comp.methods:
        runs = [r for r in comp.done(m) if r.cfg.num_visits == visits]
        if not runs:
            continue
        per_seed = [metrics.visit_aucs(r, comp.norm) for r in runs]
        means = {(t, v): metrics.mean_finite([a[t][v] for a in per_seed]) for t, v in cols}
        cells = [
            f"{means[t, v]:.2f}{direction(means[t, v], means[t, v - 1] if v else math.nan)}"
            if math.isfinite(means[t, v])
            else "-"
            for t, v in cols
        ]
        md.append(f"| {m} | " + " | ".join(cells) + f" | {len(runs)} |")
    return md + [""]


def wall_time_table(comp: Comparison) -> list[str]:
    """Each method's wall time per run (sum of its phases), as a markdown table."""
    md = [
        "### Wall time",
        "",
        "Sum of the run's phase wall times (a resumed run: its last attempt's phases and "
        "the earlier ones it kept), minutes.",
        "",
        "| method | wall time per run | n |",
        "|---|---|---|",
    ]
    for m in comp.methods:
        walls = [run_wall_s(r) / 60 for r in comp.done(m)]
        md.append(f"| {m} | {interval_cell(stats.aggregate(walls), digits=1)} | {len(walls)} |")
    return md + [""]
